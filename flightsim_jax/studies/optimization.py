"""Optimisation (vary / minimise subject to): DESIGN 7's ``optimize`` verb, with exact derivatives through the events.

An :class:`OptimizationProblem` names *varies* (targeting's :class:`~flightsim_jax.studies.targeting.Vary`: deck
paths, scales, bounds), an :class:`Objective` (a weighted sum of achieved quantities, minimised or maximised: the
final mass, the propellant used = mass at one event's t⁺ less mass at another's, the total impulsive Δv = the sum
of ``delta_v`` over the burn events) and :class:`Constraint` s (an achieved quantity equal to a value, or above /
below bounds, each with a tolerance in its own units). Every quantity is an *achieved quantity* exactly as
targeting reads it (:func:`~flightsim_jax.studies.vary_achieve.quantity_layout`,
:func:`~flightsim_jax.studies.vary_achieve.achieved_values`): a logged summary quantity, a state quantity or a jump
across an event, at an event's t⁻/t⁺ or at the end of flight.

**One compiled function.** The objective's terms and the constraints' quantities are stacked into one vector
q(x) of achieved quantities over the scaled varies x; its value and Jacobian come from targeting's compiled
``value_and_jacobian`` (forward mode when there are no more varies than quantities, else reverse mode, through
the mission's shared derivative programs), compiled once per mission structure and reused at every point SLSQP asks for. The objective
f = ±(w · q_terms) / scale, its gradient, the constraints (in tolerance units) and their Jacobians are all rows
of that one evaluation (cached by x: SLSQP asks for f, ∇f and each constraint family at the same point).

**Optimiser: scipy's SLSQP** (Kraft's sequential least-squares quadratic programming, D. Kraft, "A software
package for sequential quadratic programming", DFVLR-FB 88-28, 1988), chosen over ``trust-constr`` because these
problems are small and dense (a handful of varies, each evaluation a whole mission with its Jacobian) and SLSQP,
a quasi-Newton SQP on exact gradients, takes the fewest function evaluations on them; it takes equality and
inequality constraints and bounds directly. ``trust-constr`` (an interior-point / trust-region method) typically
needs several times more evaluations to reach the same tolerance on problems of this size. IPOPT (cyipopt) is not
installed in this environment.

**Stopping.** SLSQP's own test (``ftol`` as its ``acc``: the objective change *and* the sum of constraint
violations, in tolerance units, below it) cannot be met when the mission's own integration noise in a constrained
quantity exceeds ``ftol`` tolerances (measured on the Hohmann problem: radius noise ~1e-4 m under rtol 1e-12). So
the run also stops, converged, at two successive SLSQP iterates that are both feasible (every constraint within
its tolerance) and whose objectives differ by less than ``ftol`` objective-scale units (a callback raising
``StopIteration``). Choose ``ftol`` well below the objective's flat directions: on the Hohmann problem the
objective changes by ~6e-6 m/s per iteration along the nearly flat path-angle direction, far from the optimum.

**Failure is a status, not an exception**: every evaluated point is kept; the result is SLSQP's last point when
it converged feasible, else the best feasible point seen (lowest objective with every constraint within its
tolerance), else the least infeasible one, with :data:`STATUS` saying what happened.
"""

import dataclasses
import time

import numpy as np
import scipy.optimize

from .._checks import deck_choice, deck_count, deck_entries, deck_entry, deck_error, deck_number, deck_table
from ..executive.quantities import JUMP_QUANTITIES
from . import targeting as tg
from . import vary_achieve as va
from .vary_achieve import END, JACOBIANS, Vary

SENSES = ("minimize", "maximize")
METHODS = ("slsqp",)
STATUS = {0: "converged (feasible optimum)", 1: "iteration limit reached", 2: "optimizer stopped (see message)",
          3: "mission failed at the starting point", 4: "mission failed at a trial point"}
"""Optimisation outcomes (:attr:`OptimizationResult.status`)."""


@dataclasses.dataclass(frozen=True)
class Term:
    """One term ``weight x quantity`` of the objective: an achieved quantity (targeting's definition) at ``event``'s
    t⁻ / t⁺ (``side``) or at the end of flight (``event = "end"``)."""

    quantity: str
    event: str = END
    side: str = "plus"
    weight: float = 1.0

    @property
    def label(self) -> str:
        side = "" if self.quantity in JUMP_QUANTITIES else ("-" if self.side == "minus" else "+")
        where = "end" if self.event == END else f"{self.event}{side}"
        return f"{self.quantity}@{where}"


@dataclasses.dataclass(frozen=True)
class Objective:
    """``sense`` (``"minimize"`` / ``"maximize"``) of the sum of ``terms`` (:class:`Term`); ``scale`` [objective
    units]: one unit of what the optimiser sees (its stopping tolerance ``ftol`` is in these units)."""

    terms: tuple
    sense: str = "minimize"
    scale: float = 1.0

    @property
    def label(self) -> str:
        return " + ".join(f"{t.weight:g}*{t.label}" for t in self.terms)


@dataclasses.dataclass(frozen=True)
class Constraint:
    """An achieved quantity (targeting's definition) constrained: ``equal`` to a value, or within ``lower`` /
    ``upper`` (either may be absent), all in the quantity's SI units; ``tolerance`` [same units] is both the
    constraint's scale for the optimiser and how far a point may miss it and still count as feasible."""

    quantity: str
    tolerance: float
    event: str = END
    side: str = "plus"
    equal: float | None = None
    lower: float | None = None
    upper: float | None = None

    @property
    def label(self) -> str:
        where = "end" if self.event == END else f"{self.event}{'-' if self.side == 'minus' else '+'}"
        return f"{self.quantity}@{where}"


@dataclasses.dataclass(frozen=True)
class OptimizationProblem:
    """Varies, objective, constraints and solver settings (the deck's ``[optimization]`` section)."""

    vary: tuple
    objective: Objective
    constraints: tuple = ()
    method: str = "slsqp"
    max_iterations: int = 100
    ftol: float = 1e-10
    jacobian: str = "auto"


# --- the [optimization] deck section ------------------------------------------------------------------

_SECTION = {"method", "max_iterations", "ftol", "jacobian", "vary", "objective", "constraint"}
_VARY = {f.name for f in dataclasses.fields(Vary)}
_OBJECTIVE = {"sense", "scale", "terms", "quantity", "event", "side"}
_TERM = {f.name for f in dataclasses.fields(Term)}
_CONSTRAINT = {f.name for f in dataclasses.fields(Constraint)}


def problem_from_deck(section: dict) -> OptimizationProblem:
    """The deck's ``[optimization]`` table -> :class:`OptimizationProblem` (structure and plain values checked;
    paths, quantities and events are checked against the mission by :func:`prepare`)::

        [optimization]
        method = "slsqp"
        max_iterations = 100
        ftol = 1e-10                 # stopping tolerance, objective-scale units (see "Stopping" above)
        jacobian = "auto"            # "forward" (jacfwd), "reverse" (jacrev); auto: by the problem's shape
        [optimization.objective]
        sense = "maximize"           # or "minimize"
        scale = 1.0                  # [objective units]
        quantity = "mass"            # one quantity ...
        event = "E9"
        # terms = [{ quantity = "delta_v", event = "burn1" }, { quantity = "delta_v", event = "burn2" }]  # ... or a sum
        [[optimization.vary]]        # as [[targeting.vary]]
        path = "events.E8.guidance.pitch_deg"
        scale = 1.0
        [[optimization.constraint]]
        quantity = "radius"
        event = "E9"
        equal = 26378137.0           # or lower = / upper =
        tolerance = 0.1              # [quantity units]
    """
    deck_table("optimization", section, _SECTION, ("vary", "objective"))
    method = deck_choice("optimization.method", section.get("method", "slsqp"), METHODS)
    jac = deck_choice("optimization.jacobian", section.get("jacobian", "auto"), JACOBIANS)
    it = deck_count("optimization.max_iterations", section.get("max_iterations", 100))
    ftol = deck_number("optimization.ftol", section.get("ftol", 1e-10), minimum=0.0, exclusive=True)
    varies = deck_entries("optimization.vary", section["vary"], Vary, _VARY, ("path",))
    constraints = deck_entries("optimization.constraint", section.get("constraint", []), Constraint, _CONSTRAINT,
                               ("quantity", "tolerance"), non_empty=False)
    return OptimizationProblem(varies, _objective(section["objective"]), constraints, method, it, ftol, jac)


def _objective(obj) -> "Objective":
    """``[optimization.objective]``: its sense and scale, and one quantity (``quantity``/``event``/``side``) or a
    weighted sum (``terms``)."""
    deck_table("optimization.objective", obj, _OBJECTIVE, ())
    sense = deck_choice("optimization.objective.sense", obj.get("sense", "minimize"), SENSES)
    scale = deck_number("optimization.objective.scale", obj.get("scale", 1.0), minimum=0.0, exclusive=True)
    single = {k: obj[k] for k in ("quantity", "event", "side") if k in obj}
    if "terms" in obj and single:
        raise deck_error("optimization.objective", "give either terms or quantity/event/side, not both")
    if "terms" in obj:
        terms = deck_entries("optimization.objective.terms", obj["terms"], Term, _TERM, ("quantity",))
    elif "quantity" in single:
        terms = (Term(**deck_entry("optimization.objective", single, _TERM, ("quantity",))),)
    else:
        raise deck_error("optimization.objective.quantity", "missing (or give terms)")
    return Objective(terms, sense, scale)


# --- preparation: everything checked before any compile -------------------------------------------


@dataclasses.dataclass
class Prepared:
    """A checked optimisation problem over a built Program (:func:`prepare`). ``compiled`` stacks the objective's
    terms, then the constraints' quantities (desired 0, tolerance 1: targeting's residual is then the achieved
    quantities themselves), so targeting's ``value_and_jacobian`` evaluates them all at once."""

    spec: object
    program: object
    problem: OptimizationProblem
    compiled: object  # targeting._Compiled
    lower: np.ndarray  # (n,) scaled bounds (-inf where none)
    upper: np.ndarray
    mode: str  # "forward" or "reverse"

    @property
    def paths(self):
        return tuple(v.path for v in self.problem.vary)

    @property
    def labels(self):
        return tuple(c.label for c in self.problem.constraints)


def _check_constraint(path, c: Constraint):
    if c.equal is not None and (c.lower is not None or c.upper is not None):
        raise deck_error(path, "give either equal or lower/upper, not both")
    if c.equal is None and c.lower is None and c.upper is None:
        raise deck_error(f"{path}.equal", "missing (give equal, lower or upper)")
    if c.lower is not None and c.upper is not None and not c.lower < c.upper:
        raise deck_error(f"{path}.lower", f"expected lower < upper, got [{c.lower}, {c.upper}]")
    if not (c.tolerance > 0 and np.isfinite(c.tolerance)):
        raise deck_error(f"{path}.tolerance", f"expected a number > 0, got {c.tolerance!r}")


def check(spec, problem: OptimizationProblem, names) -> list:
    """Check ``problem`` against the deck (``names``: the mission's event names) without resolving its paths: the
    varies (:func:`~flightsim_jax.studies.vary_achieve.check_varies`), the objective, each term's and constraint's
    quantity, event and side, the method and the Jacobian mode. InputError naming the ``optimization.*`` field;
    returns each term's then each constraint's ``(event slot, side, quantity)``. :func:`prepare` and ``flightsim
    validate`` both run it."""
    va.check_varies(spec, problem.vary, "optimization")
    obj = problem.objective
    if obj.sense not in SENSES:
        raise deck_error("optimization.objective.sense", f"expected one of {list(SENSES)}, got {obj.sense!r}")
    if not (obj.scale > 0 and np.isfinite(obj.scale)):
        raise deck_error("optimization.objective.scale", f"expected a number > 0, got {obj.scale!r}")
    if not obj.terms:
        raise deck_error("optimization.objective.terms", "missing (at least one term)")
    layout = []
    for i, t in enumerate(obj.terms):
        layout.append(va.quantity_layout(f"optimization.objective.terms[{i}]", t.quantity, t.event, t.side, names))
    for i, c in enumerate(problem.constraints):
        path = f"optimization.constraint[{i}]"
        _check_constraint(path, c)
        layout.append(va.quantity_layout(path, c.quantity, c.event, c.side, names))
    if problem.method not in METHODS:
        raise deck_error("optimization.method", f"expected one of {list(METHODS)}, got {problem.method!r}")
    if problem.jacobian not in JACOBIANS:
        raise deck_error("optimization.jacobian", f"expected one of {list(JACOBIANS)}, got {problem.jacobian!r}")
    return layout


def prepare(spec, problem: OptimizationProblem, program=None) -> Prepared:
    """Check ``problem`` against the mission (:func:`check`) and resolve its paths (InputError naming the
    ``optimization.*`` field; no compile happens here). Without ``program``, the deck is built without its output
    grid, as for targeting."""
    import jax.numpy as jnp

    spec, program = va.build_program(spec, program)
    layout = check(spec, problem, program.layout.event_names)
    resolution, start, scale, lower, upper = va.resolve_varies(spec, problem.vary, program, "optimization")
    mode = va.choose_mode(problem.jacobian, len(problem.vary), len(layout))
    m = len(layout)
    compiled = tg._Compiled(resolution, jnp.asarray(start), jnp.asarray(scale), jnp.zeros(m), jnp.ones(m),
                            tuple(k for k, _, _ in layout), tuple(s for _, s, _ in layout),
                            tuple(q for _, _, q in layout))
    return Prepared(spec, program, problem, compiled, lower, upper, mode)


# --- the iteration ------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Iteration:
    """One SLSQP iteration's point: the varies [deck units], the objective [objective units, unscaled, as the
    deck states it: the sum of weighted terms], the constraints' achieved quantities, the worst constraint
    violation [tolerance units; <= 1 is feasible], the evaluations so far and the wall time since the start [s]."""

    k: int
    values: np.ndarray
    objective: float
    achieved: np.ndarray
    violation: float
    evaluations: int
    seconds: float


@dataclasses.dataclass
class OptimizationResult:
    """Outcome: ``status`` (:data:`STATUS`; 0 converged), the reported point's deck values, objective, constraint
    quantities and worst violation; whether that point is feasible; SLSQP's message; the iteration record; the
    number of mission evaluations (each with its Jacobian)."""

    status: int
    values: np.ndarray
    objective: float
    achieved: np.ndarray
    violation: float
    feasible: bool
    message: str
    iterations: list
    evaluations: int
    paths: tuple
    labels: tuple
    mode: str
    compile_seconds: float

    @property
    def converged(self) -> bool:
        return self.status == 0

    @property
    def status_message(self) -> str:
        return STATUS[self.status]


class _MissionFailed(Exception):
    pass


class _Evaluator:
    """Values and derivatives at scaled x, one compiled evaluation per distinct x (cached: SLSQP asks for the
    objective, its gradient and each constraint family separately at the same point)."""

    def __init__(self, prep: Prepared):
        p = prep.problem
        self.prep = prep
        self.nt = len(p.objective.terms)
        self.weights = np.array([t.weight for t in p.objective.terms], dtype=float)
        self.sign = 1.0 if p.objective.sense == "minimize" else -1.0
        self.scale = p.objective.scale
        cons = p.constraints
        self.eq = [i for i, c in enumerate(cons) if c.equal is not None]
        self.lo = [i for i, c in enumerate(cons) if c.lower is not None]
        self.hi = [i for i, c in enumerate(cons) if c.upper is not None]
        self.tol = np.array([c.tolerance for c in cons], dtype=float)
        self.equal = np.array([c.equal if c.equal is not None else np.nan for c in cons], dtype=float)
        self.lower = np.array([c.lower if c.lower is not None else np.nan for c in cons], dtype=float)
        self.upper = np.array([c.upper if c.upper is not None else np.nan for c in cons], dtype=float)
        self.cache = {}
        self.points = []  # (x, objective, achieved, violation) of every successful evaluation
        self.first_seconds = None

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        key = x.tobytes()
        if key not in self.cache:
            t = time.perf_counter()
            q, jac, (_, status, fired) = tg.value_and_jacobian(self.prep, x)
            if self.first_seconds is None:
                self.first_seconds = time.perf_counter() - t
            if status != 0 or not fired or not np.all(np.isfinite(q)) or not np.all(np.isfinite(jac)):
                self.cache[key] = None
            else:
                self.cache[key] = (q, jac)
                ach = q[self.nt:]
                self.points.append((x.copy(), float(self.weights @ q[:self.nt]), ach, self.violation(ach)))
        if self.cache[key] is None:
            raise _MissionFailed(x)
        return self.cache[key]

    def violation(self, ach):
        """Worst constraint violation [tolerance units] (0 when every constraint holds exactly)."""
        v = [0.0]
        if self.eq:
            v.append(np.max(np.abs(ach[self.eq] - self.equal[self.eq]) / self.tol[self.eq]))
        if self.lo:
            v.append(np.max((self.lower[self.lo] - ach[self.lo]) / self.tol[self.lo]))
        if self.hi:
            v.append(np.max((ach[self.hi] - self.upper[self.hi]) / self.tol[self.hi]))
        return float(max(v))

    # scipy's callables (scaled objective, constraints in tolerance units >= 0 / == 0)
    def f(self, x):
        q, _ = self(x)
        return self.sign * float(self.weights @ q[:self.nt]) / self.scale

    def g(self, x):
        _, jac = self(x)
        return self.sign * (self.weights @ jac[:self.nt]) / self.scale

    def c_eq(self, x):
        q, _ = self(x)
        return (q[self.nt:][self.eq] - self.equal[self.eq]) / self.tol[self.eq]

    def j_eq(self, x):
        _, jac = self(x)
        return jac[self.nt:][self.eq] / self.tol[self.eq, None]

    def c_in(self, x):
        q, _ = self(x)
        a = q[self.nt:]
        return np.concatenate([(a[self.lo] - self.lower[self.lo]) / self.tol[self.lo],
                               (self.upper[self.hi] - a[self.hi]) / self.tol[self.hi]])

    def j_in(self, x):
        _, jac = self(x)
        j = jac[self.nt:]
        return np.concatenate([j[self.lo] / self.tol[self.lo, None], -j[self.hi] / self.tol[self.hi, None]])


def _check_columns(prep: Prepared, jac):
    labels = [t.label for t in prep.problem.objective.terms] + list(prep.labels)
    for j in range(jac.shape[1]):
        if np.all(jac[:, j] == 0.0):
            raise deck_error(f"optimization.vary[{j}].path", f"{prep.paths[j]} affects neither the objective nor "
                             f"any constraint ({', '.join(labels)}): its Jacobian column is zero")


def solve(prep: Prepared, *, callback=None, x0=None) -> OptimizationResult:
    """Run SLSQP from the deck's values (or scaled ``x0``). ``callback(Iteration)`` is called at the start and
    after every SLSQP iteration (the CLI prints the table from it)."""
    p = prep.problem
    n = len(prep.paths)
    x = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float)
    start = np.asarray(prep.compiled.start)
    scale = np.asarray(prep.compiled.scale)
    ev = _Evaluator(prep)
    t0 = time.perf_counter()
    history, points = [], []  # the iteration record; its scaled points
    common = dict(paths=prep.paths, labels=prep.labels, mode=prep.mode)

    def record(xk):
        points.append(xk)
        q, _ = ev(xk)
        ach = q[ev.nt:]
        it = Iteration(len(history), start + scale * xk, float(ev.weights @ q[:ev.nt]), ach, ev.violation(ach),
                       len(ev.cache), time.perf_counter() - t0)
        history.append(it)
        if callback:
            callback(it)

    try:
        jac = ev(x)[1]
    except _MissionFailed:
        return OptimizationResult(3, start + scale * x, np.nan, np.full(len(p.constraints), np.nan), np.inf, False,
                                  "the mission failed at the starting point", [], 1, compile_seconds=ev.first_seconds,
                                  **common)
    _check_columns(prep, jac)
    record(x)
    constraints = []
    if ev.eq:
        constraints.append(dict(type="eq", fun=ev.c_eq, jac=ev.j_eq))
    if ev.lo or ev.hi:
        constraints.append(dict(type="ineq", fun=ev.c_in, jac=ev.j_in))
    bounds = scipy.optimize.Bounds(prep.lower, prep.upper)
    status, message, x_end = None, "", x
    stopped = []

    def iteration(xk):
        record(np.asarray(xk, dtype=float))
        a, b = history[-2], history[-1]
        change = abs(b.objective - a.objective) / p.objective.scale
        if a.violation <= 1.0 and b.violation <= 1.0 and change < p.ftol:
            stopped.append(f"two successive feasible iterates, objective change {change:.2e} < ftol "
                           f"(objective-scale units)")
            raise StopIteration

    try:
        out = scipy.optimize.minimize(ev.f, x, jac=ev.g, method="SLSQP", bounds=bounds, constraints=constraints,
                                      callback=iteration, options=dict(maxiter=p.max_iterations, ftol=p.ftol))
        x_end = np.asarray(out.x, dtype=float)
        if stopped:
            status, message, x_end = 0, stopped[0], points[-1]
        else:
            message = str(out.message)
            status = 0 if out.status == 0 else (1 if out.status == 9 else 2)
    except _MissionFailed as err:
        status, message = 4, f"the mission failed at the trial point x = {err.args[0]} (scaled)"
    if status != 4:
        try:
            q, _ = ev(x_end)
        except _MissionFailed:
            status, message = 4, f"the mission failed at SLSQP's final point x = {x_end} (scaled)"
    final = None
    if status != 4:
        q, _ = ev(x_end)
        final = (x_end, float(ev.weights @ q[:ev.nt]), q[ev.nt:], ev.violation(q[ev.nt:]))
        if not np.array_equal(points[-1], x_end):
            record(x_end)
    if status == 0 and final[3] > 1.0:
        status, message = 2, message + " (but the point is infeasible)"
    if status != 0 or final is None:
        feasible = [pt for pt in ev.points if pt[3] <= 1.0]
        sign = ev.sign
        if feasible:
            final = min(feasible, key=lambda pt: sign * pt[1])
        else:
            final = min(ev.points, key=lambda pt: pt[3])
    xb, objective, ach, violation = final
    return OptimizationResult(status, start + scale * xb, objective, ach, violation, violation <= 1.0, message,
                              history, len(ev.cache), compile_seconds=ev.first_seconds, **common)


def optimize(spec, problem: OptimizationProblem | None = None, *, program=None, callback=None) -> OptimizationResult:
    """Optimise ``spec`` (its ``[optimization]`` section unless ``problem`` is given)."""
    if problem is None:
        if getattr(spec, "optimization", None) is None:
            raise deck_error("optimization", "missing (the deck has no [optimization] section)")
        problem = problem_from_deck(spec.optimization)
    return solve(prepare(spec, problem, program), callback=callback)


def optimized_spec(spec, result: OptimizationResult):
    """``spec`` with the varied values replaced by the result's."""
    return tg.targeted_spec(spec, result)


def optimized_deck_text(text: str, spec, result: OptimizationResult) -> str:
    """The deck ``text`` with each varied value replaced by the result's (targeting's substitution, checked by
    re-parsing)."""
    return tg.targeted_deck_text(text, spec, result)


def format_iteration(it: Iteration, labels, header=False) -> str:
    """One row of the iteration table (the header first with ``header``)."""
    lines = []
    if header:
        lines.append(f"{'it':>3}  {'objective':>22}  {'max viol.':>10}  {'evals':>5}  {'t [s]':>7}  varies")
    lines.append(f"{it.k:>3}  {it.objective:>22.15g}  {it.violation:>10.3e}  {it.evaluations:>5}  {it.seconds:>7.1f}  "
                 + " ".join(f"{v:.10g}" for v in it.values))
    return "\n".join(lines)

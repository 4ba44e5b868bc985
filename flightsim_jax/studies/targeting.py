"""Targeting (vary / achieve): the differential corrector of DESIGN 7, with exact derivatives through the events.

A :class:`TargetingProblem` names *varies* (deck paths, :class:`Vary`) and *achieves* (:class:`Achieve`: a summary
quantity at an event's t⁻ or t⁺, or at the end of flight). The residual

    r_i(x) = (achieved_i(x) - desired_i) / tolerance_i,      x_j = (value_j - start_j) / scale_j,

is a pure JAX function of the scaled varies over a built Program (``Resolution.apply`` then ``run_mission``);
the target is reached when every ``|r_i| <= 1``. Its Jacobian comes from forward mode (``diffrax.ForwardMode``) when
there are no more varies than achieves, else reverse mode (the default checkpointed adjoint): one pass per column or
per row, whichever is fewer (DESIGN 5), through the mission's shared derivative programs
(:mod:`flightsim_jax.executive.derivatives`). At each point the mission
is flown once with the deck's step control, which gives the residual and records the steps, and the Jacobian is that
of the flight on those steps (``record_steps``, ``run_mission(steps=)``): both modes then differentiate the same
discrete flight (an adaptive flight's step sequence moves with the last bits of the arithmetic, and so would the
derivatives), while the residual stays that of the flight ``flightsim run`` flies.

**The iteration is a Python loop over one compiled ``value_and_jacobian``** (chosen over
``optx.least_squares``/``optx.root_find``): optimistix runs its iteration inside one ``while_loop`` and exposes
no iterates, so it cannot print the per-iteration record the issue asks for (residuals, step, Jacobian
condition number), and its Gauss-Newton/LM would evaluate the residual and its Jacobian through separate
traces. Here one function, compiled once and reused every iteration (and by later calls with the same
mission structure), returns both. The linear algebra is numpy/scipy's (``numpy.linalg.lstsq``: the
least-squares solution for fewer varies than achieves, the minimum-norm step for more, the SVD's condition
number on the way).

Methods: ``"newton"`` (Gauss-Newton: full least-squares / minimum-norm steps, halved while the residual
norm grows) and ``"levenberg-marquardt"`` (damped steps ``(J^T J + lambda I) dx = -J^T r`` with the usual
gain-ratio update of lambda). Bounds clip each trial point to the box. A target that cannot be reached
ends with a status and the best point found, never an exception.

**Batched targeting** (:mod:`.batched_targeting`) retargets every dispersed sample of the deck's
``[[dispersions]]`` under one ``vmap`` of :func:`flight_residual_and_jacobian`.

Reference: GMAT's DifferentialCorrector (Newton-Raphson on forward differences) is the baseline this replaces;
J. Nocedal and S. J. Wright, *Numerical Optimization*, 2nd ed. (Springer, 2006), ch. 10 (Gauss-Newton,
Levenberg-Marquardt).
"""

import dataclasses
import re
import time
from collections.abc import Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import InputError, deck_choice, deck_count, deck_entries, deck_error, deck_table
from ..executive import derivatives
from ..executive.trajectory import record_steps, run_mission
from .paths import Resolution, deck_value, with_deck_value
from .vary_achieve import (JACOBIANS, Achieve, Vary, achieved_values, build_program, check_varies, choose_mode,
                           quantity_layout, resolve_varies)

METHODS = ("newton", "levenberg-marquardt")
STATUS = {0: "converged", 1: "iteration limit reached", 2: "stalled (no step reduces the residual)",
          3: "mission failed at the starting point"}
"""Targeting outcomes (:attr:`TargetingResult.status`)."""


@dataclasses.dataclass(frozen=True)
class TargetingProblem:
    """Varies, achieves and solver settings (the deck's ``[targeting]`` section)."""

    vary: tuple
    achieve: tuple
    method: str = "newton"
    max_iterations: int = 10
    jacobian: str = "auto"


# --- the [targeting] deck section ---------------------------------------------------------------------

_SECTION = {"method", "max_iterations", "jacobian", "vary", "achieve"}
_VARY = {f.name for f in dataclasses.fields(Vary)}
_ACHIEVE = {f.name for f in dataclasses.fields(Achieve)}


def problem_from_deck(section: dict) -> TargetingProblem:
    """The deck's ``[targeting]`` table -> :class:`TargetingProblem` (structure and plain values checked; paths,
    quantities and events are checked against the mission by :func:`prepare`)::

        [targeting]
        method = "newton"            # or "levenberg-marquardt"
        max_iterations = 10
        jacobian = "auto"            # "forward" (jacfwd), "reverse" (jacrev); auto: by the problem's shape
        [[targeting.vary]]
        path = "events.E7.criteria[0].target"
        scale = 1.0e3                # [deck units]
        lower = 1.9e7                # optional bounds [deck units]
        [[targeting.achieve]]
        quantity = "apoapsis_altitude"
        event = "E9"                 # or "end"
        side = "plus"                # t⁺ ("minus": t⁻)
        desired = 2.0e7
        tolerance = 1.0              # [quantity units]
    """
    deck_table("targeting", section, _SECTION, ("vary", "achieve"))
    method = deck_choice("targeting.method", section.get("method", "newton"), METHODS)
    jac = deck_choice("targeting.jacobian", section.get("jacobian", "auto"), JACOBIANS)
    it = deck_count("targeting.max_iterations", section.get("max_iterations", 10))
    varies = deck_entries("targeting.vary", section["vary"], Vary, _VARY, ("path",))
    achieves = deck_entries("targeting.achieve", section["achieve"], Achieve, _ACHIEVE,
                            ("quantity", "desired", "tolerance"))
    return TargetingProblem(varies, achieves, method, it, jac)


# --- preparation: everything checked before any compile -------------------------------------------


class _Compiled(eqx.Module):
    """What the compiled residual needs besides the Program: the resolution and the achieve layout."""

    resolution: Resolution
    start: jnp.ndarray  # (n,) [deck units]
    scale: jnp.ndarray  # (n,) [deck units]
    desired: jnp.ndarray  # (m,)
    tolerance: jnp.ndarray  # (m,)
    event: tuple = eqx.field(static=True)  # per achieve: event index, or -1 for the end of flight
    side: tuple = eqx.field(static=True)  # per achieve: "minus" / "plus"
    quantity: tuple = eqx.field(static=True)


@dataclasses.dataclass
class Prepared:
    """A checked targeting problem over a built Program (:func:`prepare`)."""

    spec: object
    program: object
    problem: TargetingProblem
    compiled: _Compiled
    lower: np.ndarray  # (n,) scaled bounds (-inf where none)
    upper: np.ndarray
    mode: str  # "forward" or "reverse"

    @property
    def labels(self):
        return tuple(a.label for a in self.problem.achieve)

    @property
    def paths(self):
        return tuple(v.path for v in self.problem.vary)


def check(spec, problem: TargetingProblem, names) -> list:
    """Check ``problem`` against the deck (``names``: the mission's event names) without resolving its paths:
    the varies (:func:`check_varies`), each achieve's quantity, event, side and tolerance, the method and the
    Jacobian mode. InputError naming the ``targeting.*`` field; returns each achieve's ``(event slot, side,
    quantity)``. :func:`prepare` and ``flightsim validate`` both run it."""
    if not problem.vary:
        raise deck_error("targeting.vary", "missing (at least one vary)")
    if not problem.achieve:
        raise deck_error("targeting.achieve", "missing (at least one achieve)")
    check_varies(spec, problem.vary, "targeting")
    layout = []
    for i, a in enumerate(problem.achieve):
        path = f"targeting.achieve[{i}]"
        layout.append(quantity_layout(path, a.quantity, a.event, a.side, names))
        if not (a.tolerance > 0 and np.isfinite(a.tolerance)):
            raise deck_error(f"{path}.tolerance", f"expected a number > 0, got {a.tolerance!r}")
    if problem.method not in METHODS:
        raise deck_error("targeting.method", f"expected one of {list(METHODS)}, got {problem.method!r}")
    if problem.jacobian not in JACOBIANS:
        raise deck_error("targeting.jacobian", f"expected one of {list(JACOBIANS)}, got {problem.jacobian!r}")
    return layout


def prepare(spec, problem: TargetingProblem, program=None) -> Prepared:
    """Check ``problem`` against the mission (:func:`check`) and resolve its paths (InputError naming the deck
    field; no compile happens here). Without ``program``, the deck is built without its output grid (achieved
    quantities come from the event log), so every targeting run of a mission shares one compiled Jacobian."""
    spec, program = build_program(spec, program)
    events, sides, quantities = zip(*check(spec, problem, program.layout.event_names))
    resolution, start, scale, lower, upper = resolve_varies(spec, problem.vary, program, "targeting")
    mode = choose_mode(problem.jacobian, len(problem.vary), len(problem.achieve))
    compiled = _Compiled(resolution, jnp.asarray(start), jnp.asarray(scale),
                         jnp.asarray([a.desired for a in problem.achieve], dtype=float),
                         jnp.asarray([a.tolerance for a in problem.achieve], dtype=float),
                         tuple(events), tuple(sides), tuple(quantities))
    return Prepared(spec, program, problem, compiled, lower, upper, mode)


# --- the residual and its Jacobian (one compiled function) ----------------------------------------


def _program_at(x, program, c: _Compiled):
    values = c.start + c.scale * x
    return c.resolution.apply(program, [values[i] for i in range(values.shape[0])])


def _residuals_of(result, c: _Compiled):
    achieved, fired = achieved_values(result, c.event, c.side, c.quantity)
    return (achieved - c.desired) / c.tolerance, (achieved, result.status, fired)


def _residual(x, program, c: _Compiled, adjoint, steps):
    """Residuals at scaled varies ``x``: the mission flown with the deck's step control (``steps=None``) or on a
    recorded step sequence."""
    return _residuals_of(run_mission(_program_at(x, program, c), adjoint=adjoint, steps=steps), c)


def flight_residual_and_jacobian(x, program, c: _Compiled, mode):
    """``(r, J, aux)`` at ``x``, as one traceable function (:mod:`.batched_targeting` vmaps it). The mission is flown
    once with the deck's step control, which gives r (what ``flightsim run`` of the targeted deck flies) and
    records the steps; J is the derivative of the flight on those steps (``run_mission(steps=)``), so that
    ``jacfwd`` and ``jacrev`` differentiate the same discrete flight (an adaptive flight's step sequence moves with
    the last bits of the arithmetic, and so would its derivatives)."""
    flown, record = record_steps(_program_at(x, program, c))
    r, aux = _residuals_of(flown, c)
    if mode == "forward":
        jac = jax.jacfwd(lambda z: _residual(z, program, c, diffrax.ForwardMode(), record)[0])(x)
    else:
        jac = jax.jacrev(lambda z: _residual(z, program, c, None, record)[0])(x)
    return r, jac, aux


def _residual_values(result, c: _Compiled):
    """The residuals differentiated by :func:`value_and_jacobian` (logged quantities from the logged states)."""
    achieved, _ = achieved_values(result, c.event, c.side, c.quantity, logged=False)
    return (achieved - c.desired) / c.tolerance


_residuals = eqx.filter_jit(_residuals_of)


def value_and_jacobian(prep: Prepared, x):
    """``(r, J, (achieved, mission status, all named events fired))`` at scaled varies ``x`` (NumPy); J is
    d r / d x, by forward or reverse mode as ``prep.mode`` says. As :func:`_jacobian` (r from the flight with the deck's
    step control, J from the flight on its recorded steps), through the mission's shared compiled derivative programs
    (:mod:`flightsim_jax.executive.derivatives`): every study of a mission structure, whatever it varies and reads,
    compiles the flight's derivative once."""
    x = jnp.asarray(x, dtype=float)
    program_of = jax.tree_util.Partial(_program_at, program=prep.program, c=prep.compiled)
    flown, record = record_steps(derivatives.evaluate_at(program_of, x))
    r, (achieved, status, fired) = jax.device_get(_residuals(flown, prep.compiled))
    jac, _ = derivatives.output_jacobian(program_of, x, jax.tree_util.Partial(_residual_values, c=prep.compiled),
                                         record, prep.mode)
    return np.asarray(r), jac, (np.asarray(achieved), int(status), bool(fired))


# --- the iteration ------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Iteration:
    """One accepted point of the iteration: residuals r (tolerance units), the varies [deck units], the step
    taken from it (scaled; None at the last), the Jacobian's 2-norm condition number and the wall time [s]."""

    k: int
    values: np.ndarray
    achieved: np.ndarray
    residual: np.ndarray
    step: np.ndarray | None
    condition: float
    seconds: float


@dataclasses.dataclass
class TargetingResult:
    """Outcome: ``status`` (:data:`STATUS`; 0 converged), the best point's deck values, achieved quantities and
    residuals, the iteration record and the number of mission evaluations (each with its Jacobian)."""

    status: int
    values: np.ndarray
    achieved: np.ndarray
    residual: np.ndarray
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
    def message(self) -> str:
        return STATUS[self.status]


def _check_columns(prep: Prepared, jac):
    """A vary that moves no achieved quantity (a zero Jacobian column) is an input error naming it."""
    for j in range(jac.shape[1]):
        if np.all(jac[:, j] == 0.0):
            raise deck_error(f"targeting.vary[{j}].path", f"{prep.paths[j]} does not affect any achieved quantity "
                             f"({', '.join(prep.labels)}): its Jacobian column is zero")


def _gauss_newton_step(jac, r, damping=0.0):
    """Least-squares (m > n) / minimum-norm (m < n) solution of ``J dx = -r``, damped (LM) if asked; and the
    condition number of J (singular values from the same SVD)."""
    sv = np.linalg.svd(jac, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
    if damping == 0.0:
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
    else:
        n = jac.shape[1]
        step = np.linalg.solve(jac.T @ jac + damping * np.eye(n), -jac.T @ r)
    return step, cond


def solve(prep: Prepared, *, callback=None, x0=None) -> TargetingResult:
    """Run the differential corrector from the deck's values (or scaled ``x0``). ``callback(Iteration)`` is
    called at every accepted point (the CLI prints the table from it)."""
    n = len(prep.paths)
    x = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float)
    start = np.asarray(prep.compiled.start)
    scale = np.asarray(prep.compiled.scale)
    t0 = time.perf_counter()
    r, jac, (ach, status, fired) = value_and_jacobian(prep, x)
    compile_s = time.perf_counter() - t0
    evaluations = 1
    common = dict(paths=prep.paths, labels=prep.labels, mode=prep.mode, compile_seconds=compile_s)
    if status != 0 or not fired or not np.all(np.isfinite(r)):
        return TargetingResult(3, start + scale * x, ach, r, [], evaluations, **common)
    _check_columns(prep, jac)
    history = []
    damping = 1e-3 * float(np.max(np.sum(jac * jac, axis=0)))
    seconds = compile_s  # wall time of the evaluations that produced the current point (the first: compile + run)
    for k in range(prep.problem.max_iterations + 1):
        cost = 0.5 * float(r @ r)
        converged = bool(np.all(np.abs(r) <= 1.0))
        if converged or k == prep.problem.max_iterations:
            it = Iteration(k, start + scale * x, ach, r, None, _gauss_newton_step(jac, r)[1], seconds)
            history.append(it)
            if callback:
                callback(it)
            return TargetingResult(0 if converged else 1, start + scale * x, ach, r, history, evaluations, **common)
        lm = prep.problem.method == "levenberg-marquardt"
        step, cond = _gauss_newton_step(jac, r, damping if lm else 0.0)
        it = Iteration(k, start + scale * x, ach, r, step, cond, seconds)
        history.append(it)
        if callback:
            callback(it)
        accepted = False
        t_eval = time.perf_counter()
        for _ in range(8):  # step halving (Newton) / damping increase (LM)
            x_try = np.clip(x + step, prep.lower, prep.upper)
            r_try, jac_try, (ach_try, st_try, fired_try) = value_and_jacobian(prep, x_try)
            evaluations += 1
            ok = st_try == 0 and fired_try and np.all(np.isfinite(r_try)) and np.all(np.isfinite(jac_try))
            cost_try = 0.5 * float(r_try @ r_try) if ok else np.inf
            if lm:
                predicted = cost - 0.5 * float(np.sum((r + jac @ (x_try - x)) ** 2))
                rho = (cost - cost_try) / predicted if predicted > 0 else -1.0
                if ok and rho > 0:
                    damping *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                    accepted = True
                else:
                    damping *= 4.0
                    step, _ = _gauss_newton_step(jac, r, damping)
            elif ok and cost_try < cost:
                accepted = True
            else:
                step = 0.5 * step
            if accepted:
                x, r, jac, ach = x_try, r_try, jac_try, ach_try
                break
        seconds = time.perf_counter() - t_eval
        if not accepted:
            it = Iteration(k + 1, start + scale * x, ach, r, None, cond, seconds)
            history.append(it)
            if callback:
                callback(it)
            return TargetingResult(2, start + scale * x, ach, r, history, evaluations, **common)
    raise AssertionError("unreachable")


def target(spec, problem: TargetingProblem | None = None, *, program=None, callback=None) -> TargetingResult:
    """Target ``spec`` (its ``[targeting]`` section unless ``problem`` is given)."""
    if problem is None:
        if getattr(spec, "targeting", None) is None:
            raise deck_error("targeting", "missing (the deck has no [targeting] section)")
        problem = problem_from_deck(spec.targeting)
    return solve(prepare(spec, problem, program), callback=callback)


def targeted_spec(spec, result: TargetingResult):
    """``spec`` with the varied values replaced by the result's (and no ``[targeting]`` section)."""
    for path, v in zip(result.paths, result.values):
        spec = with_deck_value(spec, path, float(v))
    return spec


def format_iteration(it: Iteration, labels: Sequence[str], header=False) -> str:
    """One row of the iteration table (the header first with ``header``)."""
    lines = []
    if header:
        lines.append(f"{'it':>3}  {'max|r|':>10}  {'|step|':>10}  {'cond(J)':>10}  {'t [s]':>7}  residuals (tolerance units: "
                     + ", ".join(labels) + ")")
    step = "" if it.step is None else f"{np.linalg.norm(it.step):.3e}"
    lines.append(f"{it.k:>3}  {np.max(np.abs(it.residual)):>10.3e}  {step:>10}  {it.condition:>10.3e}  "
                 f"{it.seconds:>7.1f}  " + " ".join(f"{v:+.3e}" for v in it.residual))
    return "\n".join(lines)


# --- the targeted deck: the original text with the varied values substituted --------------------------

_NUMBER = r"[-+]?(?:\d[\d_]*\.?[\d_]*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?|inf|nan)"
_HEADER = re.compile(r"^\s*\[\[?\s*([A-Za-z0-9_.\"]+)\s*\]\]?", re.M)


def _sections(text):
    """``[(header name, is array, start, end)]`` of every table header in ``text`` (body from start to end)."""
    heads = [(m.group(1), m.group(0).lstrip().startswith("[["), m.start(), m.end()) for m in _HEADER.finditer(text)]
    return [(name, arr, s, heads[i + 1][2] if i + 1 < len(heads) else len(text)) for i, (name, arr, s, _) in
            enumerate(heads)]


def _value_span(text, start, end, key, element=None, occurrence=0):
    """Span of the number assigned to ``key`` (its ``element``-th entry when the value is an array;
    the ``occurrence``-th assignment) between ``start`` and ``end`` of ``text``; None if not found."""
    body = text[start:end]
    hits = list(re.finditer(rf"(?<![A-Za-z0-9_]){re.escape(key)}\s*=\s*", body))
    hits = [h for h in hits if "#" not in body[body.rfind("\n", 0, h.start()) + 1:h.start()]]
    if len(hits) <= occurrence:
        return None
    pos = hits[occurrence].end()
    if element is None:
        m = re.compile(_NUMBER).match(body, pos)
        return None if m is None else (start + m.start(), start + m.end())
    if not body.startswith("[", pos):
        return None
    for i, m in enumerate(re.compile(_NUMBER).finditer(body, pos + 1)):
        if i == element:
            return start + m.start(), start + m.end()
    return None


def _span_of_path(text, spec, path):
    """Where the deck text gives the value at ``path`` (the grammar of :mod:`flightsim_jax.studies.paths`)."""
    parts = re.findall(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)", path)
    idx = [[int(i) for i in re.findall(r"\d+", b)] for _, b in parts]
    names = [a for a, _ in parts]
    secs = _sections(text)
    if names[0] == "initial":
        sec = next((s for s in secs if s[0] == "initial"), None)
        return sec and _value_span(text, sec[2], sec[3], names[1], (idx[1] or [None])[0])
    if names[0] == "tables":
        sec = next((s for s in secs if s[0] == f"tables.{names[1]}"), None)
        return sec and _value_span(text, sec[2], sec[3], names[2], (idx[2] or [None])[0])
    if names[0] != "events":
        return None
    event_names = [e.name for e in spec.events]
    k, rest, rest_idx = (idx[0][0], names[1:], idx[1:]) if idx[0] else (event_names.index(names[1]), names[2:], idx[2:])
    starts = [i for i, s in enumerate(secs) if s[0] == "events" and s[1]]
    first = starts[k]
    last = starts[k + 1] if k + 1 < len(starts) else next(
        (i for i in range(first + 1, len(secs)) if not secs[i][0].startswith("events.")), len(secs))
    block = secs[first:last]
    if rest[0] == "criteria":
        j = rest_idx[0][0]
        own = block[0]
        span = _value_span(text, own[2], own[3], "criteria")
        if span is not None or re.search(r"(?m)^\s*criteria\s*=", text[own[2]:own[3]]):
            return _value_span(text, own[2], own[3], "target", occurrence=j)
        crit = [s for s in block if s[0] == "events.criteria"]
        return _value_span(text, crit[j][2], crit[j][3], "target") if j < len(crit) else None
    if rest[0] in ("delta_v", "delta_mass"):
        own = block[0]
        return _value_span(text, own[2], own[3], rest[0], (rest_idx[0] or [None])[0])
    slot, param = rest[0], rest[1]
    sec = next((s for s in block if s[0] == f"events.inputs.{slot}"), None)
    return sec and _value_span(text, sec[2], sec[3], param, (rest_idx[1] or [None])[0])


def targeted_deck_text(text: str, spec, result: TargetingResult) -> str:
    """The deck ``text`` with each varied value replaced by the result's (``repr`` of the float, so the written
    deck reproduces the point exactly); checked by re-parsing: the new deck equals ``targeted_spec``."""
    import tomllib

    from ..mission.deck import parse_deck

    spans = []
    for path, v in zip(result.paths, result.values):
        span = _span_of_path(text, spec, path)
        if span is None:
            raise InputError(f"{path}: could not find its value in the deck text to substitute")
        spans.append((span, repr(float(v))))
    for (s, e), new in sorted(spans, reverse=True):
        text = text[:s] + new + text[e:]
    got = parse_deck(tomllib.loads(text), source=spec.name)
    same = all(float(deck_value(got, p)) == float(v) for p, v in zip(result.paths, result.values))
    back, orig = got, spec  # every other field unchanged: put the deck's values back on both sides and compare
    for p in result.paths:
        back, orig = with_deck_value(back, p, deck_value(spec, p)), with_deck_value(orig, p, deck_value(spec, p))
    if not same or repr(dataclasses.replace(back, name="")) != repr(dataclasses.replace(orig, name="")):
        raise InputError("the targeted deck text does not re-parse to the targeted values (a varied value is given "
                         "in a form the substitution does not handle)")
    return text

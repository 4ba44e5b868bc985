"""Derivatives of the four-stage mission's final orbit through every event (issue 6, item 3).

The final semi-major axis and eccentricity are differentiated w.r.t. three inputs that act before E5 and so
reach every later event through the guided E5 cut-off: the stage-1 vacuum thrust (E1), the stage-3 vacuum
Isp (E4) and the pitch-over angle of E1's constant-attitude guidance. Forward mode (``diffrax.ForwardMode``),
reverse mode (the checkpointed adjoint) and central differences with Richardson extrapolation are compared, all on
one discrete flight: the deck's adaptive step sequence, recorded once at the deck's values (``record_steps``) and
flown again by each (see :class:`~flightsim_jax.executive.trajectory.StepRecord`).

Cost: the mission's shared derivative programs (:mod:`flightsim_jax.executive.derivatives`: the flight's
forward-mode and reverse-mode programs, the replayed flight and the recording run), the same ones the bundled
deck's targeting compiles; no output grid. The finite differences fly the replayed flight.
"""

from importlib import resources

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax._math.orbits import orbital_elements
from flightsim_jax.executive.switch import Switch
from flightsim_jax.executive import derivatives
from flightsim_jax.executive.trajectory import record_steps
from flightsim_jax.gnc.guidance import ConstantAttitude
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.vehicle.propulsion import RocketEngine

from error_models import richardson, value_noise

DECK = resources.files("flightsim_jax").joinpath("missions/four_stage.toml")
PARAMETERS = ("stage-1 thrust_vac [N]", "stage-3 isp_vac [s]", "E1 pitch [rad]")
OUTPUTS = ("final semi-major axis [m]", "final eccentricity [-]")


def _candidate(slot, cls):
    """Index of the (only) candidate of class ``cls`` in a switched slot."""
    assert isinstance(slot, Switch)
    (i,) = [i for i, c in enumerate(slot.candidates) if isinstance(c, cls)]
    return i


class _Parameters(eqx.Module):
    """``parameters(x)``: the Program with x = (stage-1 vacuum thrust [N], stage-3 vacuum Isp [s], E1 pitch [rad])
    set (E1's values live both in ``models`` and in table row 0; the stage-3 Isp in the table row of E4, which
    ignites stage 3). An equinox Module, so that the shared derivative programs see it as data."""

    program: object
    k4: int = eqx.field(static=True)
    rocket: int = eqx.field(static=True)
    guidance: int = eqx.field(static=True)

    def leaves(self, p):
        rocket, rocket_tab = p.models.propulsion.candidates[self.rocket], p.table.propulsion.candidates[self.rocket]
        guid, guid_tab = p.models.guidance.candidates[self.guidance], p.table.guidance.candidates[self.guidance]
        return rocket.thrust_vac, rocket_tab.thrust_vac, rocket_tab.isp_vac, guid.pitch, guid_tab.pitch

    def __call__(self, x):
        _, thrust_tab, isp_tab, _, pitch_tab = self.leaves(self.program)
        return eqx.tree_at(self.leaves, self.program, (x[0], thrust_tab.at[0].set(x[0]), isp_tab.at[self.k4].set(x[1]),
                                                      x[2], pitch_tab.at[0].set(x[2])))

    def x0(self):
        thrust, _, isp_tab, pitch, _ = self.leaves(self.program)
        return jnp.stack([thrust, isp_tab[self.k4], pitch])


def _parameters(program):
    k4 = program.layout.event_names.index("E4")
    ir = _candidate(program.models.propulsion, RocketEngine)
    ig = _candidate(program.models.guidance, ConstantAttitude)
    assert int(program.models.guidance.index) == ig, "E1 must select constant-attitude guidance"
    assert bool(program.mask.propulsion.candidates[ir].isp_vac[k4]), "E4 must set the stage-3 Isp"
    return _Parameters(program, k4, ir, ig)


def _final_orbit(result, mu):
    el = orbital_elements(result.y_final.r, result.y_final.v, mu)
    return jnp.stack([el["semi_major_axis"], el["eccentricity"]])


def _gradient_program():
    """The bundled deck without its output grid (the solver settings as bundled: adaptive tsit5), as targeting
    builds it: the same structure, so the same compiled derivative programs."""
    spec = load_deck(DECK)
    return build_mission(spec.without_output_grid())


def _jacobian(problem, mode):
    jac, result = derivatives.output_jacobian(problem["parameters"], problem["x0"], problem["final_orbit"],
                                              problem["record"], mode)
    return dict(jac=jac, value=np.asarray(problem["final_orbit"](result)), status=int(result.status),
                fired=np.asarray(result.fired))


@pytest.fixture(scope="module")
def problem():
    """The forward-mode Jacobian at the deck's values, on the step sequence recorded there, through the mission's
    shared derivative programs (those targeting uses)."""
    program = _gradient_program()
    parameters = _parameters(program)
    _, record = record_steps(program)
    problem = dict(program=program, parameters=parameters, x0=np.asarray(parameters.x0()), record=record,
                   final_orbit=jax.tree_util.Partial(_final_orbit, mu=program.models.gravity.mu()))
    forward = _jacobian(problem, "forward")
    return dict(problem, jac_fwd=forward["jac"], value=forward["value"], status=forward["status"],
                fired=forward["fired"])


@pytest.fixture(scope="module")
def reverse(problem):
    return _jacobian(problem, "reverse")


def test_every_event_fires_and_every_entry_is_nonzero(problem):
    """The derivatives cross every event: the mission completes through E10 with R1 fired, and each
    parameter (all set before E5) moves both final elements."""
    names = problem["program"].layout.event_names
    assert problem["status"] == 0
    fired = {n for n, f in zip(names, problem["fired"]) if f}
    assert {f"E{k}" for k in range(1, 11)} | {"R1"} <= fired
    assert np.all(np.isfinite(problem["jac_fwd"])) and np.all(problem["jac_fwd"] != 0.0)


ULP_MOVES = tuple((i, k) for i in range(3) for k in (-3, -1, 1, 2))
"""Moves of the inputs, each one parameter by k units in the last place, over which float64's resolution of the
Jacobian is measured (:func:`_rounding_resolution`). Twelve samples: the response to a single one-ulp move is one
draw of the rounding, which differs from CPU to CPU by a factor of eight (the eccentricity row moved by 2.5e-9 on one
machine, 1.7e-8 on another, where the forward-reverse gap was 2.2e-8 and 2.0e-8)."""
FWD_REV_MARGIN = 2.0
"""Forward vs reverse mode on the recorded step sequence, each entry relative, is bounded by this times the sum of
the two programs' resolutions of it.

Error model: both programs differentiate the same discrete flight, so in exact arithmetic they agree; each one's
rounding moves its result by up to its resolution (the largest response to the :data:`ULP_MOVES`, which change the
exact derivative by ~1e-15 relative), so the gap is at most the sum. The margin covers a rounding tail the twelve
(forward) and four (reverse) samples did not reach. The package's XLA flags
(:data:`flightsim_jax._config.FAST_CPU_COMPILE_FLAGS`) are in force; the issue's 1e-9 was met under XLA's default
fusion emitters (9.3e-10) by arithmetic that happened to round alike in the two programs, not by a finer resolution.

Before the replay (each mode on its own adaptive steps) the gap was 1.27e-6: the two compiled programs' primal
solves differ in the last bits, which flips some accept/reject decisions of the step-size controller, and each
mode differentiated its own step sequence: that comparison (the bound's failing case) exceeds it twentyfold.

The semi-major axis row is a cancellation residue: E9 cuts the burn off on the semi-major axis, so what is left
(7.8e-9 m/N, -1.2e-4 m/s, 0.26 m/rad) is ~1e-8 of the unconstrained derivative, and both its gap and its resolution
(2.6e-7 to 1.7e-6 relative, measured) are rounding of the terms that cancelled."""
def test_forward_equals_reverse(problem, reverse):
    assert reverse["status"] == 0
    gap_a = abs(reverse["value"][0] / problem["value"][0] - 1)
    gap_e = abs(reverse["value"][1] - problem["value"][1])
    gap = np.abs(problem["jac_fwd"] - reverse["jac"]) / np.abs(reverse["jac"])
    print(f"primal a, e: {gap_a:.3g}, {gap_e:.3g}; forward vs reverse, relative per entry (rows {OUTPUTS}, "
          f"columns {PARAMETERS}):\n{gap}")
    # the two programs' primal solutions (measured with the guided deck: 3.0e-13 relative in a, 3.4e-14 in e)
    assert gap_a < 9e-13
    assert gap_e < 1e-13
    forward_resolution = _rounding_resolution(problem, "forward", problem["jac_fwd"], ULP_MOVES)
    reverse_resolution = _rounding_resolution(problem, "reverse", reverse["jac"], ((0, 1), (0, -1), (2, 1), (2, -1)))
    print(f"resolution (largest response to an ulp move, relative per entry): forward {forward_resolution}, "
          f"reverse {reverse_resolution}")
    bound = FWD_REV_MARGIN * (forward_resolution + reverse_resolution)
    assert np.all(gap < bound), (gap, bound)


def _rounding_resolution(problem, mode, jac, moves):
    """float64's resolution of the ``mode`` Jacobian ``jac`` at the deck's values (the compiled program, new data):
    the largest relative change of each entry when one parameter moves by k units in the last place, over ``moves``
    ((parameter, k), ...)."""
    responses = []
    for i, k in moves:
        x = problem["x0"].copy()
        for _ in range(abs(k)):
            x[i] = np.nextafter(x[i], np.copysign(np.inf, k))
        moved = _jacobian(dict(problem, x0=x), mode)["jac"]
        responses.append(np.abs(moved - jac) / np.abs(jac))
    return np.max(responses, axis=0)


FD_RELATIVE_STEP = (1e-4, 3e-4, 3e-5)
"""Finite-difference steps relative to each parameter (stage-1 thrust, stage-3 Isp, pitch), from a scan of
relative steps 3e-3 ... 1e-5 (below): where neighbouring steps agree best."""
FD_MARGIN = 3.0
"""Richardson-extrapolated central differences of the replayed flight vs forward mode, d(eccentricity)/d(each
parameter), relative, are bounded by this times the error model of :mod:`error_models`: the truncation estimate
``|R(h) - R(h/2)|`` plus the noise term ``3 delta / h``, ``delta`` the replayed eccentricity's deviation from a
smooth curve over ``[x - h, x + h]`` (9 values), both measured in the run. The margin covers a noise the quartic
fit sees partly as curve, and the O(h^4) term's estimate from two levels.

The differences fly the recorded step sequence too, so the flight is a smooth function of the parameters and
the differences converge; what is left is the event times' bisection tolerance (1e-12 s), rounding, and the
curvature of the guided cut-offs, which move with the inputs. Measured on the AMD EPYC CI machine: errors 1.2e-6,
5.8e-7, 1.3e-6 (over relative steps 3e-3 ... 1e-5 the error was smallest at these steps; larger ones leave the
linear range, moving the guided cut-offs by seconds). Before the replay, on each perturbed flight's own adaptive
steps, the floors were 1.7e-4, 9.8e-5, 2.0e-4: the step sizes move with the parameters, which the differences see
and the derivatives do not. The semi-major axis is not compared: E9 fires on it, so its derivatives lie below the
finite differences' noise floor."""


def test_eccentricity_jacobian_matches_richardson_differences(problem):
    x0 = problem["x0"]

    def value(x):  # the replayed flight (the one the derivatives are of), compiled once
        flown = derivatives.replay(derivatives.evaluate_at(problem["parameters"], jnp.asarray(x)), problem["record"])
        return np.asarray(derivatives.evaluate_at(problem["final_orbit"], flown))

    errors, bounds = [], []
    for i in range(3):
        h = FD_RELATIVE_STEP[i] * abs(x0[i])
        along = lambda t: value(x0 + t * np.eye(3)[i])[1]  # noqa: E731  (eccentricity, parameter i moved by t)
        rich, finer = richardson(along, 0.0, h), richardson(along, 0.0, 0.5 * h)
        g = problem["jac_fwd"][1, i]
        errors.append(abs(rich - g) / abs(g))
        bounds.append(FD_MARGIN * (abs(rich - finer) + 3.0 * value_noise(along, 0.0, h, 9) / h) / abs(g))
    print(f"d(eccentricity)/d{PARAMETERS}: Richardson FD vs forward mode, relative: {errors}; bounds {bounds}")
    assert np.all(np.asarray(errors) < np.asarray(bounds)), (errors, bounds)

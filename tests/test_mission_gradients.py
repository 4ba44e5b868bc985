"""Derivatives of the four-stage mission's final orbit through every event (issue 6, item 3).

The final semi-major axis and eccentricity are differentiated w.r.t. three inputs that act before E5 and so
reach every later event through the guided E5 cut-off: the stage-1 vacuum thrust (E1), the stage-3 vacuum
Isp (E4) and the pitch-over angle of E1's constant-attitude guidance. Forward mode (``jacfwd`` with
``diffrax.ForwardMode``), reverse mode (``jacrev``, the default checkpointed adjoint) and central
differences with Richardson extrapolation are compared, all on one discrete flight: the deck's adaptive
step sequence, recorded once at the deck's values (``record_steps``) and flown again by each
(``run_mission(..., steps=record)``; see :class:`~flightsim_jax.executive.trajectory.StepRecord`).

Cost: one compiled program per mode (module-scoped) and the recording run, the three parameters at once, no
output grid. The finite differences reuse the forward-mode program (its primal output), so they need no
compile of their own.
"""

import dataclasses
from importlib import resources

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax._math.orbits import orbital_elements
from flightsim_jax.executive.switch import Switch
from flightsim_jax.executive.trajectory import record_steps, run_mission
from flightsim_jax.gnc.guidance import ConstantAttitude
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.vehicle.propulsion import RocketEngine

DECK = resources.files("flightsim_jax").joinpath("missions/four_stage.toml")
PARAMETERS = ("stage-1 thrust_vac [N]", "stage-3 isp_vac [s]", "E1 pitch [rad]")
OUTPUTS = ("final semi-major axis [m]", "final eccentricity [-]")


def _candidate(slot, cls):
    """Index of the (only) candidate of class ``cls`` in a switched slot."""
    assert isinstance(slot, Switch)
    (i,) = [i for i, c in enumerate(slot.candidates) if isinstance(c, cls)]
    return i


def _parameter_access(program):
    """``(with_x, x0)``: ``with_x(program, x)`` sets x = (stage-1 vacuum thrust [N], stage-3 vacuum Isp [s],
    E1 pitch [rad]) in the Program (E1's values live both in ``models`` and in table row 0; the stage-3
    Isp in the table row of E4, which ignites stage 3); ``x0`` the deck's values."""
    k4 = program.layout.event_names.index("E4")
    ir = _candidate(program.models.propulsion, RocketEngine)
    ig = _candidate(program.models.guidance, ConstantAttitude)
    assert int(program.models.guidance.index) == ig, "E1 must select constant-attitude guidance"
    assert bool(program.mask.propulsion.candidates[ir].isp_vac[k4]), "E4 must set the stage-3 Isp"

    def leaves(p):
        rocket, rocket_tab = p.models.propulsion.candidates[ir], p.table.propulsion.candidates[ir]
        guid, guid_tab = p.models.guidance.candidates[ig], p.table.guidance.candidates[ig]
        return rocket.thrust_vac, rocket_tab.thrust_vac, rocket_tab.isp_vac, guid.pitch, guid_tab.pitch

    def with_x(p, x):
        _, thrust_tab, isp_tab, _, pitch_tab = leaves(p)
        return eqx.tree_at(leaves, p, (x[0], thrust_tab.at[0].set(x[0]), isp_tab.at[k4].set(x[1]), x[2],
                                       pitch_tab.at[0].set(x[2])))

    thrust, _, isp_tab, pitch, _ = leaves(program)
    return with_x, jnp.stack([thrust, isp_tab[k4], pitch])


def _gradient_program():
    """The bundled deck without its output grid (the solver settings as bundled: adaptive tsit5)."""
    spec = load_deck(DECK)
    return build_mission(dataclasses.replace(spec, output=dataclasses.replace(spec.output, dt=0.0)))


@pytest.fixture(scope="module")
def problem():
    """The forward-mode Jacobian at the deck's values, and the compiled forward-mode program (its primal
    output serves the finite differences), all on the step sequence recorded at the deck's values."""
    program = _gradient_program()
    with_x, x0 = _parameter_access(program)
    mu = program.models.gravity.mu()
    _, record = jax.jit(record_steps)(program)

    def final_orbit(x, adjoint):
        r = run_mission(with_x(program, x), adjoint=adjoint, steps=record)
        el = orbital_elements(r.y_final.r, r.y_final.v, mu)
        out = jnp.stack([el["semi_major_axis"], el["eccentricity"]])
        return out, (out, r.status, r.fired, r.log.steps)

    forward = jax.jit(jax.jacfwd(lambda x: final_orbit(x, diffrax.ForwardMode()), has_aux=True))
    jac, (value, status, fired, steps) = jax.device_get(forward(x0))
    return dict(program=program, x0=np.asarray(x0), forward=forward, final_orbit=final_orbit, jac_fwd=np.asarray(jac),
                value=np.asarray(value), status=int(status), fired=np.asarray(fired), steps=np.asarray(steps))


@pytest.fixture(scope="module")
def reverse(problem):
    jac, (value, status, _, steps) = jax.device_get(
        jax.jit(jax.jacrev(lambda x: problem["final_orbit"](x, None), has_aux=True))(jnp.asarray(problem["x0"])))
    return dict(jac=np.asarray(jac), value=np.asarray(value), status=int(status), steps=np.asarray(steps))


def test_every_event_fires_and_every_entry_is_nonzero(problem):
    """The derivatives cross every event: the mission completes through E10 with R1 fired, and each
    parameter (all set before E5) moves both final elements."""
    names = problem["program"].layout.event_names
    assert problem["status"] == 0
    fired = {n for n, f in zip(names, problem["fired"]) if f}
    assert {f"E{k}" for k in range(1, 11)} | {"R1"} <= fired
    assert np.all(np.isfinite(problem["jac_fwd"])) and np.all(problem["jac_fwd"] != 0.0)


FWD_REV_RTOL = {"a": 1.5e-6, "e": 3e-9}
"""Forward vs reverse mode on the recorded step sequence, relative per entry, per row: 3x the worst measured.
Measured (columns thrust, Isp, pitch): eccentricity 6.1e-10, 9.1e-10, 8.2e-10, inside the issue's 1e-9;
semi-major axis 1.6e-7, 4.8e-7, 6.3e-8.

The semi-major-axis row is a cancellation residue: E9 cuts the burn off on the semi-major axis, so what is left
(7.8e-9 m/N, -1.2e-4 m/s, 0.26 m/rad) is ~1e-8 of the unconstrained derivative, and its relative gap is rounding
of the terms that cancelled. (How finely float64 resolves these derivatives at all: moving one input by one unit
in the last place moves the forward-mode Jacobian by 1.2e-7, 1.9e-7, 1.5e-7 in the semi-major-axis row and
1.6e-8, 8e-12, 3.6e-9 in the eccentricity row.)

Before the replay (each mode on its own adaptive steps) the gap was 1.27e-6: the two compiled programs' primal
solves differ in the last bits, which flips some accept/reject decisions of the step-size controller, and each
mode differentiated its own step sequence: that comparison (the bound's failing case) exceeds these bounds by
three orders of magnitude."""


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
    assert np.all(gap[0] < FWD_REV_RTOL["a"]) and np.all(gap[1] < FWD_REV_RTOL["e"]), gap


FD_RELATIVE_STEP = (1e-4, 3e-4, 3e-5)
"""Finite-difference steps relative to each parameter (stage-1 thrust, stage-3 Isp, pitch), from a scan of
relative steps 3e-3 ... 1e-5 (below): where neighbouring steps agree best."""
FD_RTOL_ECCENTRICITY = (3.5e-6, 1.8e-6, 3.9e-6)
"""Richardson-extrapolated central differences of the replayed flight vs forward mode, d(eccentricity)/d(each
parameter), relative: 3x the worst of two measurements, 1.17e-6, 5.8e-7, 1.27e-6 (the differences of the
forward-mode program's primal, as here: 1.17e-6, 2.5e-7, 4.8e-7; of a separately compiled primal: 3.9e-7,
5.8e-7, 1.27e-6: at these steps the differences are at the flight's noise, which moves with the compile).

The differences fly the recorded step sequence too, so the flight is a smooth function of the parameters and
the differences converge. Measured over relative steps 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5: thrust 5.4e-5,
4.0e-4, 8.4e-5, 3.9e-7, 1.1e-6, 5.0e-6; Isp 7.3e-5, 2.5e-6, 5.8e-7, 1.0e-6, 5.7e-6, 5.4e-6; pitch 3.7e-5,
1.3e-4, 8.1e-5, 3.2e-6, 1.3e-6, 1.5e-6. Larger steps leave the linear range (they move the guided cut-offs
by seconds); smaller ones meet the flight's own noise, ~5e-11 relative in the eccentricity (the event times'
bisection tolerance, 1e-12 s, and rounding). The issue's 1e-6 is reached to within a factor of 1.3. Before the replay, on each perturbed flight's own adaptive steps, the floors were 1.7e-4, 9.8e-5,
2.0e-4: the step sizes move with the parameters, which the differences see and the derivatives do not.
The semi-major axis is not compared: E9 fires on it, so its derivatives lie below the finite differences'
noise floor."""


def test_eccentricity_jacobian_matches_richardson_differences(problem):
    forward, x0 = problem["forward"], problem["x0"]

    def value(x):
        return np.asarray(forward(jnp.asarray(x))[1][0])

    def central(i, h):
        e = np.zeros(3)
        e[i] = h
        return (value(x0 + e) - value(x0 - e)) / (2 * h)

    errors = []
    for i in range(3):
        h = FD_RELATIVE_STEP[i] * abs(x0[i])
        rich = (4 * central(i, 0.5 * h) - central(i, h)) / 3
        errors.append(abs(rich[1] - problem["jac_fwd"][1, i]) / abs(problem["jac_fwd"][1, i]))
    print(f"d(eccentricity)/d{PARAMETERS}: Richardson FD vs forward mode, relative: {errors}")
    assert np.all(np.asarray(errors) < np.asarray(FD_RTOL_ECCENTRICITY)), errors

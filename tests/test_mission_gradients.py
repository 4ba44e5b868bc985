"""Derivatives of the four-stage mission's final orbit through every event (issue 6, item 3).

The final semi-major axis and eccentricity are differentiated w.r.t. three inputs that act before E5 and so
reach every later event through the guided E5 cut-off: the stage-1 vacuum thrust (E1), the stage-3 vacuum
Isp (E4) and the pitch-over angle of E1's constant-attitude guidance. Forward mode (``jacfwd`` with
``diffrax.ForwardMode``), reverse mode (``jacrev``, the default checkpointed adjoint) and central
differences with Richardson extrapolation are compared.

Cost: one compiled program per mode (module-scoped), the three parameters at once, no output grid. The
finite differences reuse the forward-mode program (its primal output), so they need no compile of their own.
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
from flightsim_jax.executive.trajectory import run_mission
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
    output serves the finite differences)."""
    program = _gradient_program()
    with_x, x0 = _parameter_access(program)
    mu = program.models.gravity.mu()

    def final_orbit(x, adjoint):
        r = run_mission(with_x(program, x), adjoint=adjoint)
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


FWD_REV_RTOL = 3e-6
"""Forward vs reverse mode, relative per entry. Measured: 1.27e-6 at most with the guided deck (9.1e-7 with the
earlier deck; rtol 1e-9). Not 1e-9: the two
modes are two compiled programs whose primal solves differ in the last bits (XLA fuses the ``lax`` while loop
of ``ForwardMode`` and the checkpointed loop of the default adjoint differently), which flips some adaptive
accept/reject decisions: the phases take different step sequences (``log.steps`` differ; final states
differ by 5e-14 in a, 1.5e-12 in e). Each mode is the exact derivative of its own discrete solution, and the
derivatives of two discrete solutions differ by the discretisation error of the tangent, which no step
controller bounds (the controller only looks at the primal error; diffrax also stop_gradients its step-size
factor). With constant steps (``solver.fixed_step``, measured on the deck cut at E7, 1 s steps,
outputs at E7) the step sequences coincide and the gap falls to 2e-9 in the thrust and pitch columns, but
not in the Isp column (1.9e-7); there Richardson differences (steps 1e-5 and 1e-6 relative, agreeing to
4e-6) also differ from both AD modes by 1.7e-4 in d|r|/d(Isp), while the thrust column matches them to
5e-7. A parameter that enters at an event (E4's table row) rather than at E1 looks mis-differentiated
somewhere: open (see the issue note)."""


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
    assert np.all(gap < FWD_REV_RTOL), gap


FD_RELATIVE_STEP = (3e-4, 3e-4, 3e-5)
"""Finite-difference steps relative to each parameter (stage-1 thrust, stage-3 Isp, pitch): the largest
that stay in the linear range (stage-1 thrust and the pitch-over move the stage-3 ignition a lot)."""
FD_RTOL_ECCENTRICITY = (5e-4, 3e-4, 6e-4)
"""Richardson-extrapolated central differences vs forward mode, d(eccentricity)/d(each parameter),
relative. Measured with the guided deck (PEG on stage 2, the terminal-safe stage-3 law): 1.66e-4, 9.8e-5,
1.99e-4 (with the earlier deck: 2.5e-4, 2.2e-3, 5.3e-5). Not 1e-6: the adaptive solution is a function of the step
sizes, which move smoothly with the parameters (the controller's factor is a smooth function of the error
estimate); the finite differences see that, the AD derivatives do not (diffrax stop_gradients the factor).
The effect is of the size of the solution's error, N rtol ~ 5e-7 relative in the velocity, i.e. ~5e-7 in
the eccentricity per unit change of the log step size, against de/d(ln p) ~ 1.6e-3, 1e-4, 8e-3: relative
floors of order 1e-4, 1e-3, 1e-5, as measured. With constant steps (deck cut at E7, 1 s) the thrust column
matches to 5e-7, which supports this; the Isp column then still differs by 2.8e-4 (de/d(Isp) at E7), the
open discrepancy noted at ``FWD_REV_RTOL``, which may make up part of the 2.2e-3 here.
The semi-major axis is not compared: E9 fires on it, so its derivatives (AD: ~7e-9 m/N,
-1.2e-4 m/s, 0.23 m/rad) lie below the finite differences' noise floor (FD spread over steps 1e-3 to 1e-5:
100 % and more)."""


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

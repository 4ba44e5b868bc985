"""The bundled deck's ascent (E1-E5: zero-lift boost, PEG/UPFG on stage 2, terminal-safe velocity-required
steering on stage 3 with its frozen terminal phase F5 and the monotone cut-off E5), nominal and a small
dispersed population (the 2,000-sample figures come from benchmarks/bench_population.py).

One compiled, vmapped program: 16 samples of the population dispersions (every stage's thrust, Isp, dry and
propellant mass, drag coefficient, density), sample 0 undispersed, outputs on a 0.1 s grid.
"""

import dataclasses
from importlib import resources

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from flightsim_jax.analysis import disperse_population, population_factors  # noqa: E402
from flightsim_jax.environment.earth import EllipsoidalEarth, ecef_from_eci, omega_eci, q_ecef_ned, q_eci_ecef  # noqa: E402
from flightsim_jax.environment.gravity import J2Gravity  # noqa: E402
from flightsim_jax._math.quaternion import quat_multiply  # noqa: E402
from flightsim_jax.executive.trajectory import run_mission  # noqa: E402
from flightsim_jax.gnc import Navigation, TerminalVelocityRequired, VelocityRequired  # noqa: E402
from flightsim_jax.mission.build import build_mission  # noqa: E402
from flightsim_jax.mission.deck import load_deck  # noqa: E402

DECK = resources.files("flightsim_jax").joinpath("missions/four_stage.toml")
PARKING = 185.0e3  # [m] above the equatorial radius
R_T = 6378137.0 + PARKING
OUT = ("guidance.pitch", "guidance.yaw", "guidance.t_go", "guidance.v_go_magnitude", "guidance.v_go_axial")
N = 16


@pytest.fixture(scope="module")
def ascent():
    spec = load_deck(DECK)
    names = [e.name for e in spec.events]
    spec = dataclasses.replace(
        spec, events=tuple(spec.events[: names.index("E5") + 1]),
        output=dataclasses.replace(spec.output, dt=0.1, quantities=OUT),
        solver=dataclasses.replace(spec.solver, t_max=600.0),
    )
    program = build_mission(spec)
    factors = population_factors(11, N, 4)
    factors = jax.tree.map(lambda x: x.at[0].set(1.0), factors)  # sample 0: the nominal vehicle
    run = jax.jit(jax.vmap(lambda f: run_mission(disperse_population(program, f))))
    return program, jax.device_get(run(factors))


def _slot(program, res, name, i=0):
    k = program.layout.event_names.index(name)
    slots = np.where(np.asarray(res.log.index[i]) == k)[0]
    assert len(slots) == 1, f"{name} fired {len(slots)} times in sample {i}"
    return int(slots[0])


def test_nominal_parking_orbit(ascent):
    """The nominal parking orbit: both apsides within 0.5 km of 185 km, with the cut-off aimed at the target
    itself (no offsets, no backup criteria), ended by the cut-off and not by burn-out."""
    program, res = ascent
    assert int(res.status[0]) == 0
    k = _slot(program, res, "E5")
    apo = float(res.log.summary_minus["apoapsis_altitude"][0, k])
    peri = float(res.log.summary_minus["periapsis_altitude"][0, k])
    print("nominal parking orbit [km]", apo / 1e3, peri / 1e3)
    assert abs(apo - PARKING) < 0.5e3 and abs(peri - PARKING) < 0.5e3
    burnout = 1500.0 + 3000.0 + 2000.0 + 10000.0  # payload, stages 3-4 dry, stage-4 propellant [kg]
    assert float(res.log.minus.m[0, k]) - burnout > 500.0  # cut off with propellant left


def test_guidance_outputs_continuous_through_the_terminal_phase(ascent):
    """Across the freeze F5 no guidance output jumps by more than 3x the largest step (0.1 s grid) it takes on
    either side of it (the seed law flipped the thrust by 180 deg and t_go changed meaning at cut-off)."""
    program, res = ascent
    t = np.asarray(res.grid[0])
    t_f = float(res.log.time[0, _slot(program, res, "F5")])
    t_e = float(res.log.time[0, _slot(program, res, "E5")])
    assert 1.0 < t_e - t_f < 3.0  # the frozen phase lasts about the 2 s of t_go it froze at
    i = int(np.searchsorted(t, t_f))  # t[i-1] < t_f <= t[i]
    before = slice(i - 11, i - 1)
    frozen = slice(i, int(np.searchsorted(t, t_e)) - 1)
    for name in OUT:
        q = np.asarray(res.history[name][0])
        step = np.abs(np.diff(q))
        reference = max(step[before].max(), step[frozen].max())
        print(name, "jump across F5", step[i - 1], "largest step beside it", reference)
        assert step[i - 1] <= 3.0 * reference, name


def _navigation(t, y):
    earth, gravity = EllipsoidalEarth(), J2Gravity()
    geo = earth.geodetic_from_ecef(ecef_from_eci(earth, t, y.r))
    q_eci_ned = quat_multiply(q_eci_ecef(earth, t), q_ecef_ned(geo.latitude, geo.longitude))
    return Navigation(jnp.asarray(t), y.r, y.v, y.v - jnp.cross(omega_eci(earth), y.r), y.q, y.w, y.m, geo.latitude,
                      geo.longitude, geo.altitude, q_eci_ned, gravity(y.r), gravity.mu())


def test_cutoff_time_is_exact(ascent):
    """The terminal law rebuilt from the attitude logged at F5 and evaluated at the logged E5 state: the
    velocity to be gained along the frozen thrust axis is zero there to within 1e-9 s of thrust acceleration."""
    program, res = ascent
    kf, ke = _slot(program, res, "F5"), _slot(program, res, "E5")
    y_f = jax.tree.map(lambda a: jnp.asarray(a[0, kf]), res.log.minus)
    y_e = jax.tree.map(lambda a: jnp.asarray(a[0, ke]), res.log.minus)
    law = TerminalVelocityRequired(q_eci_ref=y_f.q, target_radius=R_T, thrust=445.0e3, isp=316.0)
    cmd = law(_navigation(float(res.log.time[0, ke]), y_e))
    accel = 445.0e3 / float(y_e.m)
    print("v_go_axial at cut-off", float(cmd.v_go_axial), "m/s =", float(cmd.v_go_axial) / accel, "s")
    assert abs(float(cmd.v_go_axial)) / accel < 1e-9


def test_guidance_command_continuous_at_the_freeze(ascent):
    """At F5 the executive switches from the steering law to the frozen terminal law: the two laws, rebuilt from
    the deck's values and evaluated at the logged t⁻ and t⁺ states of sample 0, give the same command (attitude,
    v_go, t_go, v_go_axial) to rounding."""
    program, res = ascent
    kf = _slot(program, res, "F5")
    t = float(res.log.time[0, kf])
    y_minus = jax.tree.map(lambda a: jnp.asarray(a[0, kf]), res.log.minus)
    y_plus = jax.tree.map(lambda a: jnp.asarray(a[0, kf]), res.log.plus)
    steer = VelocityRequired(target_radius=R_T, thrust=445.0e3, isp=316.0)(_navigation(t, y_minus))
    frozen = TerminalVelocityRequired(q_eci_ref=y_minus.q, target_radius=R_T, thrust=445.0e3,
                                      isp=316.0)(_navigation(t, y_plus))
    np.testing.assert_allclose(np.asarray(steer.q_eci_body), np.asarray(y_minus.q), atol=1e-12)  # the acting attitude
    np.testing.assert_allclose(np.asarray(frozen.q_eci_body), np.asarray(steer.q_eci_body), atol=1e-12)
    np.testing.assert_allclose(np.asarray(frozen.v_go), np.asarray(steer.v_go), atol=1e-9)
    np.testing.assert_allclose(float(frozen.t_go), float(steer.t_go), atol=1e-9)
    np.testing.assert_allclose(float(frozen.v_go_axial), float(steer.v_go_axial), atol=1e-9)
    assert abs(float(steer.t_go) - 2.0) < 1e-8  # F5 is where t_go fell through 2 s


def test_dispersed_population_reaches_orbit_without_chatter(ascent):
    """16 dispersed samples: each ends at the cut-off with both apsides within 5 km of 185 km, and in every phase
    the largest step count is at most 3x the median (under vmap the batch pays the largest)."""
    program, res = ascent
    assert np.all(np.asarray(res.status) == 0)
    index = np.asarray(res.log.index)
    k5 = program.layout.event_names.index("E5")
    slot = np.argmax(index == k5, axis=1)
    rows = np.arange(N)
    apo = np.asarray(res.log.summary_minus["apoapsis_altitude"])[rows, slot]
    peri = np.asarray(res.log.summary_minus["periapsis_altitude"])[rows, slot]
    print("apoapsides [km]", np.round(apo / 1e3, 3), "periapsides [km]", np.round(peri / 1e3, 3))
    assert np.all(np.abs(apo - PARKING) < 5e3) and np.all(np.abs(peri - PARKING) < 5e3)
    steps = np.asarray(res.log.steps)
    for k, name in enumerate(program.layout.event_names[1:], start=1):
        s = steps[index == k]
        print(name, "steps median", np.median(s), "max", s.max())
        assert s.size == N and s.max() <= 3 * np.median(s), name

"""Checks of the benchmarks' baselines (run explicitly: ``pytest benchmarks/test_baselines.py``).

* ``_fourstage``: the twin's state derivative against the library's vector field (``flightsim_jax.dynamics.evaluate``
  with the deck's models built from the public model classes) for each guidance law of the deck (constant
  attitude, zero lift, PEG/UPFG ascent, terminal-safe velocity required and its frozen terminal phase), below and
  above 86 km, and the guidance outputs the criteria read (|v_go|, t_go, v_go along body x); the dispersed twin
  (the population factors on every stage) against ``disperse_population`` of the compiled deck; its U.S. 1976
  pressure / density / speed of sound against the library's atmosphere model. The twin runs interpreted here
  (``jit=False``: the same source numba compiles), so no numba compile is needed.
* ``_dopri5``: 5th-order convergence on a Kepler orbit and an event time located to the root finder's bracket.
"""

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numba  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import flightsim_jax  # noqa: E402,F401  (float64)
from flightsim_jax import Models, State, Table1D  # noqa: E402
from flightsim_jax.dynamics import ThreeDOFAttitude, evaluate  # noqa: E402
from flightsim_jax.environment import EllipsoidalEarth, J2Gravity, US1976Atmosphere  # noqa: E402
from flightsim_jax._math.quaternion import quat_from_euler321, rotate  # noqa: E402
from flightsim_jax.analysis import disperse_population, population_factors  # noqa: E402
from flightsim_jax.gnc.guidance import (ConstantAttitude, TerminalVelocityRequired, VelocityRequired,  # noqa: E402
                                        ZeroLift, launch_frame)
from flightsim_jax.gnc.peg import AscentGuidance  # noqa: E402
from flightsim_jax.mission.build import build_mission  # noqa: E402
from flightsim_jax.mission.deck import load_deck  # noqa: E402
from flightsim_jax.vehicle import MachTableDrag, RocketEngine, StagedMass  # noqa: E402

import _dopri5  # noqa: E402
import _fourstage as fs  # noqa: E402

DECK = Path(__file__).resolve().parents[1] / "flightsim_jax" / "missions" / "four_stage.toml"


@pytest.fixture(scope="module")
def twin():
    return fs.Mission(DECK, jit=False)


def _state(alt, speed, gamma_deg, m):
    """ECI state at 28 deg N, 80 deg W, ``alt`` [m] above the sphere of radius A_EARTH, flying east at
    ``speed`` [m/s] inertial, ``gamma_deg`` above the horizontal."""
    lat, lon = math.radians(28.0), math.radians(-80.0)
    up = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])
    east = np.array([-math.sin(lon), math.cos(lon), 0.0])
    g = math.radians(gamma_deg)
    r = (fs.A_EARTH + alt) * up
    v = speed * (math.cos(g) * east + math.sin(g) * up)
    return np.concatenate([r, v, [m, 0.3]])


def _library(models, t, x):
    """``(dx/dt as the twin's 8-vector, the library's outputs)`` of ``evaluate`` at the twin's state ``x``."""
    y = State(jnp.asarray(x[0:3]), jnp.asarray(x[3:6]), jnp.array([1.0, 0.0, 0.0, 0.0]), jnp.zeros(3),
              jnp.asarray(x[6]), {"angular_rate": jnp.asarray(x[7])})
    dy, out = evaluate(jnp.asarray(t), y, models)
    return np.concatenate([np.asarray(dy.r), np.asarray(dy.v), [float(dy.m), float(dy.extras["angular_rate"])]]), out


def _models(twin, guidance, stage, rocket, area):
    mass = twin.events["E1"]["inputs"]["mass"]
    cd = twin.deck["tables"]["cd_launch"]
    return Models(earth=EllipsoidalEarth(), gravity=J2Gravity(), atmosphere=US1976Atmosphere(),
                  aerodynamics=MachTableDrag(Table1D(cd["breakpoints"], cd["values"]), jnp.asarray(area)),
                  mass=StagedMass(jnp.asarray(mass["dry_masses"], float), jnp.asarray(mass["propellant_masses"], float),
                                  jnp.asarray(mass["payload_mass"], float), jnp.asarray(stage)),
                  propulsion=RocketEngine(*(jnp.asarray(v) for v in rocket)), guidance=guidance,
                  rotational=ThreeDOFAttitude())


def _ascent(twin):
    """The library's AscentGuidance with the deck's E3 inputs (the twin reads the same file on its own)."""
    g = twin.events["E3"]["inputs"]["guidance"]
    return AscentGuidance(target_radius=g["target_radius"], target_speed=g["target_speed"],
                          target_flight_path_angle=g["target_flight_path_angle"], thrust=jnp.asarray(g["thrust"]),
                          isp=jnp.asarray(g["isp"]), ignition_mass=jnp.asarray(g["ignition_mass"]),
                          burnout_mass=jnp.asarray(g["burnout_mass"]), stage=jnp.asarray(g["stage"]))


Q_FROZEN = np.asarray(quat_from_euler321(0.01, 0.2, 1.5))  # an attitude to freeze (body x 11 deg above east-ish)

CASES = {
    # name: (event whose guidance the twin takes, library guidance (of the twin), stage, rocket, area, t, state)
    "constant_attitude_launch": ("E1", lambda tw: ConstantAttitude(
        launch_frame(EllipsoidalEarth(), math.radians(28.562), math.radians(-80.577)), 0.0,
        math.radians(88.35), math.radians(90.0)), 0, (10.0e6, 265.0, 7.0), 21.0, 30.0, (3e3, 700.0, 80.0, 6e5)),
    "zero_lift_lower": ("E2", lambda tw: ZeroLift(), 0, (10.0e6, 265.0, 7.0), 21.0, 80.0, (45e3, 2000.0, 30.0, 3e5)),
    "zero_lift_upper": ("E2", lambda tw: ZeroLift(), 1, (2.34e6, 302.0, 2.4), 7.3, 200.0, (120e3, 4500.0, 10.0, 8e4)),
    # PEG/UPFG on stage 2: early (far from the target, drag on), mid-burn and near burn-out (t_go over two stages)
    "ascent_early": ("E3", _ascent, 1, (2.34e6, 302.0, 2.4), 7.3, 100.0, (60e3, 2200.0, 25.0, 1.6e5)),
    "ascent_mid": ("E3", _ascent, 1, (2.34e6, 302.0, 2.4), 7.3, 160.0, (120e3, 3500.0, 12.0, 1.1e5)),
    "ascent_late": ("E3", _ascent, 1, (2.34e6, 302.0, 2.4), 7.3, 230.0, (160e3, 5200.0, 4.0, 6.2e4)),
    # the radial law off its +-0.97 clip in both (radial thrust fraction 0.2 and 0.4): mid-burn, and near cut-off
    # (t_go 3.6 s, just above the freeze: the gains ~1/T^2 large)
    "velocity_required": ("E4", lambda tw: VelocityRequired(6563137.0, 445.0e3, 316.0), 2,
                          (445.0e3, 316.0, 1.0), 7.3, 300.0, (184.5e3, 7000.0, 0.04, 3.0e4)),
    "velocity_required_terminal_gains": ("E4", lambda tw: VelocityRequired(6563137.0, 445.0e3, 316.0), 2,
                                         (445.0e3, 316.0, 1.0), 7.3, 463.0, (184.98e3, 7720.0, 0.0037, 2.1e4)),
    "velocity_required_frozen": ("F5", lambda tw: TerminalVelocityRequired(Q_FROZEN, 6563137.0, 445.0e3, 316.0), 2,
                                 (445.0e3, 316.0, 1.0), 7.3, 466.0, (184.9e3, 7785.0, 0.01, 2.05e4)),
}


def _twin_guidance(twin, event, t, x, cfg):
    """The twin's guidance configuration after ``event``'s inputs at (t, x); the frozen law takes body x of
    :data:`Q_FROZEN` (the library's "event_attitude" is the acting attitude, not the twin's to choose here)."""
    law = next(p for p in twin.phases if p["name"] == event)["set"]["guidance"]
    if law[0] == "constant_attitude":
        _, c = twin.apply(0, 0.0, x, dict(cfg))
        return c["guidance"]
    if law[0] == "velocity_required_terminal":
        return (law[0], tuple(np.asarray(rotate(jnp.asarray(Q_FROZEN), jnp.array([1.0, 0.0, 0.0])))) + law[1])
    return (law[0], tuple(law[1]) if len(law) > 1 else ())


@pytest.mark.parametrize("case", sorted(CASES))
def test_twin_derivative_matches_library(twin, case):
    event, guidance, stage, rocket, area, t, (alt, speed, gamma, m) = CASES[case]
    x = _state(alt, speed, gamma, m)
    cfg = dict(stage=stage, rocket=rocket, area=area, guidance=None)
    cfg["guidance"] = _twin_guidance(twin, event, t, x, cfg)
    rhs, qty, _, command = fs.make_functions(cfg["guidance"][0], jit=False)
    par = twin.par(cfg)
    mine = np.asarray(rhs(t, x, par))
    ref, out = _library(_models(twin, guidance(twin), stage, rocket, area), t, x)
    # dr/dt = v exactly; dv/dt to rounding of a few-term sum of ~10 m/s^2 terms; dm/dt; d(angle)/dt
    np.testing.assert_allclose(mine[0:3], ref[0:3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(mine[3:6], ref[3:6], rtol=0, atol=3e-12)
    np.testing.assert_allclose(mine[6], ref[6], rtol=1e-14)
    np.testing.assert_allclose(mine[7], ref[7], rtol=1e-13)
    # the guidance outputs the criteria read (E5: v_go along body x; F5: t_go; |v_go|) and the thrust axis (the
    # library's passes through pitch / yaw and a quaternion). v_go = v_required - v rounds on the larger of the
    # two, s = max(|v|, |v_go|) [m/s]; measured over the cases: |v_go| within 3e-16 s, v_go_axial within 9e-16 s,
    # t_go within 2.8e-16 s / |v_go| relative, the axis within 4.6e-15 (UPFG late in stage 2)
    u = np.asarray(command(t, x, par))
    np.testing.assert_allclose(u[0:3], np.asarray(rotate(out.q_eci_body, jnp.array([1.0, 0.0, 0.0]))),
                               rtol=0, atol=1.5e-14)
    if cfg["guidance"][0] not in ("constant_attitude", "zero_lift"):
        q = np.asarray(qty(t, x, par))
        v_go = float(out.guidance.v_go_magnitude)
        scale = max(np.linalg.norm(x[3:6]), v_go)
        np.testing.assert_allclose(q[fs.Q_VGO], v_go, rtol=0, atol=1e-15 * scale)
        np.testing.assert_allclose(q[fs.Q_TGO], float(out.guidance.t_go), rtol=1e-15 * scale / v_go)
        np.testing.assert_allclose(q[fs.Q_VGO_AXIAL], float(out.guidance.v_go_axial), rtol=0, atol=3e-15 * scale)


@pytest.fixture(scope="module")
def population():
    """The bundled deck compiled, and 3 samples of the issue-7 population factors."""
    return build_mission(load_deck(DECK)), jax.device_get(population_factors(5, 3, 4))


@pytest.mark.parametrize("i", range(3))
def test_dispersed_twin_matches_disperse_population(population, i):
    """The twin with the population factors of sample ``i`` against the library's ``disperse_population`` of the
    compiled deck, at liftoff (E1's models: stage-1 thrust and Isp, all dry and propellant masses through the
    liftoff mass and the propellant left, C_D table, density) 3 km up at Mach ~2: the state derivative, the
    propellant criterion, the initial mass."""
    program, factors = population
    f = {k: np.asarray(getattr(factors, k))[i] for k in ("thrust", "isp", "dry_mass", "propellant", "cd", "density")}
    twin = fs.Mission(DECK, factors=f, jit=False)
    p = disperse_population(program, jax.tree.map(lambda a: a[i], factors))
    x0 = twin.initial_state()
    np.testing.assert_allclose(x0[6], float(p.y0.m), rtol=1e-15)
    np.testing.assert_allclose(x0[0:3], np.asarray(p.y0.r), rtol=0, atol=1e-8)
    x = _state(3e3, 700.0, 80.0, 6.0e5)
    _, cfg = twin.apply(0, 0.0, x, dict(stage=0, rocket=None, area=0.0))
    rhs, qty = fs.make_functions(cfg["guidance"][0], jit=False)[0:2]
    mine = np.asarray(rhs(30.0, x, twin.par(cfg)))
    ref, out = _library(p.models, 30.0, x)
    np.testing.assert_allclose(mine[3:6], ref[3:6], rtol=0, atol=3e-12)
    np.testing.assert_allclose(mine[6], ref[6], rtol=1e-14)
    np.testing.assert_allclose(qty(30.0, x, twin.par(cfg))[fs.Q_PROPELLANT], float(out.mass.propellant), rtol=1e-14)


@pytest.mark.parametrize("alt", [-500.0, 5e3, 30e3, 60e3, 85.9e3, 86.1e3, 99e3, 150e3, 400e3, 999e3, 1.5e6])
def test_twin_atmosphere_matches_library(alt):
    p, rho, a = fs.us1976(alt)
    out = US1976Atmosphere()(jnp.asarray(alt))
    np.testing.assert_allclose([p, rho, a], [float(out.pressure), float(out.density), float(out.speed_of_sound)],
                               rtol=3e-14)


@numba.njit
def _kepler(t, y, par):
    r3 = (y[0] ** 2 + y[1] ** 2) ** 1.5
    return np.array([y[2], y[3], -y[0] / r3, -y[1] / r3])


@numba.njit
def _y_crossing(t, y, par, ref):
    return -y[1] + ref[0]  # falls through zero when y rises through ref[0]


def test_dp5_matches_scipy_rk45_and_locates_event():
    """e = 0.5 Kepler orbit over one period (2 pi). SciPy's RK45 is the same Dormand-Prince 5(4) pair with the
    same RMS error norm (its step controller differs: no PI term): at each tolerance the numba DP5's final error
    and its RHS evaluations must be close to RK45's (measured: error 0.52-0.66 of RK45's, nfev within 7 %), and
    both must shrink like the tolerance. An event (y rising through 0.5) is located at Kepler's-equation time."""
    from scipy.integrate import solve_ivp

    e = 0.5
    y0 = np.array([1.0 - e, 0.0, 0.0, math.sqrt((1 + e) / (1 - e))])
    errs = []
    for tol in (1e-7, 1e-9):
        _, y, _, _, nfev, status = _dopri5.solve(_kepler, _dopri5.no_event, 0.0, 2 * math.pi, y0, np.zeros(0),
                                                 np.zeros(1), np.zeros(0), tol, tol, 100_000)
        assert status == _dopri5.STATUS_T1
        ref = solve_ivp(lambda t, yy: _kepler(t, yy, None), (0.0, 2 * math.pi), y0, method="RK45", rtol=tol, atol=tol)
        err, err_ref = np.linalg.norm(y - y0), np.linalg.norm(ref.y[:, -1] - y0)
        assert 0.3 * err_ref < err < 1.0 * err_ref
        assert abs(nfev - ref.nfev) < 0.2 * ref.nfev
        errs.append(err)
    assert errs[0] / errs[1] > 30.0  # measured 128 for two decades
    # event: y rises through 0.5 on the way out; exact time from Kepler's equation
    t_e, y_e, _, _, _, status = _dopri5.solve(_kepler, _y_crossing, 0.0, 2 * math.pi, y0, np.zeros(0),
                                              np.array([0.5]), np.zeros(0), 1e-10, 1e-10, 100_000)
    assert status == _dopri5.STATUS_EVENT
    a, b = 1.0, math.sqrt(1 - e * e)
    ecc_anomaly = math.asin(0.5 / b)  # y = b sin E
    t_exact = ecc_anomaly - e * math.sin(ecc_anomaly)  # mean motion 1 (a = 1)
    assert abs(y_e[1] - 0.5) < 1e-9
    assert abs(t_e - t_exact) < 3e-9
    assert abs(y_e[0] - a * (math.cos(ecc_anomaly) - e)) < 3e-9

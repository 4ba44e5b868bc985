"""Benchmark: NESC check case 9 (eastward cannonball), diffrax + ``jax.vmap`` against three baselines.

Usage (from the repository root)::

    python benchmarks/bench_case9.py [--batch 1000] [--scipy-runs 20] [--repeats 5]

Sections of the printed report (``benchmarks/README.md`` says exactly what each figure measures):

1. One case-9 trajectory (30 s, NESC outputs saved on a 1 s grid, Tsit5 at the library's default
   rtol = atol = 1e-10): trace/lower and XLA compile time, and the steady-state run time.
2. A batch of ``--batch`` dispersed cases (C_D +-10 %, launch speed +-2 %, flight-path angle +-1 deg, uniform,
   fixed seed) under ``jax.jit(jax.vmap(...))``, and its final-position error against a tight JAX reference
   of the same batch (Dopri8, rtol = atol = 1e-13): the worst member's error is the accuracy every baseline
   must match.
3. The same dynamics re-implemented outside JAX (ECI Newton with J2, rotating WGS-84 Earth, geodetic altitude
   by Bowring's iteration, U.S. 1976 density below 86 km, drag on the Earth-relative velocity, the same
   14-component state with rotation), three ways, each calibrated (half-decade rtol = atol sweep) to the
   cheapest setting whose *worst* member's final-position error, against a tight reference of the NumPy
   model (the numba integrator below at rtol = atol = 1e-13), is no larger than the JAX batch's:
   a. ``scipy.integrate.solve_ivp`` per trajectory in a Python loop (``math`` RHS), DOP853 or RK45;
   b. one ``solve_ivp`` over the whole stacked batch, state (B*14,), RHS in NumPy array operations over the
      batch axis; its step size and error norm are shared by the whole batch;
   c. a numba-compiled adaptive Dormand-Prince 5(4) (``benchmarks/_dopri5.py``; diffrax's RMS error norm,
      Hairer's PI step control) over each member, a ``numba.prange`` loop over the batch, the RHS an
      ``@njit`` function. Compile time is excluded from the rate and printed.
4. Trajectories per second of each, their ratios to the vmap batch, the accuracy of each, and a one-line
   JSON summary (``BENCH_SUMMARY {...}``).

Timings are wall-clock: run on an otherwise idle machine (the load average is printed at start and end).
"""

import argparse
import bisect
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the shared helpers beside this script

import diffrax  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numba  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import flightsim_jax  # noqa: E402,F401  (turns on float64)
from flightsim_jax import Models, initial_state, simulate  # noqa: E402
from flightsim_jax.dynamics.kinematics import QUATERNION_STABILISATION  # noqa: E402
from flightsim_jax.environment.atmosphere import US1976Atmosphere  # noqa: E402
from flightsim_jax.vehicle.aerodynamics import ConstantDrag  # noqa: E402
from flightsim_jax.vehicle.mass import RigidMass  # noqa: E402
from flightsim_jax.verification import nesc  # noqa: E402

import _dopri5  # noqa: E402
from _common import compile_timed, finish, report_environment, row, row_compile, steady_state  # noqa: E402

STATUS = {0: "reached t1", 1: "event", 2: "max steps reached", 3: "solver failure"}  # simulate's status codes
T_FINAL = 30.0  # [s]
TS = np.arange(31.0)  # save grid [s]
CD_NOMINAL = 0.1  # case 9 drag coefficient [-]
SPEED_NOMINAL = 1000.0 * math.sqrt(2.0) * nesc.FT  # |(0, 1000, -1000) ft/s| [m/s]
GAMMA_NOMINAL = 45.0  # flight-path angle [deg]
HEADING = 90.0  # due east [deg]
REFERENCE_TOL = 1e-13  # rtol = atol of both tight references
SWEEP = np.logspace(-5, -13, 17)  # half-decade calibration sweep of rtol (= atol)
SEED = 9


# --- JAX -------------------------------------------------------------------------------------------


def build_case(cd, speed, gamma_deg):
    """Case-9 models and initial state with the given C_D [-], launch speed [m/s] and flight-path angle [deg]."""
    models = Models(
        earth=nesc.EARTH, gravity=nesc.GRAVITY, atmosphere=US1976Atmosphere(),
        aerodynamics=ConstantDrag(jnp.asarray(cd), jnp.asarray(nesc.SPHERE_AREA)), mass=RigidMass(nesc.SPHERE_INERTIA),
    )
    y0 = initial_state(nesc.EARTH, latitude_deg=0.0, longitude_deg=0.0, altitude_m=0.0, mass_kg=nesc.SPHERE_MASS,
                       speed=speed, flight_path_angle_deg=gamma_deg, heading_deg=HEADING, euler_deg=(0.0, 0.0, 90.0),
                       body_rates_relative_to="earth")
    return models, y0


def trajectory(models, y0, rtol=1e-10, atol=1e-10, solver=None):
    """One case-9 run, saving the NESC outputs on the 1 s grid (library defaults: Tsit5, 1e-10)."""
    return simulate(models, y0, T_FINAL, ts=jnp.asarray(TS), outputs=nesc.OUTPUTS, rtol=rtol, atol=atol,
                    solver=solver)


def dispersions(n):
    """``(cd, speed, gamma_deg)`` arrays of ``n`` uniformly dispersed cases (fixed seed)."""
    rng = np.random.default_rng(SEED)
    cd = CD_NOMINAL * (1.0 + rng.uniform(-0.10, 0.10, n))
    speed = SPEED_NOMINAL * (1.0 + rng.uniform(-0.02, 0.02, n))
    gamma = GAMMA_NOMINAL + rng.uniform(-1.0, 1.0, n)
    return cd, speed, gamma


def stacked_cases(cd, speed, gamma):
    """Batched ``(Models, State)``: each case built by a jitted ``build_case``, then stacked leaf by leaf."""
    build = jax.jit(build_case)
    cases = [build(*p) for p in zip(cd, speed, gamma)]
    return jax.tree.map(lambda *leaves: jnp.asarray(np.stack(leaves)), *cases)


# --- NumPy / SciPy re-implementation ----------------------------------------------------------------

_A = float(nesc.EARTH.a)
_F = float(nesc.EARTH.f)
_E2 = _F * (2.0 - _F)
_B = _A * (1.0 - _F)
_EP2 = _E2 / (1.0 - _E2)
_OMEGA = float(nesc.EARTH.omega)
_THETA0 = float(nesc.EARTH.theta0)
_MU = float(nesc.GRAVITY.gm)
_J2 = float(nesc.GRAVITY.j2)
_RJ2 = float(nesc.GRAVITY.radius)
_INERTIA = np.asarray(nesc.SPHERE_INERTIA).tolist()
_INERTIA_INV = np.linalg.inv(np.asarray(nesc.SPHERE_INERTIA)).tolist()

# U.S. Standard Atmosphere 1976, 0-86 km (NOAA-S/T 76-1562, section 1.2).
_R0 = 6356766.0  # effective Earth radius for geopotential height [m]
_R_STAR = 8.31432  # [J/(mol K)]
_M0 = 28.9644e-3  # [kg/mol]
_GMR = 9.80665 * _M0 / _R_STAR  # [K/m']
_H_BASE = [0.0, 11e3, 20e3, 32e3, 47e3, 51e3, 71e3]  # layer-base geopotential heights [m']
_LAPSE = [-6.5e-3, 0.0, 1e-3, 2.8e-3, 0.0, -2.8e-3, -2e-3]  # molecular-temperature gradients [K/m']


def _layer_bases():
    """Molecular temperature [K] and pressure [Pa] at each layer base, integrated up from sea level."""
    t, p = [288.15], [101325.0]
    for i in range(len(_LAPSE) - 1):
        t_next = t[i] + _LAPSE[i] * (_H_BASE[i + 1] - _H_BASE[i])
        ratio = (math.exp(-_GMR * (_H_BASE[i + 1] - _H_BASE[i]) / t[i]) if _LAPSE[i] == 0.0
                 else (t[i] / t_next) ** (_GMR / _LAPSE[i]))
        t.append(t_next)
        p.append(p[i] * ratio)
    return t, p


_T_BASE, _P_BASE = _layer_bases()


def us1976_density(z):
    """U.S. 1976 density [kg/m^3] at geometric altitude ``z`` [m], valid below 86 km (layer 1 continued below 0)."""
    h = _R0 * z / (_R0 + z)
    i = min(max(bisect.bisect_right(_H_BASE, h) - 1, 0), len(_LAPSE) - 1)
    t_base, lapse = _T_BASE[i], _LAPSE[i]
    t_m = t_base + lapse * (h - _H_BASE[i])
    ratio = math.exp(-_GMR * (h - _H_BASE[i]) / t_base) if lapse == 0.0 else (t_base / t_m) ** (_GMR / lapse)
    return _P_BASE[i] * ratio * _M0 / (_R_STAR * t_m)


def geodetic_altitude(x, y, z):
    """WGS-84 height above the ellipsoid [m] of an ECEF position [m] (Bowring, 4 iterations as the library)."""
    p = math.hypot(x, y)
    beta = math.atan2(z, (1.0 - _F) * p)
    lat = beta  # (defined before the loop, for numba's type inference)
    for _ in range(4):
        lat = math.atan2(z + _EP2 * _B * math.sin(beta) ** 3, p - _E2 * _A * math.cos(beta) ** 3)
        beta = math.atan2((1.0 - _F) * math.sin(lat), math.cos(lat))
    s, c = math.sin(lat), math.cos(lat)
    n = _A / math.sqrt(1.0 - _E2 * s * s)
    return p * c + (z + _E2 * n * s) * s - n


def _matvec(m, v):
    return [m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
            m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
            m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2]]


def rhs(t, state, cd):
    """Derivative of ``[r_eci(3), v_eci(3), q_eci_body(4), w_body(3), m]`` for the drag sphere."""
    rx, ry, rz, vx, vy, vz, q0, q1, q2, q3, wx, wy, wz, m = state.tolist()
    theta = _THETA0 + _OMEGA * t
    c, s = math.cos(theta), math.sin(theta)
    altitude = geodetic_altitude(c * rx + s * ry, -s * rx + c * ry, rz)
    # J2 gravity (Vallado eq. 8-30)
    r2 = rx * rx + ry * ry + rz * rz
    k = 1.5 * _J2 * _RJ2 * _RJ2 / r2
    zz = 5.0 * rz * rz / r2
    scale = -_MU / (r2 * math.sqrt(r2))
    # drag on the velocity relative to the rotating atmosphere
    ux, uy, uz = vx + _OMEGA * ry, vy - _OMEGA * rx, vz
    drag = -0.5 * us1976_density(altitude) * math.sqrt(ux * ux + uy * uy + uz * uz) * cd * nesc.SPHERE_AREA / m
    # rigid-body rotation, no moments: I dw/dt = -w x (I w); quaternion kinematics with norm keeping
    iw = _matvec(_INERTIA, [wx, wy, wz])
    dw = _matvec(_INERTIA_INV, [-(wy * iw[2] - wz * iw[1]), -(wz * iw[0] - wx * iw[2]), -(wx * iw[1] - wy * iw[0])])
    keep = QUATERNION_STABILISATION * (1.0 - (q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3))
    return np.array([
        vx, vy, vz,
        scale * rx * (1.0 + k * (1.0 - zz)) + drag * ux,
        scale * ry * (1.0 + k * (1.0 - zz)) + drag * uy,
        scale * rz * (1.0 + k * (3.0 - zz)) + drag * uz,
        0.5 * (-q1 * wx - q2 * wy - q3 * wz) + keep * q0,
        0.5 * (q0 * wx + q2 * wz - q3 * wy) + keep * q1,
        0.5 * (q0 * wy - q1 * wz + q3 * wx) + keep * q2,
        0.5 * (q0 * wz + q1 * wy - q2 * wx) + keep * q3,
        dw[0], dw[1], dw[2],
        0.0,
    ])


def state_vector(y0):
    """The 14-vector of a (single-case) library ``State``."""
    return np.concatenate([np.asarray(y0.r), np.asarray(y0.v), np.asarray(y0.q), np.asarray(y0.w),
                           np.atleast_1d(np.asarray(y0.m))])


def scipy_run(x0, cd, method, rtol, atol):
    """``solve_ivp`` over [0, 30] s, saving on the 1 s grid; returns the OdeResult."""
    sol = solve_ivp(rhs, (0.0, T_FINAL), x0, method=method, t_eval=TS, rtol=rtol, atol=atol, args=(cd,))
    if not sol.success:
        raise RuntimeError(f"solve_ivp {method} rtol={rtol:g}: {sol.message}")
    return sol


# --- vectorised NumPy batch: one solve_ivp over the stacked (B*14,) state ----------------------------

_H_BASE_A, _LAPSE_A = np.asarray(_H_BASE), np.asarray(_LAPSE)
_T_BASE_A, _P_BASE_A = np.asarray(_T_BASE), np.asarray(_P_BASE)
_INERTIA_A, _INERTIA_INV_A = np.asarray(_INERTIA), np.asarray(_INERTIA_INV)


def us1976_density_vec(z):
    """:func:`us1976_density` over an array of geometric altitudes [m]."""
    h = _R0 * z / (_R0 + z)
    i = np.clip(np.searchsorted(_H_BASE_A, h, side="right") - 1, 0, _LAPSE_A.size - 1)
    t_base, lapse, dh = _T_BASE_A[i], _LAPSE_A[i], h - _H_BASE_A[i]
    t_m = t_base + lapse * dh
    iso = lapse == 0.0
    ratio = np.where(iso, np.exp(-_GMR * dh / t_base), (t_base / t_m) ** (_GMR / np.where(iso, 1.0, lapse)))
    return _P_BASE_A[i] * ratio * _M0 / (_R_STAR * t_m)


def geodetic_altitude_vec(x, y, z):
    """:func:`geodetic_altitude` over arrays of ECEF coordinates [m]."""
    p = np.hypot(x, y)
    beta = np.arctan2(z, (1.0 - _F) * p)
    for _ in range(4):
        lat = np.arctan2(z + _EP2 * _B * np.sin(beta) ** 3, p - _E2 * _A * np.cos(beta) ** 3)
        beta = np.arctan2((1.0 - _F) * np.sin(lat), np.cos(lat))
    s, c = np.sin(lat), np.cos(lat)
    n = _A / np.sqrt(1.0 - _E2 * s * s)
    return p * c + (z + _E2 * n * s) * s - n


def rhs_batch(t, flat, cd):
    """:func:`rhs` of every member of a stacked batch: ``flat`` is (B*14,), member-major; ``cd`` is (B,)."""
    s = flat.reshape(-1, 14)
    rx, ry, rz, vx, vy, vz = s[:, 0], s[:, 1], s[:, 2], s[:, 3], s[:, 4], s[:, 5]
    q, w, m = s[:, 6:10], s[:, 10:13], s[:, 13]
    theta = _THETA0 + _OMEGA * t
    c, sn = math.cos(theta), math.sin(theta)
    altitude = geodetic_altitude_vec(c * rx + sn * ry, -sn * rx + c * ry, rz)
    r2 = rx * rx + ry * ry + rz * rz
    k = 1.5 * _J2 * _RJ2 * _RJ2 / r2
    zz = 5.0 * rz * rz / r2
    scale = -_MU / (r2 * np.sqrt(r2))
    ux, uy, uz = vx + _OMEGA * ry, vy - _OMEGA * rx, vz
    drag = -0.5 * us1976_density_vec(altitude) * np.sqrt(ux * ux + uy * uy + uz * uz) * cd * nesc.SPHERE_AREA / m
    iw = w @ _INERTIA_A.T
    dw = -np.cross(w, iw) @ _INERTIA_INV_A.T
    q0, q1, q2, q3 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    wx, wy, wz = w[:, 0], w[:, 1], w[:, 2]
    keep = QUATERNION_STABILISATION * (1.0 - np.sum(q * q, axis=1))
    out = np.empty_like(s)
    out[:, 0], out[:, 1], out[:, 2] = vx, vy, vz
    out[:, 3] = scale * rx * (1.0 + k * (1.0 - zz)) + drag * ux
    out[:, 4] = scale * ry * (1.0 + k * (1.0 - zz)) + drag * uy
    out[:, 5] = scale * rz * (1.0 + k * (3.0 - zz)) + drag * uz
    out[:, 6] = 0.5 * (-q1 * wx - q2 * wy - q3 * wz) + keep * q0
    out[:, 7] = 0.5 * (q0 * wx + q2 * wz - q3 * wy) + keep * q1
    out[:, 8] = 0.5 * (q0 * wy - q1 * wz + q3 * wx) + keep * q2
    out[:, 9] = 0.5 * (q0 * wz + q1 * wy - q2 * wx) + keep * q3
    out[:, 10:13] = dw
    out[:, 13] = 0.0
    return out.ravel()


def batch_run(x0s, cds, method, rtol, atol):
    """One ``solve_ivp`` over the stacked batch ``x0s`` (B, 14); returns ``(states on the grid (B, 31, 14),
    OdeResult)``."""
    sol = solve_ivp(rhs_batch, (0.0, T_FINAL), x0s.ravel(), method=method, t_eval=TS, rtol=rtol, atol=atol,
                    args=(cds,))
    if not sol.success:
        raise RuntimeError(f"vectorised solve_ivp {method} rtol={rtol:g}: {sol.message}")
    return sol.y.T.reshape(TS.size, -1, 14).transpose(1, 0, 2), sol


# --- numba: adaptive Dormand-Prince 5(4) per member, prange over the batch ----------------------------


@numba.njit(cache=False)
def _us1976_density_nb(z):
    h = _R0 * z / (_R0 + z)
    i = 0
    while i < _H_BASE_A.size - 1 and h >= _H_BASE_A[i + 1]:
        i += 1
    t_base, lapse = _T_BASE_A[i], _LAPSE_A[i]
    dh = h - _H_BASE_A[i]
    t_m = t_base + lapse * dh
    ratio = math.exp(-_GMR * dh / t_base) if lapse == 0.0 else (t_base / t_m) ** (_GMR / lapse)
    return _P_BASE_A[i] * ratio * _M0 / (_R_STAR * t_m)


_geodetic_altitude_nb = numba.njit(cache=False)(geodetic_altitude)  # the same Bowring iteration, compiled


@numba.njit(cache=False)
def rhs_nb(t, x, par):
    """:func:`rhs` compiled by numba; ``par = [C_D]``."""
    rx, ry, rz, vx, vy, vz = x[0], x[1], x[2], x[3], x[4], x[5]
    q0, q1, q2, q3, wx, wy, wz, m = x[6], x[7], x[8], x[9], x[10], x[11], x[12], x[13]
    theta = _THETA0 + _OMEGA * t
    c, s = math.cos(theta), math.sin(theta)
    altitude = _geodetic_altitude_nb(c * rx + s * ry, -s * rx + c * ry, rz)
    r2 = rx * rx + ry * ry + rz * rz
    k = 1.5 * _J2 * _RJ2 * _RJ2 / r2
    zz = 5.0 * rz * rz / r2
    scale = -_MU / (r2 * math.sqrt(r2))
    ux, uy, uz = vx + _OMEGA * ry, vy - _OMEGA * rx, vz
    drag = -0.5 * _us1976_density_nb(altitude) * math.sqrt(ux * ux + uy * uy + uz * uz) * par[0] * _AREA / m
    w = np.array([wx, wy, wz])
    iw = _INERTIA_A @ w
    dw = _INERTIA_INV_A @ np.array([-(wy * iw[2] - wz * iw[1]), -(wz * iw[0] - wx * iw[2]),
                                    -(wx * iw[1] - wy * iw[0])])
    keep = QUATERNION_STABILISATION * (1.0 - (q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3))
    out = np.empty(14)
    out[0], out[1], out[2] = vx, vy, vz
    out[3] = scale * rx * (1.0 + k * (1.0 - zz)) + drag * ux
    out[4] = scale * ry * (1.0 + k * (1.0 - zz)) + drag * uy
    out[5] = scale * rz * (1.0 + k * (3.0 - zz)) + drag * uz
    out[6] = 0.5 * (-q1 * wx - q2 * wy - q3 * wz) + keep * q0
    out[7] = 0.5 * (q0 * wx + q2 * wz - q3 * wy) + keep * q1
    out[8] = 0.5 * (q0 * wy - q1 * wz + q3 * wx) + keep * q2
    out[9] = 0.5 * (q0 * wz + q1 * wy - q2 * wx) + keep * q3
    out[10], out[11], out[12] = dw[0], dw[1], dw[2]
    out[13] = 0.0
    return out


_AREA = float(nesc.SPHERE_AREA)


@numba.njit(parallel=True, cache=False)
def numba_batch(x0s, cds, rtol, atol):
    """Every member of ``x0s`` (B, 14) by :func:`_dopri5.solve` in a ``prange`` loop; returns ``(states on the
    grid (B, 31, 14), steps (B,), RHS evaluations (B,))``."""
    b = x0s.shape[0]
    ys = np.empty((b, TS_NB.size, 14))
    steps = np.empty(b, np.int64)
    nfev = np.empty(b, np.int64)
    ref = np.zeros(1)
    for i in numba.prange(b):
        par = np.array([cds[i]])
        _, _, grid, ns, nf, _ = _dopri5.solve(rhs_nb, _dopri5.no_event, 0.0, T_FINAL, x0s[i], par, ref, TS_NB,
                                              rtol, atol, 100_000)
        ys[i] = grid
        steps[i] = ns
        nfev[i] = nf
    return ys, steps, nfev


TS_NB = TS.copy()


# --- calibration ------------------------------------------------------------------------------------


def worst_error(ys, reference):
    """Largest final-position difference [m] over the batch between two (B, 31, 14) state histories."""
    return float(np.max(np.linalg.norm(ys[:, -1, :3] - reference[:, -1, :3], axis=1)))


def sweep(run, target):
    """Loosest rtol (= atol) of :data:`SWEEP` whose worst error is within ``target``, trying tolerances from
    loose to tight; ``run(rtol) -> (error [m], cost)``. Returns ``(rtol, error, cost, tried)`` where ``tried``
    lists ``(rtol, error, cost)``; the tightest tried when none is within."""
    tried = []
    for rtol in SWEEP:
        error, cost = run(float(rtol))
        tried.append((float(rtol), error, cost))
        if error <= target:
            return float(rtol), error, cost, tried
    return (*tried[-1], tried)


# --- report ---------------------------------------------------------------------------------------


def bench_single(models, y0, repeats):
    """Section 1; returns ``(solution, steady-state seconds)``."""
    compiled, trace_s, compile_s = compile_timed(trajectory, models, y0)
    sol, run_s = steady_state(compiled, (models, y0), repeats)
    print("\n1. Case 9, one trajectory (Tsit5, rtol = atol = 1e-10, 31 saved points, NESC outputs)")
    row_compile(trace_s, compile_s)
    row(f"steady-state run, median of {repeats} [ms]", f"{1e3 * run_s:.2f}")
    row("solver steps / status", f"{int(sol.num_steps)} / {STATUS[int(sol.status)]}")
    row("trajectories per second (one at a time)", f"{1.0 / run_s:,.0f}")
    return sol, run_s


def bench_batch(models, y0, repeats):
    """Section 2; returns ``(solution, tight-reference solution, trajectories per second, worst error [m],
    compile seconds)``."""
    n = np.shape(y0.m)[0]
    compiled, trace_s, compile_s = compile_timed(jax.vmap(trajectory), models, y0)
    sol, run_s = steady_state(compiled, (models, y0), repeats)
    tight = jax.device_get(jax.jit(jax.vmap(
        lambda m, y: trajectory(m, y, REFERENCE_TOL, REFERENCE_TOL, diffrax.Dopri8())))(models, y0))
    errors = np.linalg.norm(np.asarray(sol.y_final.r) - np.asarray(tight.y_final.r), axis=1)
    steps = np.asarray(sol.num_steps)
    rate = n / run_s
    print(f"\n2. {n} dispersed cases under jax.jit(jax.vmap(...)) (C_D +-10 %, speed +-2 %, gamma +-1 deg; "
          f"seed {SEED})")
    row_compile(trace_s, compile_s)
    row(f"steady-state run, median of {repeats} [s]", f"{run_s:.4f}")
    row("solver steps min / max (the batch steps max); all reached t1",
        f"{steps.min()} / {steps.max()}; {bool(np.all(sol.status == 0))}")
    row(f"final-position error vs JAX Dopri8 {REFERENCE_TOL:g}: median / worst [m]",
        f"{np.median(errors):.2e} / {errors.max():.2e}")
    row("trajectories per second", f"{rate:,.0f}")
    return sol, tight, rate, float(errors.max()), trace_s + compile_s


def main():
    """Run the four sections and print the report."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=1000, help="dispersed cases in each batch")
    parser.add_argument("--scipy-runs", type=int, default=20, help="dispersed cases run with solve_ivp one by one")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls for each steady-state median")
    args = parser.parse_args()
    n_loop = min(args.scipy_runs, args.batch)

    env = report_environment()
    models, y0 = nesc.CASES[9][1]()
    sol, run_s = bench_single(models, y0, args.repeats)

    cd, speed, gamma = dispersions(args.batch)
    batch_models, batch_y0 = stacked_cases(cd, speed, gamma)
    x0s = np.stack([state_vector(jax.tree.map(lambda leaf: leaf[i], batch_y0)) for i in range(args.batch)])
    batch_sol, jax_tight, vmap_rate, target, vmap_compile = bench_batch(batch_models, batch_y0, args.repeats)

    # --- the NumPy model's tight reference (numba DP5 at 1e-13), checked against scipy and JAX ---
    start = time.perf_counter()
    numba_batch(x0s[:1], cd[:1], 1e-8, 1e-8)
    numba_compile = time.perf_counter() - start
    reference, ref_steps, _ = numba_batch(x0s, cd, REFERENCE_TOL, REFERENCE_TOL)
    scipy_ref = scipy_run(x0s[0], float(cd[0]), "DOP853", REFERENCE_TOL, REFERENCE_TOL).y[:3, -1]
    ref_vs_scipy = float(np.linalg.norm(reference[0, -1, :3] - scipy_ref))
    ref_vs_jax = float(np.max(np.linalg.norm(reference[:, -1, :3] - np.asarray(jax_tight.y_final.r), axis=1)))

    print(f"\n3. Baselines: the NumPy model, each calibrated so that its worst member's final-position error "
          f"(vs the\n   numba DP5 reference at rtol = atol = {REFERENCE_TOL:g}) is within the JAX batch's worst, "
          f"{target:.2e} m")
    row(f"reference: numba DP5 {REFERENCE_TOL:g}, steps median / max", f"{int(np.median(ref_steps))} / "
        f"{ref_steps.max()}")
    row("  |reference - scipy DOP853 1e-13|, member 0 [m]", f"{ref_vs_scipy:.2e}")
    row("  max |reference - JAX Dopri8 1e-13| (model agreement) [m]", f"{ref_vs_jax:.2e}")

    # a. scipy loop
    print("  a. scipy solve_ivp per trajectory, Python loop, math RHS (calibrated on the first "
          f"{min(5, n_loop)} members)")
    n_cal = min(5, n_loop)
    best = None
    for method in ("DOP853", "RK45"):
        def run_loop(rtol, method=method):
            runs = [scipy_run(x0s[i], float(cd[i]), method, rtol, rtol) for i in range(n_cal)]
            err = max(float(np.linalg.norm(r.y[:3, -1] - reference[i, -1, :3])) for i, r in enumerate(runs))
            return err, max(r.nfev for r in runs)
        rtol, err, nfev, _ = sweep(run_loop, target)
        row(f"    {method}: loosest rtol (=atol) in target; worst error [m]; nfev",
            f"{rtol:.2g}; {err:.2e}; {nfev}")
        if err <= target and (best is None or nfev < best[3]):
            best = (method, rtol, err, nfev)
    loop_method, loop_rtol = (best[0], best[1]) if best else ("DOP853", float(SWEEP[-1]))
    times, loop_err = [], 0.0
    for i in range(n_loop):
        start = time.perf_counter()
        run = scipy_run(x0s[i], float(cd[i]), loop_method, loop_rtol, loop_rtol)
        times.append(time.perf_counter() - start)
        loop_err = max(loop_err, float(np.linalg.norm(run.y[:3, -1] - reference[i, -1, :3])))
    loop_rate = 1.0 / statistics.median(times)
    row(f"    timed: {loop_method} rtol {loop_rtol:.2g}; worst error over {n_loop} members [m]", f"{loop_err:.2e}")
    row(f"    per trajectory, median of {n_loop} [ms]; trajectories per second",
        f"{1e3 * statistics.median(times):.2f}; {loop_rate:,.1f}")

    # b. vectorised NumPy batch
    print(f"  b. one solve_ivp over the stacked ({args.batch}*14,) batch, NumPy RHS over the batch axis (one step "
          "size\n     and one RMS error norm for the whole batch)")
    best = None
    for method in ("DOP853", "RK45"):
        def run_vec(rtol, method=method):
            start = time.perf_counter()
            ys, s = batch_run(x0s, cd, method, rtol, rtol)
            return worst_error(ys, reference), (time.perf_counter() - start, s.nfev)
        rtol, err, (secs, nfev), _ = sweep(run_vec, target)
        row(f"    {method}: loosest rtol in target; worst err [m]; nfev; run [s]",
            f"{rtol:.2g}; {err:.2e}; {nfev}; {secs:.3f}")
        if err <= target and (best is None or secs < best[3]):
            best = (method, rtol, err, secs, nfev)
    vec_method, vec_rtol = (best[0], best[1]) if best else ("DOP853", float(SWEEP[-1]))
    vec_times = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        ys, vec_sol = batch_run(x0s, cd, vec_method, vec_rtol, vec_rtol)
        vec_times.append(time.perf_counter() - start)
    vec_err = worst_error(ys, reference)
    vec_rate = args.batch / statistics.median(vec_times)
    row(f"    timed: {vec_method} rtol {vec_rtol:.2g}; worst error [m]; RHS calls (whole batch)",
        f"{vec_err:.2e}; {vec_sol.nfev}")
    row(f"    batch run, median of {args.repeats} [s]; trajectories per second",
        f"{statistics.median(vec_times):.3f}; {vec_rate:,.0f}")

    # c. numba DP5
    threads = numba.get_num_threads()
    print(f"  c. numba @njit Dormand-Prince 5(4), PI control, RMS norm; prange over the batch, {threads} thread(s)")
    row("    numba compile (first call, excluded from the rate) [s]", f"{numba_compile:.2f}")

    def run_nb(rtol):
        ys, st, nf = numba_batch(x0s, cd, rtol, rtol)
        return worst_error(ys, reference), (int(st.max()), int(nf.sum()))
    nb_rtol, nb_err, _, tried = sweep(run_nb, target)
    for rt, er, (smax, _) in tried[-2:]:
        row(f"    rtol (= atol) {rt:.2g}: worst error [m]; max steps", f"{er:.2e}; {smax}")
    nb_times = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        ys, nb_steps, nb_nfev = numba_batch(x0s, cd, nb_rtol, nb_rtol)
        nb_times.append(time.perf_counter() - start)
    nb_rate = args.batch / statistics.median(nb_times)
    row(f"    timed: rtol {nb_rtol:.2g}; worst error [m]; steps median / max", f"{worst_error(ys, reference):.2e}; "
        f"{int(np.median(nb_steps))} / {nb_steps.max()}")
    row(f"    batch run, median of {args.repeats} [s]; trajectories per second",
        f"{statistics.median(nb_times):.4f}; {nb_rate:,.0f}")

    print("\n4. Summary (trajectories per second; all at matched worst-member final-position accuracy)")
    row("diffrax + vmap (Tsit5 1e-10)", f"{vmap_rate:,.0f}   worst error {target:.2e} m")
    row(f"a. scipy loop ({loop_method} {loop_rtol:.2g})", f"{loop_rate:,.1f}   worst error {loop_err:.2e} m   "
        f"vmap / this = {vmap_rate / loop_rate:,.1f}x")
    row(f"b. vectorised NumPy solve_ivp ({vec_method} {vec_rtol:.2g})", f"{vec_rate:,.0f}   worst error "
        f"{vec_err:.2e} m   vmap / this = {vmap_rate / vec_rate:,.2f}x")
    row(f"c. numba DP5 prange, {threads} thread(s) (rtol {nb_rtol:.2g})", f"{nb_rate:,.0f}   worst error "
        f"{nb_err:.2e} m   vmap / this = {vmap_rate / nb_rate:,.2f}x")
    row("single jitted trajectory, one at a time", f"{1.0 / run_s:,.0f}")
    row("model agreement: max |JAX reference - NumPy reference| [m]", f"{ref_vs_jax:.2e}")
    finish("bench_case9", env, dict(
        batch=args.batch,
        rates=dict(vmap=vmap_rate, scipy_loop=loop_rate, numpy_vectorised=vec_rate, numba_dp5=nb_rate,
                   single_jit=1.0 / run_s),
        ratios=dict(vmap_over_scipy_loop=vmap_rate / loop_rate, vmap_over_numpy_vectorised=vmap_rate / vec_rate,
                    vmap_over_numba=vmap_rate / nb_rate),
        worst_final_position_error_m=dict(vmap=target, scipy_loop=loop_err, numpy_vectorised=vec_err,
                                          numba_dp5=nb_err),
        settings=dict(scipy_loop=[loop_method, loop_rtol], numpy_vectorised=[vec_method, vec_rtol],
                      numba_dp5=["DP5", nb_rtol], numba_threads=threads),
        compile_s=dict(vmap=vmap_compile, numba=numba_compile),
        model_agreement_m=ref_vs_jax))


if __name__ == "__main__":
    main()

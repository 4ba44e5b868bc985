"""The bundled four-stage mission (``flightsim_jax/missions/four_stage.toml``) re-implemented outside JAX.

A baseline for ``bench_mission.py``: the models the deck selects, written in plain Python on scalars (``math``
and small NumPy arrays, so the same source runs interpreted and compiled by ``numba.njit``), the deck's event
sequence as a plain Python list of phases, and two drivers: ``scipy.integrate.solve_ivp`` (events as SciPy
event functions) and the numba Dormand-Prince 5(4) of ``_dopri5.py``. Nothing here calls the library's
executive or its tables; the numbers (masses, thrusts, criteria) are read from the deck file itself.

Models, as the library's (read from its sources; references there):

* Earth: WGS-84 ellipsoid rotating about ECI z at 7.292115e-5 rad/s, ECI = ECEF at t = 0; geodetic altitude by
  Bowring's iteration (4 iterations).
* Gravity: point mass + J2 in closed form, WGS-84 constants (GM 3.986004418e14 m^3/s^2, J2 = -sqrt(5) C20 with
  C20 = -0.484166774985e-3, R = 6378137 m) (Vallado, 4th ed., eq. 8-30).
* Atmosphere: U.S. Standard Atmosphere 1976, closed form below 86 km (NOAA-S/T 76-1562 section 1.2); above,
  the library's data file ``environment/data/us1976_upper.csv`` (ln P, ln rho and their slopes) interpolated by
  cubic Hermite polynomials in log space, shifted to be continuous at 86 km; speed of sound sqrt(1.4 P / rho).
* Aerodynamics: drag ``qbar S C_D(M)`` against the Earth-relative velocity (no wind), C_D linear in Mach.
* Propulsion: ``F = max(F_vac - A_e p, 0)`` along body x, ``mdot = F_vac / (Isp g0)`` (Sutton & Biblarz, eq. 3-21).
* Mass: staged; propellant = m - burnout mass of the current configuration; jettison drops the burning stage's
  dry mass and any propellant left in it.
* Guidance (3DOF: body x = commanded thrust direction): :data:`GUIDANCE`, a name -> function table: constant
  attitude, zero lift, PEG/UPFG ascent (``flightsim_jax/gnc/peg.py``: stateless, ``passes`` cycles from the same
  cold start at every evaluation), terminal-safe velocity-required steering and its terminal phase with the
  attitude frozen at the selecting event (``flightsim_jax/gnc/guidance.py``). Each returns the thrust direction,
  |v_go|, t_go and v_go along the thrust axis (the criteria ``guidance.*`` of the deck).
* Events: the deck's ordered primaries E1-E10; the ordered secondary F5 (it sets inputs: the terminal freeze) is
  monitored with E5 and dropped when E5 comes first; R1 and S1 (no inputs) only recorded.
* Dispersions: :class:`Mission` takes the library's population factors (``disperse_population``) and applies
  them itself (engine thrust and Isp per stage, dry and propellant masses, C_D table, density).
* State: ``x = [r_eci (3) [m], v_eci (3) [m/s], m [kg], angle travelled by r [rad]]`` (the library's
  ``angular_rate`` extra, |r x v| / r^2, integrated for the ``orbits`` criterion).
"""

import functools
import math
import tomllib
from importlib import resources

import numba
import numpy as np
from numba.extending import register_jitable

import _dopri5

# --- constants -----------------------------------------------------------------------------------

A_EARTH = 6378137.0  # WGS-84 semi-major axis [m]
F_EARTH = 1.0 / 298.257223563  # flattening [-]
OMEGA = 7.292115e-5  # Earth rotation rate [rad/s]
E2 = F_EARTH * (2.0 - F_EARTH)
B_EARTH = A_EARTH * (1.0 - F_EARTH)
EP2 = E2 / (1.0 - E2)
MU = 3.986004418e14  # [m^3/s^2]
J2 = -math.sqrt(5.0) * -0.484166774985e-3  # [-]
R_J2 = 6378137.0  # [m]
G0 = 9.80665  # Isp reference gravity [m/s^2]
EVENT_TOLERANCE = 1e-8  # a normalised criterion within this of zero when its phase starts fires at once

# U.S. 1976 below 86 km
R0 = 6356766.0  # [m]
R_STAR = 8.31432  # [J/(mol K)]
M0 = 28.9644e-3  # [kg/mol]
GMR = G0 * M0 / R_STAR  # [K/m']
GAMMA = 1.4
Z_86 = 86e3
H_LEVELS = np.array([0.0, 11e3, 20e3, 32e3, 47e3, 51e3, 71e3, R0 * Z_86 / (R0 + Z_86)])
LAPSE = np.array([-6.5e-3, 0.0, 1e-3, 2.8e-3, 0.0, -2.8e-3, -2e-3])


def _levels():
    t, p = [288.15], [101325.0]
    for i in range(LAPSE.size):
        dh = H_LEVELS[i + 1] - H_LEVELS[i]
        t.append(t[i] + LAPSE[i] * dh)
        p.append(p[i] * (math.exp(-GMR * dh / t[i]) if LAPSE[i] == 0.0 else (t[i] / t[i + 1]) ** (GMR / LAPSE[i])))
    return np.array(t), np.array(p)


T_LEVEL, P_LEVEL = _levels()
_UPPER = np.loadtxt(resources.files("flightsim_jax").joinpath("environment/data/us1976_upper.csv")
                    .read_text().splitlines(), delimiter=",").T
Z_UP, LNP_UP, DLNP_UP, LNRHO_UP, DLNRHO_UP = (np.ascontiguousarray(a) for a in _UPPER)
W_UP = np.where(np.diff(Z_UP) > 0.0, np.diff(Z_UP), 1.0)
LNP_SHIFT = math.log(P_LEVEL[-1]) - LNP_UP[0]
LNRHO_SHIFT = math.log(P_LEVEL[-1] * M0 / (R_STAR * T_LEVEL[-1])) - LNRHO_UP[0]

# --- parameter vector of a phase ------------------------------------------------------------------

P_THRUST, P_ISP, P_EXIT, P_AREA, P_BURNOUT, P_RHO, P_G = 0, 1, 2, 3, 4, 5, 6
N_G = 16  # length of the guidance block
P_NCD = P_G + N_G
P_CD = P_NCD + 1
"""``par`` layout: vacuum thrust [N] (0: engine off), Isp [s], exit area [m^2], drag reference area [m^2] (0: no
aerodynamics), burnout mass [kg], density scale [-], the guidance law's parameters (N_G slots), n, then the C_D
table (n Mach breakpoints, n values)."""

Q_TIME, Q_PROPELLANT, Q_VGO, Q_PERI, Q_APO, Q_FPA, Q_SMA, Q_ORBITS, Q_ALT, Q_TGO, Q_VGO_AXIAL = range(11)
QUANTITIES = {"time": Q_TIME, "propellant": Q_PROPELLANT, "guidance.v_go_magnitude": Q_VGO,
              "periapsis_altitude": Q_PERI, "apoapsis_altitude": Q_APO, "inertial_flight_path_angle": Q_FPA,
              "semi_major_axis": Q_SMA, "orbits": Q_ORBITS, "altitude": Q_ALT, "guidance.t_go": Q_TGO,
              "guidance.v_go_axial": Q_VGO_AXIAL}
"""Criterion quantities -> index in the vector :func:`quantities` returns (apsis altitudes above A_EARTH, as the
library's)."""

# --- environment kernels (numba-compatible Python) -----------------------------------------------


def geodetic_altitude(x, y, z):
    """WGS-84 height above the ellipsoid [m] of an ECEF position [m] (Bowring, 4 iterations)."""
    p = math.sqrt(x * x + y * y + 1e-30)
    beta = math.atan2(z, (1.0 - F_EARTH) * p)
    lat = beta
    for _ in range(4):
        lat = math.atan2(z + EP2 * B_EARTH * math.sin(beta) ** 3, p - E2 * A_EARTH * math.cos(beta) ** 3)
        beta = math.atan2((1.0 - F_EARTH) * math.sin(lat), math.cos(lat))
    s, c = math.sin(lat), math.cos(lat)
    n = A_EARTH / math.sqrt(1.0 - E2 * s * s)
    return p * c + (z + E2 * n * s) * s - n


def us1976(z):
    """``(pressure [Pa], density [kg/m^3], speed of sound [m/s])`` at geometric altitude ``z`` [m]."""
    if z < Z_86:
        h = R0 * z / (R0 + z)
        i = 0
        while i < LAPSE.size - 1 and h >= H_LEVELS[i + 1]:
            i += 1
        dh = h - H_LEVELS[i]
        t_m = T_LEVEL[i] + LAPSE[i] * dh
        if LAPSE[i] == 0.0:
            p = P_LEVEL[i] * math.exp(-GMR * dh / T_LEVEL[i])
        else:
            p = P_LEVEL[i] * math.exp(-GMR * math.log1p(LAPSE[i] * dh / T_LEVEL[i]) / LAPSE[i])
        rho = p * M0 / (R_STAR * t_m)
    else:
        zt = min(z, Z_UP[-1])
        beyond = z - zt
        i = min(max(np.searchsorted(Z_UP, zt, side="right") - 1, 0), Z_UP.size - 2)
        w = W_UP[i]
        s = (zt - Z_UP[i]) / w
        v0, v1, d0, d1 = LNP_UP[i], LNP_UP[i + 1], DLNP_UP[i] * w, DLNP_UP[i + 1] * w
        lnp = v0 + s * (d0 + s * (3.0 * (v1 - v0) - 2.0 * d0 - d1 + s * (2.0 * (v0 - v1) + d0 + d1)))
        v0, v1, d0, d1 = LNRHO_UP[i], LNRHO_UP[i + 1], DLNRHO_UP[i] * w, DLNRHO_UP[i + 1] * w
        lnr = v0 + s * (d0 + s * (3.0 * (v1 - v0) - 2.0 * d0 - d1 + s * (2.0 * (v0 - v1) + d0 + d1)))
        p = math.exp(lnp + beyond * DLNP_UP[-1] + LNP_SHIFT)
        rho = math.exp(lnr + beyond * DLNRHO_UP[-1] + LNRHO_SHIFT)
    return p, rho, math.sqrt(GAMMA * p / rho)


def j2_gravity(x, y, z):
    """Point mass + J2 acceleration [m/s^2], ECI, at ECI position [m] (Vallado eq. 8-30)."""
    r2 = x * x + y * y + z * z
    k = 1.5 * J2 * R_J2 * R_J2 / r2
    zz = 5.0 * z * z / r2
    scale = -MU / (r2 * math.sqrt(r2))
    return scale * x * (1.0 + k * (1.0 - zz)), scale * y * (1.0 + k * (1.0 - zz)), scale * z * (1.0 + k * (3.0 - zz))


def table(x, par):
    """C_D of the table in ``par`` at Mach ``x``, linear, end values held."""
    n = int(par[P_NCD])
    if x <= par[P_CD]:
        return par[P_CD + n]
    for j in range(1, n):
        if x <= par[P_CD + j]:
            x0, x1 = par[P_CD + j - 1], par[P_CD + j]
            return par[P_CD + n + j - 1] + (x - x0) / (x1 - x0) * (par[P_CD + n + j] - par[P_CD + n + j - 1])
    return par[P_CD + 2 * n - 1]


# --- small 3-vector kernels on tuples (no allocation when compiled; plain Python when interpreted) --------


@register_jitable
def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@register_jitable
def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@register_jitable
def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@register_jitable
def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@register_jitable
def mul(s, a):
    return (s * a[0], s * a[1], s * a[2])


@register_jitable
def div(a, s):
    return (a[0] / s, a[1] / s, a[2] / s)


@register_jitable
def norm(a):
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@register_jitable
def unit(a):
    """``a / |a|``, zero at ``a = 0`` (as the library's ``safe_unit``)."""
    n = norm(a)
    if n == 0.0:
        return (0.0, 0.0, 0.0)
    return (a[0] / n, a[1] / n, a[2] / n)


# --- guidance laws: (t, x, v_rel (3,), gravity (3,), par) -> [direction (3), |v_go|, t_go, v_go . direction] ---


@register_jitable
def _command(d, v_go, t_go):
    return np.array([d[0], d[1], d[2], norm(v_go), t_go, dot(v_go, d)])


def constant_attitude(t, x, v_rel, grav, par):
    """Body x fixed in ECI: the unit vector ``par[P_G:P_G+3]`` (set at t0 from the reference frame and the
    pitch/yaw angles). No velocity to be gained."""
    return np.array([par[P_G], par[P_G + 1], par[P_G + 2], 0.0, 0.0, 0.0])


def zero_lift(t, x, v_rel, grav, par):
    """Body x along the Earth-relative velocity (gravity turn). No velocity to be gained."""
    n = math.sqrt(v_rel[0] ** 2 + v_rel[1] ** 2 + v_rel[2] ** 2)
    if n == 0.0:  # on the pad: up (the library takes the geodetic up; not reached in this deck)
        rn = math.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2)
        return np.array([x[0] / rn, x[1] / rn, x[2] / rn, 0.0, 0.0, 0.0])
    return np.array([v_rel[0] / n, v_rel[1] / n, v_rel[2] / n, 0.0, 0.0, 0.0])


@register_jitable
def _circle_v_go(r, v, target_radius):
    """``(v_go, i_r, i_t)`` towards the circle of radius ``target_radius`` [m] in the current orbit plane:
    ``sqrt(mu r_t)/|r| i_t - v`` (the library's ``circle_velocity_to_be_gained``)."""
    rn = norm(r)
    i_r = div(r, rn if rn > 0.0 else 1.0)
    i_t = cross(unit(cross(r, v)), i_r)
    return sub(mul(math.sqrt(MU * target_radius) / rn, i_t), v), i_r, i_t


@register_jitable
def _rocket_t_go(dv, mass, thrust, isp):
    """Burn time [s] to gain ``dv`` [m/s] from ``mass`` [kg] (Tsiolkovsky, constant thrust [N] and Isp [s])."""
    ve = isp * G0
    return mass * ve / thrust * -math.expm1(-dv / ve)


def velocity_required(t, x, v_rel, grav, par):
    """Terminal-safe explicit velocity-required steering into the circle of radius ``par[P_G]`` (the library's
    ``velocity_required_steering``; ``par[P_G:P_G+4]`` = target radius [m], assumed thrust [N], assumed Isp [s],
    floor of T [s]): t_go from the rocket equation on |v_go|; radial acceleration ``-6 (r - r_t)/T^2 - 4 v_r/T``
    (E-guidance) less the apparent gravity, |sin theta| <= 0.97; direction always downrange."""
    r_t, thrust, isp, min_t = par[P_G], par[P_G + 1], par[P_G + 2], par[P_G + 3]
    r = (x[0], x[1], x[2])
    v = (x[3], x[4], x[5])
    m = x[6]
    g = (grav[0], grav[1], grav[2])
    v_go, i_r, i_t = _circle_v_go(r, v, r_t)
    rn = norm(r)
    v_r = dot(v, i_r)
    v_t = dot(v, i_t)
    t_go = _rocket_t_go(norm(v_go), m, thrust, isp)
    big_t = max(t_go, min_t)
    a_thrust = thrust / m
    a_r = -6.0 * (rn - r_t) / big_t ** 2 - 4.0 * v_r / big_t
    g_eff = add(g, mul(v_t * v_t / rn, i_r))
    sin_theta = min(max((a_r - dot(g_eff, i_r)) / a_thrust, -0.97), 0.97)
    cos_theta = math.sqrt(1.0 - sin_theta ** 2)
    d = unit(add(mul(cos_theta - dot(g_eff, i_t) / a_thrust, i_t), mul(sin_theta, i_r)))
    return _command(d, v_go, t_go)


def velocity_required_terminal(t, x, v_rel, grav, par):
    """Terminal phase of :func:`velocity_required`: body x frozen along ``par[P_G:P_G+3]`` (the law's direction at
    the selecting event), v_go and t_go live (``par[P_G+3:P_G+6]`` = target radius [m], thrust [N], Isp [s])."""
    d = (par[P_G], par[P_G + 1], par[P_G + 2])
    v_go, _, _ = _circle_v_go((x[0], x[1], x[2]), (x[3], x[4], x[5]), par[P_G + 3])
    return _command(d, v_go, _rocket_t_go(norm(v_go), x[6], par[P_G + 4], par[P_G + 5]))


# UPFG (the library's flightsim_jax/gnc/peg.py, re-derived from its docstring formulas and written on scalars)
A_RT, A_V, A_GAMMA, A_STAGE, A_PASSES, A_N, A_STAGES = range(7)
"""Offsets in the guidance block of ``ascent``: target radius [m], speed [m/s], flight-path angle [rad], burning
stage index, UPFG passes, number of stages n, then thrust [N], Isp [s], ignition mass [kg], burn-out mass [kg]
(n each)."""


@register_jitable
def _point_gravity(x):
    return div(mul(-MU, x), norm(x) ** 3)


@register_jitable
def _target(r_p, i_h, r_t, speed, gamma):
    i_x = unit(sub(r_p, mul(dot(r_p, i_h), i_h)))
    i_z = cross(i_h, i_x)
    return mul(r_t, i_x), mul(speed, add(mul(math.sin(gamma), i_x), mul(math.cos(gamma), i_z))), i_z


@register_jitable
def _burn_integrals(dv, mass, par):
    """``(t_go, L, J, M2)`` of the remaining stages gaining ``dv`` [m/s] from ``mass`` [kg]: the stage partition
    by the rocket equation (stages before the burning one skipped, each up to its burn-out mass, the last as long
    as needed) and the closed-form moments of the thrust acceleration (peg.py ``stage_burns``,
    ``thrust_integrals``)."""
    b = P_G + A_STAGES
    n = int(par[P_G + A_N])
    stage = int(par[P_G + A_STAGE])
    cum_full = 0.0
    cum_t = 0.0
    t_go = big_l = big_j = m2 = 0.0
    for i in range(n):
        thrust, isp, ign, bo = par[b + i], par[b + n + i], par[b + 2 * n + i], par[b + 3 * n + i]
        ve = isp * G0
        m0 = mass if i == stage else ign
        full = ve * math.log(max(m0 / bo, 1.0)) if i >= stage else 0.0
        cum_full += full
        left = max(dv - (cum_full - full), 0.0)
        gained = (left if i == n - 1 else min(left, full)) if i >= stage else 0.0
        tau = m0 * ve / thrust
        t = tau * -math.expm1(-gained / ve)
        cum_t += t
        start = cum_t - t
        j = tau * gained - ve * t
        k = tau * j - 0.5 * ve * t * t
        t_go += t
        big_l += gained
        big_j += j + start * gained
        m2 += k + 2.0 * start * j + start * start * gained
    return t_go, big_l, big_j, m2


def ascent(t, x, v_rel, grav, par):
    """Stateless UPFG (PEG) ascent guidance: ``passes`` cycles from the library's cold start (target velocity at
    the current radius direction -> first t_go -> burn-out point at the mean velocity -> v_go with the gravity
    loss), each cycle: stage burn times -> thrust integrals -> linear-tangent steering (downrange position free)
    -> predicted burn-out state (second-order turning loss ``L / sqrt(1 + x)``) -> target there -> v_go update.
    Returns the last cycle's direction, the final v_go and its t_go."""
    r_t, speed, gamma = par[P_G + A_RT], par[P_G + A_V], par[P_G + A_GAMMA]
    m = x[6]
    r = (x[0], x[1], x[2])
    v = (x[3], x[4], x[5])
    i_h = unit(cross(r, v))
    g0 = _point_gravity(r)
    _, v_d, _ = _target(r, i_h, r_t, speed, gamma)
    t_go = _burn_integrals(norm(sub(v_d, v)), m, par)[0]
    r_d, v_d, i_z = _target(add(r, mul(0.5 * t_go, add(v, v_d))), i_h, r_t, speed, gamma)
    v_go = sub(sub(v_d, v), mul(0.5 * t_go, add(g0, _point_gravity(r_d))))
    d = (0.0, 0.0, 0.0)
    for _ in range(int(par[P_G + A_PASSES])):
        t_go, big_l, big_j, m2 = _burn_integrals(norm(v_go), m, par)
        big_s = big_l * t_go - big_j
        big_q = t_go * big_j - m2
        lam = unit(v_go)
        g1 = _point_gravity(r_d)
        v_grav = mul(t_go * 0.5, add(g0, g1))
        r_grav = mul(t_go * t_go, add(div(g0, 3.0), div(g1, 6.0)))
        r_go = sub(r_d, add(add(r, mul(t_go, v)), r_grav))
        r_go = add(r_go, mul((big_s - dot(lam, r_go)) / dot(lam, i_z), i_z))
        lam_dot = div(sub(r_go, mul(big_s, lam)), big_q - big_s * big_j / big_l)
        d = unit(sub(lam, div(mul(big_j, lam_dot), big_l)))
        spread = dot(lam_dot, lam_dot) * (m2 - big_j ** 2 / big_l) / big_l
        v_p = add(add(v, v_grav), div(mul(big_l, lam), math.sqrt(1.0 + spread)))
        r_p = add(add(add(r, mul(t_go, v)), r_grav), r_go)
        r_d, v_d, i_z = _target(r_p, i_h, r_t, speed, gamma)
        v_go = add(v_go, sub(v_d, v_p))
    return _command(d, v_go, _burn_integrals(norm(v_go), m, par)[0])


GUIDANCE = {"constant_attitude": constant_attitude, "zero_lift": zero_lift, "velocity_required": velocity_required,
            "velocity_required_terminal": velocity_required_terminal, "ascent": ascent}
"""Guidance law name (as the deck's) -> function. A new law is one more function and one more line."""

_KERNELS = (geodetic_altitude, us1976, j2_gravity, table)
_JIT_KERNELS = tuple(numba.njit(f) for f in _KERNELS)
_JIT_GUIDANCE = {name: numba.njit(f) for name, f in GUIDANCE.items()}


@functools.lru_cache(maxsize=None)
def make_functions(guidance_name, jit=True):
    """``(rhs(t, x, par) -> dx/dt, quantities(t, x, par) -> criterion quantities, event(t, x, par, ref) -> g,
    command(t, x, par) -> the guidance law's output)`` with the named guidance law; numba-compiled when ``jit``,
    else plain Python (the same source)."""
    geo, atm, grav_fn, cd_of = _JIT_KERNELS if jit else _KERNELS
    law = (_JIT_GUIDANCE if jit else GUIDANCE)[guidance_name]

    def environment(t, x):
        th = OMEGA * t
        c, s = math.cos(th), math.sin(th)
        alt = geo(c * x[0] + s * x[1], -s * x[0] + c * x[1], x[2])
        gx, gy, gz = grav_fn(x[0], x[1], x[2])
        v_rel = np.array([x[3] + OMEGA * x[1], x[4] - OMEGA * x[0], x[5]])
        return alt, np.array([gx, gy, gz]), v_rel

    env = numba.njit(environment) if jit else environment

    def rhs(t, x, par):
        alt, g, v_rel = env(t, x)
        p, rho, a = atm(alt)
        u = law(t, x, v_rel, g, par)
        thrust = max(par[P_THRUST] - par[P_EXIT] * p, 0.0)
        mdot = par[P_THRUST] / (par[P_ISP] * G0)
        m = x[6]
        acc = g + (thrust / m) * u[0:3]
        if par[P_AREA] > 0.0:
            speed = math.sqrt(v_rel[0] ** 2 + v_rel[1] ** 2 + v_rel[2] ** 2)
            if speed > 0.0:
                acc = acc - (0.5 * par[P_RHO] * rho * speed * par[P_AREA] * cd_of(speed / a, par) / m) * v_rel
        out = np.empty(8)
        out[0:3] = x[3:6]
        out[3:6] = acc
        out[6] = -mdot
        rxv = np.array([x[1] * x[5] - x[2] * x[4], x[2] * x[3] - x[0] * x[5], x[0] * x[4] - x[1] * x[3]])
        out[7] = math.sqrt(rxv[0] ** 2 + rxv[1] ** 2 + rxv[2] ** 2) / (x[0] ** 2 + x[1] ** 2 + x[2] ** 2)
        return out

    def quantities(t, x, par):
        alt, g, v_rel = env(t, x)
        u = law(t, x, v_rel, g, par)
        r = x[0:3]
        v = x[3:6]
        rn = math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
        vn = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
        h = np.array([r[1] * v[2] - r[2] * v[1], r[2] * v[0] - r[0] * v[2], r[0] * v[1] - r[1] * v[0]])
        hn = math.sqrt(h[0] ** 2 + h[1] ** 2 + h[2] ** 2)
        energy = 0.5 * vn * vn - MU / rn
        vxh = np.array([v[1] * h[2] - v[2] * h[1], v[2] * h[0] - v[0] * h[2], v[0] * h[1] - v[1] * h[0]])
        e_vec = vxh / MU - r / rn
        e = math.sqrt(e_vec[0] ** 2 + e_vec[1] ** 2 + e_vec[2] ** 2)
        semi_latus = hn * hn / MU
        q = np.empty(11)
        q[Q_TIME] = t
        q[Q_PROPELLANT] = x[6] - par[P_BURNOUT]
        q[Q_VGO] = u[3]
        q[Q_PERI] = semi_latus / (1.0 + e) - A_EARTH
        q[Q_APO] = semi_latus / max(1.0 - e, 1e-12) - A_EARTH
        q[Q_FPA] = math.asin(min(max((r[0] * v[0] + r[1] * v[1] + r[2] * v[2]) / (rn * max(vn, 1e-12)), -1.0), 1.0))
        q[Q_SMA] = -MU / (2.0 * energy)
        q[Q_ORBITS] = x[7] / (2.0 * math.pi)
        q[Q_ALT] = alt
        q[Q_TGO] = u[4]
        q[Q_VGO_AXIAL] = u[5]
        return q

    qty = numba.njit(quantities) if jit else quantities

    def event(t, x, par, ref):
        """min over the criteria in ``ref`` (rows of 5: quantity index, target, rising (1) or falling (0),
        scale, reference value) of the normalised criterion ``g``."""
        q = qty(t, x, par)
        g = 1e6
        for c in range(ref.size // 5):
            value = q[int(ref[5 * c])] - ref[5 * c + 4]
            gc = (ref[5 * c + 1] - value) if ref[5 * c + 2] > 0.5 else (value - ref[5 * c + 1])
            g = min(g, gc / ref[5 * c + 3])
        return g

    def command(t, x, par):
        _, g, v_rel = env(t, x)
        return law(t, x, v_rel, g, par)

    if jit:
        return numba.njit(rhs), qty, numba.njit(event), numba.njit(command)
    return rhs, qty, event, command


# --- the deck's event sequence ------------------------------------------------------------------------


def load_deck_toml(path):
    """The deck as a plain dict (``tomllib``) and its events by name."""
    with open(path, "rb") as fh:
        deck = tomllib.load(fh)
    return deck, {e["name"]: e for e in deck["events"]}


UPFG_PASSES = 3  # AscentGuidance's default number of cycles per evaluation (the deck does not set it)


def guidance_setting(event):
    """The guidance inputs an event sets, as the twin's tuple, or None: ``("constant_attitude", reference frame,
    pitch [rad] or None (keep), yaw [rad] or None)``, ``("zero_lift",)``, ``("velocity_required_terminal",
    (target radius, thrust, Isp))`` (attitude frozen at the event), or ``(law, parameters)`` (the guidance block of
    ``par``). A key the twin does not model is refused (so a deck change cannot pass unnoticed)."""
    g = event.get("inputs", {}).get("guidance")
    if g is None:
        return None
    model = g.get("model")
    known = {"constant_attitude": {"q_eci_ref", "pitch_deg", "yaw_deg"}, "zero_lift": set(),
             "velocity_required": {"target_radius", "thrust", "isp", "min_time_to_go"},
             "velocity_required_terminal": {"q_eci_ref", "target_radius", "thrust", "isp"},
             "ascent": {"target_radius", "target_speed", "target_flight_path_angle", "target_flight_path_angle_deg",
                        "thrust", "isp", "ignition_mass", "burnout_mass", "stage"}}
    if model not in known or set(g) - {"model"} - known[model]:
        raise ValueError(f"{event['name']}.inputs.guidance: the twin does not model {model!r} with keys "
                         f"{sorted(set(g) - {'model'})}")
    if model == "constant_attitude":
        angle = lambda key: math.radians(g[key]) if key in g else None  # noqa: E731
        return ("constant_attitude", g.get("q_eci_ref", "launch"), angle("pitch_deg"), angle("yaw_deg"))
    if model == "zero_lift":
        return ("zero_lift",)
    if model == "velocity_required":
        return (model, (g["target_radius"], g["thrust"], g["isp"], g.get("min_time_to_go", 1.0)))
    if model == "velocity_required_terminal":
        if g.get("q_eci_ref") != "event_attitude":
            raise ValueError(f"{event['name']}.inputs.guidance.q_eci_ref: the twin freezes the attitude at the event")
        return (model, (g["target_radius"], g["thrust"], g["isp"]))
    gamma = (math.radians(g["target_flight_path_angle_deg"]) if "target_flight_path_angle_deg" in g
             else g.get("target_flight_path_angle", 0.0))
    n = len(g["thrust"])
    return ("ascent", (g["target_radius"], g["target_speed"], gamma, g.get("stage", 0), UPFG_PASSES, n,
                       *g["thrust"], *g["isp"], *g["ignition_mass"], *g["burnout_mass"]))


def phases(deck_events):
    """The deck's flight as a plain list of events, in the order they end phases (E1 starts the flight).

    Each entry: ``name``; ``criteria`` (the deck's, quantity / target / direction / scale / since); ``side``: the
    roving and secondary events monitored during the phase that ends here that set no inputs (they only split the
    library's phases: here they are recorded, not restarted at); ``secondary``: an ordered secondary that sets
    inputs (F5), monitored together with the ordered primary that follows it, which supersedes it when it comes
    first; ``jettison``; and ``set``, the t0 changes (``stage``, ``rocket`` = (thrust, Isp, exit area) or None or
    "last", ``area`` (0: no drag), ``guidance``: :func:`guidance_setting`).
    """
    def inp(name, slot):
        return deck_events[name].get("inputs", {}).get(slot, {})

    def rocket(name):
        p = inp(name, "propulsion")
        return (p["thrust_vac"], p["isp_vac"], p["exit_area"])

    def event(name, side=(), secondary=False, **setting):
        g = guidance_setting(deck_events[name])
        if g is not None:
            setting["guidance"] = g
        return dict(name=name, side=side, secondary=secondary, jettison=deck_events[name].get("jettison", False),
                    set=setting)

    terminal = [event("F5", secondary=True)] if "F5" in deck_events else []
    return [
        event("E1", stage=inp("E1", "mass")["stage"], rocket=rocket("E1"), area=inp("E1", "aerodynamics")["area"]),
        event("E2"),
        event("E3", stage=inp("E3", "mass")["stage"], rocket=rocket("E3"), area=inp("E3", "aerodynamics")["area"]),
        event("E4", stage=inp("E4", "mass")["stage"], rocket=rocket("E4")),
        *terminal,
        event("E5", stage=inp("E5", "mass")["stage"], rocket=None, area=0.0),
        event("E6", rocket=rocket("E6")),
        event("E7", side=("S1", "R1"), rocket=None),
        event("E8", side=("R1",), rocket="last"),
        event("E9", side=("R1",), rocket=None),
        event("E10", side=("R1",)),
    ]


def dcm_ned_from_ecef(lat, lon):
    """Rows: North, East, Down unit vectors in ECEF at geodetic latitude, longitude [rad]."""
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    return np.array([[-sl * co, -sl * so, cl], [-so, co, 0.0], [-cl * co, -cl * so, -sl]])


def velocity_frame(r, v):
    """Columns x, y, z of the velocity frame: x along v, z toward the Earth in the r-v plane (as the library's)."""
    x = v / np.linalg.norm(v)
    z = -r + np.dot(r, x) * x
    z = z / np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z], axis=1)


def thrust_isp_factors(thrust_factor, isp_factor, n_stages=4, thrust_from_stage=2):
    """Dispersion factors of the older study: the vacuum thrust of stages ``thrust_from_stage`` and later (set at
    E4 and later) scaled by ``thrust_factor``, every stage's Isp by ``isp_factor``, nothing else."""
    thrust = np.where(np.arange(n_stages) >= thrust_from_stage, float(thrust_factor), 1.0)
    return dict(thrust=thrust, isp=np.full(n_stages, float(isp_factor)))


class Mission:
    """The four-stage mission, numbers from the deck file, with dispersion ``factors`` (the library's population,
    ``flightsim_jax.analysis.disperse_population``, applied here on its own): a mapping with any of ``thrust``,
    ``isp`` (per stage: what the engine delivers while that stage is the mass model's stage), ``dry_mass``,
    ``propellant`` (per stage), ``cd`` (the drag table's values), ``density`` (the atmosphere's); missing: 1.
    The guidance laws keep the nominal values of the deck. :meth:`run_scipy` and :meth:`run_dp5` fly it."""

    def __init__(self, deck_path, factors=None, jit=True):
        deck, ev = load_deck_toml(deck_path)
        self.deck, self.events, self.jit = deck, ev, jit
        self.phases = phases(ev)
        self.names = [p["name"] for p in self.phases]
        mass = ev["E1"]["inputs"]["mass"]
        n = len(mass["dry_masses"])
        f = {k: np.asarray(v, float) for k, v in (factors or {}).items()}
        unknown = set(f) - {"thrust", "isp", "dry_mass", "propellant", "cd", "density"}
        if unknown:
            raise ValueError(f"Mission factors: unknown {sorted(unknown)}")
        one = np.ones(n)
        self.kt, self.ki = f.get("thrust", one), f.get("isp", one)
        self.dry = np.asarray(mass["dry_masses"], float) * f.get("dry_mass", one)
        self.prop = np.asarray(mass["propellant_masses"], float) * f.get("propellant", one)
        self.payload = float(mass["payload_mass"])
        self.density = float(f.get("density", 1.0))
        cd = deck["tables"][ev["E1"]["inputs"]["aerodynamics"]["cd"]]
        self.cd = np.concatenate([[len(cd["breakpoints"])], cd["breakpoints"],
                                  np.asarray(cd["values"], float) * float(f.get("cd", 1.0))]).astype(float)
        self.t_max = float(deck["solver"]["t_max"])
        self.side = {e["name"]: e["criteria"] for e in deck["events"] if e["class"] != "ordered_primary"}
        ini = deck["initial"]
        self.lat, self.lon = math.radians(ini["latitude_deg"]), math.radians(ini["longitude_deg"])
        self.functions = {name: make_functions(name, jit) for name in GUIDANCE}

    def burnout_mass(self, stage):
        return self.payload + self.dry[stage:].sum() + self.prop[stage + 1:].sum()

    def initial_state(self):
        """``x0`` on the pad at t = 0 (ECI = ECEF), liftoff mass, zero angle."""
        a, lat, lon = A_EARTH, self.lat, self.lon
        n = a / math.sqrt(1.0 - E2 * math.sin(lat) ** 2)
        r = np.array([n * math.cos(lat) * math.cos(lon), n * math.cos(lat) * math.sin(lon), n * (1 - E2) * math.sin(lat)])
        v = np.cross([0.0, 0.0, OMEGA], r)
        m = self.payload + self.dry.sum() + self.prop.sum()
        return np.concatenate([r, v, [m, 0.0]])

    def command(self, t, x, cfg):
        """The acting guidance law's output ``[direction (3), |v_go|, t_go, v_go_axial]`` at ``(t, x)``."""
        return np.asarray(self.functions[cfg["guidance"][0]][3](t, x, self.par(cfg)))

    def apply(self, k, t, x, cfg):
        """t0 of event ``k``: jettison, then the event's inputs; returns the new state and configuration."""
        ph = self.phases[k]
        s = ph["set"]
        attitude_at_event = None
        if s.get("guidance", ("",))[0] == "velocity_required_terminal":  # the acting attitude at t-
            attitude_at_event = tuple(self.command(t, x, cfg)[0:3])
        x = x.copy()
        cfg = dict(cfg)
        if ph.get("jettison"):
            x[6] = self.burnout_mass(cfg["stage"]) - self.dry[cfg["stage"]]
        if "stage" in s:
            cfg["stage"] = s["stage"]
        if "rocket" in s:
            if s["rocket"] is None:
                cfg["rocket"] = None
            elif s["rocket"] == "last":
                cfg["rocket"] = cfg["last_rocket"]
            else:
                thrust, isp, exit_area = s["rocket"]
                cfg["rocket"] = (thrust * self.kt[cfg["stage"]], isp * self.ki[cfg["stage"]], exit_area)
                cfg["last_rocket"] = cfg["rocket"]
        if "area" in s:
            cfg["area"] = s["area"]
        if "guidance" in s:
            g = s["guidance"]
            if g[0] == "constant_attitude":
                frame, pitch, yaw = g[1], g[2], g[3]
                pitch = cfg.get("pitch", 0.0) if pitch is None else pitch
                yaw = cfg.get("yaw", 0.0) if yaw is None else yaw
                cfg["pitch"], cfg["yaw"] = pitch, yaw
                c_eci_ref = (dcm_ned_from_ecef(self.lat, self.lon).T if frame == "launch"
                             else velocity_frame(x[0:3], x[3:6]))
                body_x = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch)])
                cfg["guidance"] = ("constant_attitude", tuple(c_eci_ref @ body_x))
            elif g[0] == "zero_lift":
                cfg["guidance"] = ("zero_lift", ())
            elif g[0] == "velocity_required_terminal":
                cfg["guidance"] = (g[0], attitude_at_event + tuple(g[1]))
            else:
                cfg["guidance"] = (g[0], tuple(g[1]))
        return x, cfg

    def par(self, cfg):
        rocket = cfg["rocket"] or (0.0, 1.0, 0.0)
        guidance = np.zeros(N_G)
        params = cfg["guidance"][1]
        guidance[:len(params)] = params
        return np.concatenate([[rocket[0], rocket[1], rocket[2], cfg["area"], self.burnout_mass(cfg["stage"]),
                                self.density], guidance, self.cd])

    def criteria_rows(self, criteria, refs):
        """``ref`` rows of :func:`make_functions`' event for a list of deck criteria."""
        rows = []
        for c in criteria:
            since = c.get("since")
            rows += [QUANTITIES[c["quantity"]], c["target"], 1.0 if c.get("direction", "rising") == "rising" else 0.0,
                     c.get("scale", 1.0), refs[since][QUANTITIES[c["quantity"]]] if since else 0.0]
        return np.asarray(rows, float)

    def _fly(self, integrate):
        """The phase loop; ``integrate(functions, t, x, par, ref, side_refs) -> (t_e, x_e, side_times, steps,
        nfev)``. A phase ending at an ordered secondary that sets inputs (``secondary``) also monitors the next
        ordered primary; the primary wins a tie and, when it fires first, the secondary is dropped."""
        x = self.initial_state()
        t = 0.0
        x, cfg = self.apply(0, t, x, dict(stage=0, rocket=None, area=0.0))
        quantities_at = {}
        times = {"E1": t}
        states = {"E1": x.copy()}
        fired_side = set()
        steps = nfev = 0
        quantities_at["E1"] = np.asarray(self.functions[cfg["guidance"][0]][1](t, x, self.par(cfg)))
        k = 1
        while k < len(self.phases):
            ph = self.phases[k]
            group = [k, k + 1] if ph.get("secondary") else [k]
            fns = self.functions[cfg["guidance"][0]]
            par = self.par(cfg)
            refs = [self.criteria_rows(self.events[self.phases[j]["name"]]["criteria"], quantities_at) for j in group]
            ref = np.concatenate(refs)
            side = [s for s in ph.get("side", ()) if s not in fired_side]
            side_refs = [self.criteria_rows(self.side[s], quantities_at) for s in side]
            if fns[2](t, x, par, ref) <= EVENT_TOLERANCE:  # already at zero: a zero-length phase
                t_e, x_e, side_t = t, x, [None] * len(side)
            else:
                t_e, x_e, side_t, ns, nf = integrate(fns, t, x, par, ref, side_refs)
                steps, nfev = steps + ns, nfev + nf
            for s, ts in zip(side, side_t):
                if ts is not None:
                    times[s] = ts
                    fired_side.add(s)
            fired = group[0]
            if len(group) == 2:  # which one fired: the primary where it is at zero too
                g = [fns[2](t_e, x_e, par, r) for r in refs]
                if g[1] <= max(min(g), 0.0) + EVENT_TOLERANCE:
                    fired = group[1]
            t = t_e
            x, cfg = self.apply(fired, t, x_e, cfg)
            times[self.phases[fired]["name"]] = t
            states[self.phases[fired]["name"]] = x.copy()
            quantities_at[self.phases[fired]["name"]] = np.asarray(
                self.functions[cfg["guidance"][0]][1](t, x, self.par(cfg)))
            k = fired + 1
        return dict(event_time=times, event_state=states, x=x, steps=steps, nfev=nfev)

    def run_scipy(self, method, rtol, atol):
        """Fly with ``solve_ivp``: terminal events for the phase's criteria, non-terminal ones for its side
        events. Returns ``dict(event_time={name: t}, event_state={name: state after the event's t0 (t+; the last
        event: its t-)}, x=final state, steps, nfev)``."""
        from scipy.integrate import solve_ivp

        def integrate(fns, t, x, par, ref, side_refs):
            rhs, event = fns[0], fns[2]
            terminal = []
            for j in range(ref.size // 5):
                def g(tt, xx, row=ref[5 * j:5 * j + 5]):
                    return event(tt, xx, par, row)
                g.terminal, g.direction = True, -1
                terminal.append(g)
            side = []
            for row in side_refs:
                def g(tt, xx, row=row):
                    return event(tt, xx, par, row)
                g.terminal, g.direction = False, -1
                side.append(g)
            sol = solve_ivp(lambda tt, xx: rhs(tt, xx, par), (t, self.t_max), x, method=method, rtol=rtol, atol=atol,
                            events=terminal + side)
            if sol.status != 1:
                raise RuntimeError(f"solve_ivp {method}: phase from t = {t:.3f} s ended without its event "
                                   f"({sol.message})")
            hits = [(sol.t_events[j][0], j) for j in range(len(terminal)) if sol.t_events[j].size]
            t_e, j = min(hits)
            x_e = sol.y_events[j][0]
            side_t = [float(sol.t_events[len(terminal) + i][0]) if sol.t_events[len(terminal) + i].size else None
                      for i in range(len(side))]
            return float(t_e), np.asarray(x_e), side_t, sol.t.size - 1, sol.nfev

        return self._fly(integrate)

    def run_dp5(self, rtol, atol, max_steps=100_000):
        """Fly with the numba Dormand-Prince 5(4) (``_dopri5.solve``); side events are not monitored (they set
        no inputs). Returns as :meth:`run_scipy`."""
        empty = np.zeros(0)

        def integrate(fns, t, x, par, ref, side_refs):
            t_e, x_e, _, ns, nf, status = _dopri5.solve(fns[0], fns[2], t, self.t_max, x, par, ref, empty, rtol, atol,
                                                        max_steps)
            if status != _dopri5.STATUS_EVENT:
                raise RuntimeError(f"numba DP5: phase from t = {t:.3f} s ended without its event (status {status})")
            return t_e, x_e, [None] * len(side_refs), ns, nf

        return self._fly(integrate)


def study_factors(deck_path, values):
    """The :class:`Mission` factors of one sample of a Monte Carlo study of the deck (``flightsim_jax.studies``):
    ``values`` maps the dataset's dispersed columns (deck paths, ``[i]`` per array element, deck units) to the
    sample's values; each factor is the value over the deck's own nominal. The deck's dispersions (four_stage.toml:
    ``events.E1/E3/E4/E6.propulsion.thrust_vac`` and ``isp_vac``, ``events.E1.mass.dry_masses`` and
    ``propellant_masses``, ``tables.cd_launch.values`` (one shared factor), ``events.E1.atmosphere.density_scale``)
    are mapped to the stage in force after each engine event (as the twin's :meth:`Mission.apply`); a column the
    twin cannot represent is refused."""
    deck, ev = load_deck_toml(deck_path)
    mass = ev["E1"]["inputs"]["mass"]
    n = len(mass["dry_masses"])
    f = {k: np.ones(n) for k in ("thrust", "isp", "dry_mass", "propellant")}
    stage_after, stage = {}, 0
    for ph in phases(ev):
        stage = ph["set"].get("stage", stage)
        stage_after[ph["name"]] = stage
    cd_nominal = np.asarray(deck["tables"][ev["E1"]["inputs"]["aerodynamics"]["cd"]]["values"], float)
    cd = []
    for col, v in values.items():
        v = float(v)
        parts = col.split(".")
        if parts[0] == "events" and parts[2] == "propulsion" and parts[3] in ("thrust_vac", "isp_vac"):
            key = "thrust" if parts[3] == "thrust_vac" else "isp"
            f[key][stage_after[parts[1]]] = v / ev[parts[1]]["inputs"]["propulsion"][parts[3]]
        elif col.startswith("events.E1.mass.dry_masses["):
            i = int(col.split("[")[1][:-1])
            f["dry_mass"][i] = v / mass["dry_masses"][i]
        elif col.startswith("events.E1.mass.propellant_masses["):
            i = int(col.split("[")[1][:-1])
            f["propellant"][i] = v / mass["propellant_masses"][i]
        elif col.startswith("tables.cd_launch.values["):
            cd.append(v / cd_nominal[int(col.split("[")[1][:-1])])
        elif col == "events.E1.atmosphere.density_scale":
            f["density"] = v / ev["E1"]["inputs"]["atmosphere"].get("density_scale", 1.0)
        else:
            raise ValueError(f"study_factors: the twin does not model the dispersion of {col!r}")
    if cd:
        if np.ptp(cd) > 1e-12 * np.mean(cd):
            raise ValueError("study_factors: the twin scales the C_D table by one factor (a shared dispersion)")
        f["cd"] = float(np.mean(cd))
    return f

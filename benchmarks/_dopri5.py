"""An adaptive Dormand-Prince 5(4) integrator compiled with numba, for the benchmarks' baselines.

The integrator a performance-minded user would write by hand: the Dormand-Prince 5(4) pair with FSAL, the
error estimate of Hairer's DOPRI5, the RMS error norm that diffrax's ``PIDController`` uses
(``rms(err_i / (atol + rtol max(|y0_i|, |y1_i|)))``), Hairer's PI step-size control (beta = 0.04, safety 0.9,
step ratio in [0.2, 10]), Hairer's initial-step estimate, the 4th-order continuous extension of DOPRI5 for
output on a grid, and an event function ``g(t, y, par, ref)`` (> 0 before, crossing zero at the event) that
ends the solve, its time root-found by bisection on the continuous extension (to 1e-10 s + 1e-14 t, as the
library's event root finder).

Reference: E. Hairer, S. P. Norsett, G. Wanner, *Solving Ordinary Differential Equations I*, 2nd ed.
(Springer, 1993), section II.5 (Table 5.2), II.4 (step control, eq. 4.12-4.13), II.6 (dense output), and the
authors' ``dopri5.f`` (initial step ``hinit``, PI controller, dense-output coefficients).

``rhs(t, y, par) -> dy/dt`` and ``event(t, y, par, ref) -> g`` are numba-compiled functions passed as
arguments (each distinct pair compiles its own specialisation).
"""

import math

import numba
import numpy as np

# Dormand-Prince 5(4) (Hairer, Norsett & Wanner, Table 5.2)
C2, C3, C4, C5 = 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0
A21 = 1.0 / 5.0
A31, A32 = 3.0 / 40.0, 9.0 / 40.0
A41, A42, A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
A51, A52, A53, A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
A61, A62, A63, A64, A65 = 9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0
A71, A73, A74, A75, A76 = 35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0
E1, E3, E4, E5, E6, E7 = (71.0 / 57600.0, -71.0 / 16695.0, 71.0 / 1920.0, -17253.0 / 339200.0, 22.0 / 525.0,
                          -1.0 / 40.0)
# dense output (dopri5.f, CONTD5)
D1, D3, D4 = -12715105075.0 / 11282082432.0, 87487479700.0 / 32700410799.0, -10690763975.0 / 1880347072.0
D5, D6, D7 = 701980252875.0 / 199316789632.0, -1453857185.0 / 822651844.0, 69997945.0 / 29380423.0

BETA = 0.04  # PI controller: weight of the previous error
SAFETY = 0.9
FAC_MIN, FAC_MAX = 0.2, 10.0  # bounds of h_new / h
ROOT_ATOL, ROOT_RTOL = 1e-10, 1e-14  # event-time bracket [s], as the library's Bisection root finder

STATUS_T1, STATUS_EVENT, STATUS_MAX_STEPS = 0, 1, 2


@numba.njit(cache=False)
def _rms(err, y0, y1, rtol, atol):
    s = 0.0
    for i in range(err.size):
        sc = atol + rtol * max(abs(y0[i]), abs(y1[i]))
        s += (err[i] / sc) ** 2
    return math.sqrt(s / err.size)


@numba.njit(cache=False)
def _dense(rc, theta):
    """State at ``t_old + theta h`` from the continuous-extension coefficients ``rc`` (5, n)."""
    t1 = 1.0 - theta
    return rc[0] + theta * (rc[1] + t1 * (rc[2] + theta * (rc[3] + t1 * rc[4])))


@numba.njit(cache=False)
def no_event(t, y, par, ref):
    """The event function of a solve without events (never fires)."""
    return 1.0


@numba.njit(cache=False, nogil=True)
def solve(rhs, event, t0, t1, y0, par, ref, ts, rtol, atol, max_steps):
    """Integrate ``dy/dt = rhs(t, y, par)`` from ``t0`` to ``t1`` [s] or until ``event`` crosses zero.

    Args:
        ts: output times (ascending, within [t0, t1]); states there from the continuous extension.
        ref: reference values passed to ``event`` (e.g. criterion values at an earlier event).

    Returns:
        ``(t_end, y_end, ys (len(ts), n), steps (accepted + rejected), rhs evaluations, status)``; status 0:
        reached ``t1``, 1: the event fired at ``t_end``, 2: ``max_steps`` reached.
    """
    n = y0.size
    ys = np.full((ts.size, n), np.nan)
    y = y0.copy()
    t = t0
    k1 = rhs(t, y, par)
    nfev = 1
    i_ts = 0
    while i_ts < ts.size and ts[i_ts] <= t0:
        ys[i_ts] = y
        i_ts += 1
    if event(t, y, par, ref) <= 0.0:
        return t, y, ys, 0, nfev, STATUS_EVENT
    # Hairer's initial step
    d0 = 0.0
    d1 = 0.0
    for i in range(n):
        sc = atol + rtol * abs(y[i])
        d0 += (y[i] / sc) ** 2
        d1 += (k1[i] / sc) ** 2
    d0 = math.sqrt(d0 / n)
    d1 = math.sqrt(d1 / n)
    h = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h = min(h, t1 - t0)
    f1 = rhs(t + h, y + h * k1, par)
    nfev += 1
    d2 = 0.0
    for i in range(n):
        sc = atol + rtol * abs(y[i])
        d2 += ((f1[i] - k1[i]) / sc) ** 2
    d2 = math.sqrt(d2 / n) / h
    dm = max(d1, d2)
    h1 = max(1e-6, h * 1e-3) if dm <= 1e-15 else (0.01 / dm) ** 0.2
    h = min(100.0 * h, h1, t1 - t0)

    err_old = 1e-4
    rejected = False
    steps = 0
    status = STATUS_T1
    rc = np.empty((5, n))
    while t < t1:
        if steps >= max_steps:
            status = STATUS_MAX_STEPS
            break
        last = t + 1.01 * h >= t1
        if last:
            h = t1 - t
        k2 = rhs(t + C2 * h, y + h * (A21 * k1), par)
        k3 = rhs(t + C3 * h, y + h * (A31 * k1 + A32 * k2), par)
        k4 = rhs(t + C4 * h, y + h * (A41 * k1 + A42 * k2 + A43 * k3), par)
        k5 = rhs(t + C5 * h, y + h * (A51 * k1 + A52 * k2 + A53 * k3 + A54 * k4), par)
        k6 = rhs(t + h, y + h * (A61 * k1 + A62 * k2 + A63 * k3 + A64 * k4 + A65 * k5), par)
        y_new = y + h * (A71 * k1 + A73 * k3 + A74 * k4 + A75 * k5 + A76 * k6)
        k7 = rhs(t + h, y_new, par)
        nfev += 6
        steps += 1
        err = h * (E1 * k1 + E3 * k3 + E4 * k4 + E5 * k5 + E6 * k6 + E7 * k7)
        e = _rms(err, y, y_new, rtol, atol)
        fac11 = e ** (0.2 - 0.75 * BETA)
        if e <= 1.0:
            fac = fac11 / err_old ** BETA
            fac = max(1.0 / FAC_MAX, min(1.0 / FAC_MIN, fac / SAFETY))
            h_new = h / fac
            if rejected:
                h_new = min(h_new, h)
            err_old = max(e, 1e-4)
            rejected = False
            # continuous extension on [t, t + h]
            dy = y_new - y
            bspl = h * k1 - dy
            rc[0] = y
            rc[1] = dy
            rc[2] = bspl
            rc[3] = dy - h * k7 - bspl
            rc[4] = h * (D1 * k1 + D3 * k3 + D4 * k4 + D5 * k5 + D6 * k6 + D7 * k7)
            t_new = t1 if last else t + h
            g = event(t_new, y_new, par, ref)
            if g <= 0.0:  # bisection on the continuous extension
                lo, hi = 0.0, 1.0
                while (hi - lo) * h > ROOT_ATOL + ROOT_RTOL * abs(t_new):
                    mid = 0.5 * (lo + hi)
                    if event(t + mid * h, _dense(rc, mid), par, ref) <= 0.0:
                        hi = mid
                    else:
                        lo = mid
                theta = 0.5 * (lo + hi)
                t_new = t + theta * h
                y_new = _dense(rc, theta)
                status = STATUS_EVENT
            while i_ts < ts.size and ts[i_ts] <= t_new:
                ys[i_ts] = _dense(rc, (ts[i_ts] - t) / h)
                i_ts += 1
            t = t_new
            y = y_new
            k1 = k7
            if status == STATUS_EVENT:
                break
            h = h_new
        else:
            h = h / min(1.0 / FAC_MIN, fac11 / SAFETY)
            rejected = True
    return t, y, ys, steps, nfev, status

"""Sampled-data models in the executive (DESIGN 8, issue 10): a digital PI body-rate loop (32 Hz, zero-order
hold) on a first-order plant against its exact discrete-time solution; outputs held between samples; the sample
clock restarting at an event; vmap equal to a loop; reverse-mode gradients through 10^4 sample intervals against
forward mode; bad input refused with the deck field named.

The plant: a rigid body of unit inertia (the null mass model), no gravity, a non-rotating Earth, and a linear rate
damping added here as the aerodynamic moment, ``M = -c w``, so each body axis is ``dw/dt = u - c w``: first order,
with the exact zero-order-hold recursion ``w_{k+1} = a w_k + (1 - a) u_k / c``, ``a = exp(-c T)``.
"""

import dataclasses
from pathlib import Path
from typing import final

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax import InputError
from flightsim_jax.executive.trajectory import run_mission
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.vehicle._base import AbstractAerodynamics, ForcesMoments

DECK = Path(__file__).parent / "data" / "pi_rate_discrete.toml"
C = 0.5  # rate damping [N m / (rad/s)] (unit inertia: a time constant of 2 s)


@final
class RateDamping(AbstractAerodynamics):
    """Test plant: a moment opposing the body rate relative to the air, ``-c w`` [N m]."""

    c: jnp.ndarray

    def __call__(self, air, cg=None):
        return ForcesMoments(jnp.zeros(3), -self.c * air.w_air_body)


def _with_plant(program, c=C):
    n = len(program.layout.event_names)
    rep = dataclasses.replace
    return rep(program, models=rep(program.models, aerodynamics=RateDamping(jnp.asarray(c))),
               table=rep(program.table, aerodynamics=RateDamping(jnp.full(n, c))),
               mask=rep(program.mask, aerodynamics=RateDamping(jnp.zeros(n, bool))),
               from_event=rep(program.from_event, aerodynamics=RateDamping(jnp.zeros(n, jnp.int32))))


def _with_gains(program, kp, period):
    """The first event's proportional gain [N m s/rad] and sample period [s] (traceable)."""
    return eqx.tree_at(lambda p: (p.models.control.kp, p.models.control.period), program, (kp, period))


def zoh_reference(segments, period, c, times):
    """The exact sampled-data solution: per segment ``(t_start, t_stop, kp, ki, rate_cmd)``, samples at
    ``t_start + j period`` below ``t_stop``, the law of ``DiscretePIRate`` there, and between samples the exact
    solution of ``dw/dt = u - c w`` with ``u`` held. Returns ``w`` and ``u`` at ``times`` (right-continuous) and
    the sample table ``(t_s, w_s, u_s)``."""
    w, x, u, t_cur = np.zeros(3), np.zeros(3), np.zeros(3), 0.0
    samples = []
    for t_start, t_stop, kp, ki, r in segments:
        j = 0
        while t_start + j * period < t_stop:
            t_s = t_start + j * period
            w = u / c + (w - u / c) * np.exp(-c * (t_s - t_cur))
            e = np.asarray(r) - w
            u = kp * e + ki * x
            x = x + period * e
            samples.append((t_s, w.copy(), u.copy()))
            t_cur, j = t_s, j + 1
    ts = np.array([s[0] for s in samples])
    idx = np.searchsorted(ts, times, side="right") - 1
    w_s = np.array([s[1] for s in samples])[idx]
    u_s = np.array([s[2] for s in samples])[idx]
    dt = (np.asarray(times) - ts[idx])[:, None]
    return u_s / c + (w_s - u_s / c) * np.exp(-c * dt), u_s, samples


@pytest.fixture(scope="module")
def spec():
    return load_deck(DECK)


@pytest.fixture(scope="module")
def flown(spec):
    program = _with_plant(build_mission(spec))
    return program, jax.device_get(run_mission(program))


def _segments(res):
    t_e = float(res.event_time[1])
    return [(0.0, t_e, 2.0, 4.0, (0.1, -0.2, 0.3)), (t_e, 2.0, 1.0, 4.0, (0.0, 0.1, -0.1))]


def test_pi_loop_matches_the_exact_zero_order_hold_solution(flown):
    """At every grid point (1/128 s; the first 36 sample instants lie on it) the body rates equal the exact
    sampled-data solution, through the event at 1.1 s where the gains change and the sample clock restarts
    (``t_ref`` = the event time). Required 1e-10; measured 1.3e-13 rad/s at most (rtol 1e-12, atol 1e-13; about
    one Tsit5 step per 1/32 s interval), 2.8e-14 at the end."""
    program, res = flown
    assert int(res.status) == 0
    t = np.asarray(program.grid)
    flying = t <= float(res.t_final)
    w_ref, _, samples = zoh_reference(_segments(res), 1 / 32, C, t[flying])
    w = np.asarray(res.history["body_rates"])[flying]
    assert len(samples) == 36 + 29  # 0 ... 35/32 s, then 1.1 + j/32 s below 2 s
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=4e-13)
    # and at the end of the flight (2.0 s, between samples)
    w_end, _, _ = zoh_reference(_segments(res), 1 / 32, C, np.array([float(res.t_final)]))
    np.testing.assert_allclose(np.asarray(res.y_final.w), w_end[0], rtol=0, atol=8.5e-14)


def test_outputs_are_held_between_samples(flown):
    """The control moment on the grid is the value computed at the last sample instant at or before it: constant
    over each sample interval (four grid points each), changing only at the sample instants, equal to the exact
    solution's ``u_k`` (measured: to 1.5e-14 N m)."""
    program, res = flown
    t = np.asarray(program.grid)
    flying = t <= float(res.t_final)
    _, u_ref, _ = zoh_reference(_segments(res), 1 / 32, C, t[flying])
    u = np.asarray(res.history["control.moment_body"])[flying]
    np.testing.assert_allclose(u, u_ref, rtol=0, atol=4.5e-14)
    first = t[flying] < float(res.event_time[1])  # the first segment: samples at k/32 s
    changes = np.flatnonzero(np.any(np.diff(u[first], axis=0) != 0.0, axis=1)) + 1
    assert np.all(np.isclose((t[flying][first][changes] * 32) % 1.0, 0.0))  # changes only at sample instants
    assert len(changes) >= 30


def test_vmap_equals_a_loop(flown):
    """A batch of two gain/period pairs (1/32 s and 1/64 s: different numbers of intervals per member) run under
    vmap equals the same programs run one by one."""
    program, _ = flown
    kp = jnp.array([2.0, 3.0])
    period = jnp.array([1 / 32, 1 / 64])
    batch = jax.device_get(jax.vmap(lambda a, b: run_mission(_with_gains(program, a, b)))(kp, period))
    for i in range(2):
        one = jax.device_get(run_mission(_with_gains(program, kp[i], period[i])))
        np.testing.assert_allclose(batch.y_final.w[i], one.y_final.w, rtol=0, atol=1e-14)
        np.testing.assert_allclose(batch.history["control.moment_body"][i], one.history["control.moment_body"],
                                   rtol=0, atol=1e-14)
        np.testing.assert_array_equal(batch.log.steps[i], one.log.steps)
    assert not np.allclose(batch.y_final.w[0], batch.y_final.w[1])


HELD_MOMENT_TARGET = -0.1  # [N m]: the x moment after the gain change falls through it at a sample instant


def test_a_criterion_on_a_held_output_fires_at_the_sample_instant_it_jumps(spec):
    """"end" on the held x moment, ``control.moment_body[0]`` falling through -0.1 N m: between samples the moment
    is constant, so no solve sees it cross; it jumps past the target at the first sample instant (after the gain
    change at 1.1 s) where the exact law's ``u_k <= -0.1``, 1.38125 s, and the event fires there, at the instant,
    with the rates of the exact solution (measured: the instant exactly, the rates to 6.0e-15 rad/s). Without the
    check after the samples the event never fired (status 1)."""
    end = spec.events[2]
    criterion = dataclasses.replace(end.criteria[0], quantity="control.moment_body[0]", target=HELD_MOMENT_TARGET,
                                    direction="falling")
    spec = dataclasses.replace(spec, output=dataclasses.replace(spec.output, dt=0.0),
                               events=spec.events[:2] + (dataclasses.replace(end, criteria=(criterion,)),))
    res = jax.device_get(run_mission(_with_plant(build_mission(spec))))
    assert int(res.status) == 0
    t_gains = float(res.event_time[1])
    _, _, samples = zoh_reference([(0.0, t_gains, 2.0, 4.0, (0.1, -0.2, 0.3)), (t_gains, 2.0, 1.0, 4.0, (0.0, 0.1, -0.1))],
                                  1 / 32, C, np.array([0.0]))
    t_jump, w_jump = next((t, w) for t, w, u in samples if t > t_gains and u[0] <= HELD_MOMENT_TARGET)
    assert t_jump == pytest.approx(1.38125, abs=1e-12)
    print(f"event time - sample instant: {float(res.event_time[2]) - t_jump:.3g} s; rates - exact: "
          f"{np.max(np.abs(res.log.minus.w[2] - w_jump)):.3g} rad/s")
    assert float(res.event_time[2]) == pytest.approx(t_jump, abs=1e-12)
    np.testing.assert_allclose(res.log.minus.w[2], w_jump, rtol=0, atol=1.8e-14)


def test_a_vector_criterion_is_refused_with_its_components_named(spec):
    end = spec.events[2]
    criterion = dataclasses.replace(end.criteria[0], quantity="control.moment_body")
    spec = dataclasses.replace(spec, events=spec.events[:2] + (dataclasses.replace(end, criteria=(criterion,)),))
    with pytest.raises(InputError, match=r"events\[2\] \(end\)\.criteria\[0\]\.quantity: 'control\.moment_body' is "
                                         r"a vector of shape \(3,\) .* e\.g\. 'control\.moment_body\[0\]'"):
        build_mission(spec)


PERIOD = 1.00005e-3
"""The sample period of the 10^4-interval flight [s]: 1100 samples ``j T`` before the gain change at 1.1 s and 8900
samples ``1.1 + j T`` before the end at 10 s. The flight is a smooth function of T only between the periods at which
a sample instant crosses an event, where the count changes: a sample crossing the gain change adds ``T e`` to the
integrator state (a jump in the final rate), one crossing the end holds a new moment for a vanishing time (a kink).
At T = 1 ms exactly the instants 1100 T and 1.1 + 8900 T fall on the two events, so the derivative there is one-sided
and central differences straddle the jump; here the nearest such periods are 1 ms (both crossings, 5.0e-8 s below)
and 8.9 s / 8899 (6.2e-8 s above), outside the differences' steps (:data:`FD_STEPS`)."""


@pytest.fixture(scope="module")
def ten_thousand_intervals(spec):
    """d|w(10 s)|^2 / d(kp, period, c) at (2, :data:`PERIOD`, c) through 10^4 sample intervals (the gain change at
    1.1 s): reverse mode (checkpointed loop, RecursiveCheckpointAdjoint) and forward mode (ForwardMode, jacfwd), and
    the flight itself (``final_rate``, for the differences)."""
    spec = _deck_with(spec, 0, period=1e-3)  # the deck's period sets the phase loop's interval budget
    spec = dataclasses.replace(spec, output=dataclasses.replace(spec.output, dt=0.0),
                               events=spec.events[:2] + (dataclasses.replace(
                                   spec.events[2], criteria=(dataclasses.replace(spec.events[2].criteria[0],
                                                                                 target=10.0),)),),
                               solver=dataclasses.replace(spec.solver, t_max=10.5, rtol=1e-10, atol=1e-12))
    base = build_mission(spec)

    def final_rate(theta, adjoint):
        kp, period, c = theta
        program = _with_gains(_with_plant(base, c), kp, period)
        res = run_mission(program, adjoint=adjoint)
        return jnp.sum(res.y_final.w**2), res

    theta = jnp.array([2.0, PERIOD, C])
    (value, res), grad_rev = jax.jit(jax.value_and_grad(lambda th: final_rate(th, None), has_aux=True))(theta)
    jac_fwd = jax.jit(jax.jacfwd(lambda th: final_rate(th, diffrax.ForwardMode())[0]))(theta)
    return dict(final_rate=final_rate, theta=np.asarray(theta), value=float(value), res=res,
                grad_rev=np.asarray(grad_rev), jac_fwd=np.asarray(jac_fwd))


def test_reverse_mode_through_ten_thousand_intervals_matches_forward_mode(ten_thousand_intervals):
    """d|w(10 s)|^2 / d(kp, period, c) through 10^4 sample intervals (T = :data:`PERIOD`, the gain change at 1.1 s):
    reverse mode (checkpointed loop, RecursiveCheckpointAdjoint) against forward mode (ForwardMode, jacfwd).
    Required 1e-9; measured: agree to 5.3e-14 relative (the period's derivative; 3.6e-15 kp, 9.0e-14 c; at T = 1 ms
    exactly, before :data:`PERIOD`: 2.9e-13, 2e-15, 2e-14)."""
    res, grad_rev, jac_fwd = (ten_thousand_intervals[k] for k in ("res", "grad_rev", "jac_fwd"))
    assert int(res.status) == 0
    # 10^4 sample intervals: 1100 samples before the gain change at 1.1 s, 8900 after it (the clock restarted)
    assert int(res.log.minus.discrete["control"]["k"][1]) == 1100
    assert int(res.y_final.discrete["control"]["k"]) == 8900
    print(f"reverse vs forward, relative per parameter (kp, period, c): {np.abs(grad_rev / jac_fwd - 1)}")
    np.testing.assert_allclose(grad_rev, jac_fwd, rtol=1e-12, atol=0)
    assert np.all(np.abs(grad_rev) > 1e-6)


NOISE_POINTS = 17
"""Values of the flight per parameter, equispaced over ``[x - h, x + h]`` (``tests/test_gradients.py``'s
``value_noise``): x +- h, x +- h/2 and x +- h/4, the differences' own, among them."""
FD_STEPS = (0.04, 4e-8)
"""The steps h of the differences in kp [N m s/rad] and in the period [s]. kp acts on the first 1.1 s only, smoothly:
a scan of h = 0.04, 0.01, 0.0025, 6e-4 gave the smallest bound at 0.04 (noise-limited: the Richardson estimate
4.3e-10 relative, the noise floor 1.1e-9). The period's step is limited by the sample counts (:data:`PERIOD`): at
4e-8 s every value of the stencil has 1100 and 8900 samples (asserted); h = 2e-8, 1e-8, 5e-9 gave larger bounds."""
FD_MARGIN = 3.0
"""The bound on ``|g - R(h/2)|``, g the reverse-mode derivative and R the Richardson extrapolation ``(4 D(h/2) -
D(h)) / 3`` of central differences D: this times the Richardson error estimate ``|R(h) - R(h/2)|`` plus the value
noise floor ``3 delta / (h/2)`` (``tests/test_gradients.py``'s model: every value within ``delta`` of a smooth curve;
``delta`` the largest residual of a quartic least-squares fit to the :data:`NOISE_POINTS` values). The estimate
bounds R(h/2)'s truncation error whenever that error at least halves with h (it is O(h^4): it falls sixteenfold).
The factor is ``tests/test_gradients.py``'s ``NOISE_MARGIN``: the fit sees part of the noise as curve."""


def test_reverse_mode_through_ten_thousand_intervals_matches_richardson_differences(ten_thousand_intervals):
    """The reverse-mode derivatives of the fixture with respect to a gain (kp) and a period against
    Richardson-extrapolated central differences of the same flight (its primal, compiled alone: cheaper than the
    derivative programs' values), within :data:`FD_MARGIN`'s bound. Forward mode agreeing with reverse mode does not
    show that either differentiates what is flown (a ``stop_gradient`` on the sample instants passes that test)."""
    fx = ten_thousand_intervals
    theta, grad_rev = fx["theta"], fx["grad_rev"]

    @jax.jit
    def flown(th):
        value, res = fx["final_rate"](th, None)
        return value, res.status, res.log.minus.discrete["control"]["k"][1], res.y_final.discrete["control"]["k"]

    s = np.linspace(-1.0, 1.0, NOISE_POINTS)
    for i, name in ((0, "kp"), (1, "period")):
        h = FD_STEPS[i]
        points = [theta + h * si * np.eye(3)[i] for si in s]
        out = [jax.device_get(flown(jnp.asarray(th))) for th in points]
        assert {(int(st), int(k1), int(k2)) for _, st, k1, k2 in out} == {(0, 1100, 8900)}  # one smooth piece
        f = np.array([float(v) for v, *_ in out])
        delta = float(np.max(np.abs(f - np.polynomial.polynomial.Polynomial.fit(s, f, 4)(s))))
        mid = NOISE_POINTS // 2

        def central(j):  # the central difference with step (j / mid) h
            return (f[mid + j] - f[mid - j]) / (2 * h * j / mid)

        rich_h, rich_h2 = (4 * central(mid // 2) - central(mid)) / 3, (4 * central(mid // 4) - central(mid // 2)) / 3
        g = grad_rev[i]
        error = abs(g - rich_h2) / abs(g)
        bound = FD_MARGIN * (abs(rich_h - rich_h2) + 3 * delta / (h / 2)) / abs(g)
        print(f"d|w|^2/d{name}: reverse {g:.12g}, Richardson R(h) {rich_h:.12g} R(h/2) {rich_h2:.12g} (h {h:g}); "
              f"|g - R(h/2)| / |g| = {error:.3g}, bound {bound:.3g} (estimate {abs(rich_h - rich_h2) / abs(g):.3g}, "
              f"noise floor {3 * delta / (h / 2) / abs(g):.3g}, delta {delta:.3g})")
        assert error <= bound, (name, error, bound)


# --- bad input, refused before any compile --------------------------------------------------------------------


def _deck_with(spec, k, **params):
    ev = spec.events[k]
    control = ev.inputs["control"]
    inputs = {**ev.inputs, "control": dataclasses.replace(control, params={**control.params, **params})}
    events = list(spec.events)
    events[k] = dataclasses.replace(ev, inputs=inputs)
    return dataclasses.replace(spec, events=tuple(events))


@pytest.mark.parametrize("period", [0.0, -0.02])
def test_non_positive_period_refused(spec, period):
    with pytest.raises(InputError, match=r"events\[0\] \(start\)\.control\.period: must be > 0"):
        build_mission(_deck_with(spec, 0, period=period))


def test_later_period_checked_too(spec):
    with pytest.raises(InputError, match=r"events\[1\] \(gains\)\.control\.period: must be > 0"):
        build_mission(_deck_with(spec, 1, period=-1.0))


def test_discrete_state_of_the_wrong_shape_refused(spec):
    with pytest.raises(InputError, match=r"events\[0\] \(start\)\.control\.x0: expected shape \(3,\)"):
        build_mission(_deck_with(spec, 0, x0=[0.0, 0.0]))


def test_sampled_model_selected_after_the_first_event_refused(spec):
    from flightsim_jax.mission.spec import SlotInput

    events = list(spec.events)
    events[0] = dataclasses.replace(events[0], inputs={"earth": events[0].inputs["earth"]})
    events[1] = dataclasses.replace(events[1], inputs={"control": SlotInput("pi_rate_discrete", {"period": 0.02})})
    with pytest.raises(InputError, match=r"events\[1\] \(gains\)\.control\.model: the control model cannot change"):
        build_mission(dataclasses.replace(spec, events=tuple(events)))


def test_too_many_sample_intervals_refused(spec):
    with pytest.raises(InputError, match=r"solver\.t_max: .* sample intervals"):
        build_mission(_deck_with(spec, 0, period=1e-7))

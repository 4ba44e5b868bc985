"""The IMU (issue 10): a static gyro's Allan deviation shows the configured angle random walk and bias instability;
an error-free IMU in a flight (64 Hz, beside the 32 Hz PI rate loop of ``test_sampled``: two rates at once)
measures the true increments; the noise realisation follows the trajectory's key; bad input is refused."""

import dataclasses
from typing import final

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax import InputError
from flightsim_jax.executive.trajectory import run_mission
from flightsim_jax.gnc._base import Navigation
from flightsim_jax.gnc.imu import IMU
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.mission.spec import SlotInput
from flightsim_jax.vehicle._base import AbstractAerodynamics, ForcesMoments
from test_sampled import C, DECK, _segments, _with_plant, zoh_reference

# --- Allan deviation of a static gyro -------------------------------------------------------------------------

RATE = 100.0  # [Hz]
ARW = 1.0e-5  # [rad/sqrt(s)]
SIGMA_GM = 5.0e-5  # bias instability, Gauss-Markov standard deviation [rad/s]
TAU_GM = 1.0  # correlation time [s]


def allan_deviation(increments, period, m):
    """Overlapping Allan deviation of a rate sensor from its increments (IEEE Std 952-1997, annex C) at the
    cluster sizes ``m`` (averaging times ``m period``) [same units as increments / period]."""
    theta = np.concatenate([[0.0], np.cumsum(increments)])
    out = []
    for mm in m:
        tau = mm * period
        d = theta[2 * mm:] - 2.0 * theta[mm:-mm] + theta[:-2 * mm]
        out.append(np.sqrt(np.mean(d**2) / (2.0 * tau**2)))
    return np.array(out)


def allan_model(tau, arw, sigma, tc):
    """Allan deviation of white rate noise (density ``arw``) plus a first-order Gauss-Markov rate (``sigma``,
    ``tc``): ``arw^2 / tau + sigma^2 tc^2 / tau^2 (2 tau / tc - 3 + 4 e^{-tau/tc} - e^{-2 tau/tc})``."""
    x = tau / tc
    return np.sqrt(arw**2 / tau + sigma**2 * tc**2 / tau**2 * (2 * x - 3 + 4 * np.exp(-x) - np.exp(-2 * x)))


SPAN = 100_000  # samples (1000 s): over 6 keys x 3 axes the bias-instability fit below scatters by 1.5-6 %


@pytest.fixture(scope="module")
def static_gyro():
    """A static IMU at 100 Hz for 1000 s, each sample keyed ``fold_in(key, k)`` as the executive keys it."""
    imu = IMU(period=1 / RATE, gyro_arw=ARW, gyro_bias_instability=SIGMA_GM, gyro_bias_tau=TAU_GM)
    z = jnp.zeros(3)
    truth = Navigation(0.0, z, z, z, jnp.array([1.0, 0, 0, 0]), z, 1.0, 0.0, 0.0, 0.0, jnp.array([1.0, 0, 0, 0]), z,
                       0.0, {"body_rate": z, "specific_force_body": z})
    key = jax.random.PRNGKey(7)

    def step(d, k):
        d = imu.update(d, k, k / RATE, truth, key=jax.random.fold_in(key, k))
        return d, d["dtheta"]

    _, dtheta = jax.jit(lambda: jax.lax.scan(step, imu.init_discrete(), jnp.arange(SPAN, dtype=jnp.uint32)))()
    return np.asarray(dtheta)


def test_allan_deviation_shows_the_angle_random_walk(static_gyro):
    """At 0.01 and 0.02 s the white noise dominates (the Gauss-Markov part is under 0.3 % of the Allan
    variance there): ``sigma_A(tau) sqrt(tau) = ARW``. Measured (this key): within 0.9 % on every axis (over 6
    other keys at most 0.9 %)."""
    for axis in range(3):
        adev = allan_deviation(static_gyro[:, axis], 1 / RATE, [1, 2])
        arw = adev * np.sqrt(np.array([0.01, 0.02]))
        assert np.all(np.abs(arw / ARW - 1.0) < 0.03), (axis, arw / ARW)


def test_allan_deviation_shows_the_bias_instability(static_gyro):
    """At 1, 2 and 4 s (one to four correlation times: the Gauss-Markov hump, 19x the white part of the Allan
    variance at 2 s) the bias-instability sigma fitted to the measured Allan variance (least squares on the
    Gauss-Markov model, the white part at the configured ARW removed) is the configured one within 10 % (the
    issue's figure; the fit's own scatter over keys reaches 6 %). Measured (this key): +0.08 %, -1.3 %, +6.3 % on
    the three axes."""
    taus = np.array([1.0, 2.0, 4.0])
    unit = allan_model(taus, 0.0, 1.0, TAU_GM)  # the Gauss-Markov Allan deviation per unit sigma
    for axis in range(3):
        adev = allan_deviation(static_gyro[:, axis], 1 / RATE, (taus * RATE).astype(int))
        var = adev**2 - ARW**2 / taus
        sigma = np.sqrt(np.sum(var * unit**2) / np.sum(unit**4))
        assert abs(sigma / SIGMA_GM - 1.0) < 0.1, (axis, sigma / SIGMA_GM)


# --- an error-free IMU in flight ------------------------------------------------------------------------------

F_BODY = np.array([3.0, -1.0, 2.0])  # [N]: a constant body-axes force on the unit mass


@final
class _Plant(AbstractAerodynamics):
    c: jnp.ndarray

    def __call__(self, air, cg=None):
        return ForcesMoments(jnp.asarray(F_BODY), -self.c * air.w_air_body)


@pytest.fixture(scope="module")
def flown():
    spec = load_deck(DECK)
    ev = list(spec.events)
    ev[0] = dataclasses.replace(ev[0], inputs={**ev[0].inputs, "sensors": SlotInput("imu", {"period": 1 / 64})})
    spec = dataclasses.replace(spec, events=tuple(ev), output=dataclasses.replace(
        spec.output, quantities=("body_rates", "discrete.sensors.dtheta", "discrete.sensors.dv")))
    program = build_mission(spec)
    assert program.layout.sampled_slots == ("sensors", "control")
    program = _with_plant(program)
    rep = dataclasses.replace
    program = rep(program, models=rep(program.models, aerodynamics=_Plant(jnp.asarray(C))),
                  table=rep(program.table, aerodynamics=_Plant(program.table.aerodynamics.c)),
                  mask=rep(program.mask, aerodynamics=_Plant(program.mask.aerodynamics.c)),
                  from_event=rep(program.from_event, aerodynamics=_Plant(program.from_event.aerodynamics.c)))
    return program, jax.device_get(run_mission(program))


def _true_angle_increments(res, times):
    """The exact integral of the body rate over each 1/64 s IMU interval ending at or before ``times``."""
    samples = zoh_reference(_segments(res), 1 / 32, C, np.array([0.0]))[2]
    ts = np.array([s[0] for s in samples])

    def integral(a, b):  # piecewise over the control's held intervals
        cuts = np.concatenate([[a], ts[(ts > a) & (ts < b)], [b]])
        total = np.zeros(3)
        for lo, hi in zip(cuts[:-1], cuts[1:]):
            i = np.searchsorted(ts, lo, side="right") - 1
            _, w_s, u = samples[i]
            wl = u / C + (w_s - u / C) * np.exp(-C * (lo - ts[i]))
            total += u / C * (hi - lo) + (wl - u / C) * (1.0 - np.exp(-C * (hi - lo))) / C
        return total

    j = np.floor(np.asarray(times) * 64 + 1e-9)
    return np.array([integral((jj - 1) / 64, jj / 64) if jj > 0 else np.zeros(3) for jj in j]), j


def test_error_free_imu_measures_the_true_increments(flown):
    """Delta-angles equal the exact integral of the body rate over each IMU interval (through the event at 1.1 s,
    which restarts the control's clock and not the IMU's), delta-velocities the constant specific force times the
    period. Measured: 6.9e-16 rad and 4.4e-16 m/s at most (rtol 1e-12; about one Tsit5 step per interval)."""
    program, res = flown
    assert int(res.status) == 0
    t = np.asarray(program.grid)
    flying = t < float(res.t_final)  # the end event at 2 s ends the flight before the IMU's sample there
    ref, j = _true_angle_increments(res, t[flying])
    dtheta = np.asarray(res.history["discrete.sensors.dtheta"])[flying]
    dv = np.asarray(res.history["discrete.sensors.dv"])[flying]
    print(f"delta-angles: {np.max(np.abs(dtheta - ref)):.3g} rad; delta-velocities: "
          f"{np.max(np.abs(dv[j > 0] - F_BODY / 64)):.3g} m/s")
    np.testing.assert_allclose(dtheta, ref, rtol=0, atol=2.1e-15)
    np.testing.assert_allclose(dv[j > 0], np.broadcast_to(F_BODY / 64, dv[j > 0].shape), rtol=0, atol=1.4e-15)
    assert np.max(np.abs(ref)) > 1e-3  # the body turns: the check is not of zeros


def test_noise_follows_the_trajectory_key(flown):
    """With white gyro noise the increments are a function of the Program's key: the same key repeats them
    exactly, another key draws another realisation."""
    program, _ = flown
    noisy = dataclasses.replace(program, models=dataclasses.replace(
        program.models, sensors=dataclasses.replace(program.models.sensors, gyro_arw=jnp.full(3, 1e-3))))
    runs = [jax.device_get(run_mission(dataclasses.replace(noisy, key=jax.random.PRNGKey(s)))) for s in (1, 1, 2)]
    a, b, c = (np.asarray(r.history["discrete.sensors.dtheta"]) for r in runs)
    np.testing.assert_array_equal(a, b)
    assert np.nanmax(np.abs(a - c)) > 1e-5


@pytest.mark.parametrize("field, value, message", [
    ("period", 0.0, r"sensors\.period: must be > 0"),
    ("gyro_arw", [-1e-4, 0.0, 0.0], r"sensors\.gyro_arw: must be >= 0"),
    ("gyro_bias_tau", [0.0, 1.0, 1.0], r"sensors\.gyro_bias_tau: must be > 0"),
    ("accel_misalignment", [0.0, 0.0, 0.0], r"sensors\.accel_misalignment: expected shape \(3, 3\)"),
])
def test_bad_imu_input_refused(field, value, message):
    spec = load_deck(DECK)
    ev = list(spec.events)
    ev[0] = dataclasses.replace(ev[0], inputs={**ev[0].inputs, "sensors": SlotInput("imu", {field: value})})
    with pytest.raises(InputError, match=r"events\[0\] \(start\)\." + message):
        build_mission(dataclasses.replace(spec, events=tuple(ev)))

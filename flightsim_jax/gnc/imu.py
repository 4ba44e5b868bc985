"""Inertial measurement unit: a sampled-data sensors model (DESIGN 8) producing delta-angles and delta-velocities.

At each sample ``t_k = t_ref + k T`` the IMU reads the true increments over ``(t_{k-1}, t_k]`` — differences of the
state's integrals of the body rate (``extras["body_rate"]`` [rad]) and of the non-gravitational specific force in
body axes (``extras["specific_force_body"]`` [m/s]), which input processing adds to the state when an IMU is
selected — and returns, per triad (gyros ``g``, accelerometers ``a``), with the mean true rate ``x = Δ/T``:

``measured rate = clip((I + diag(scale) + misalignment) x + bias + b_GM, ±range)``,
``Δ_measured = quantise(T · measured rate + N √T n)``,

where ``N`` is the white-noise density (angle random walk [rad/√s], velocity random walk [(m/s)/√s]) and ``n``
unit normal; ``b_GM`` is the bias instability, a first-order Gauss–Markov process of standard deviation
``sigma`` and correlation time ``tau``, exactly discretised: ``b_{k+1} = φ b_k + sigma √(1 - φ²) n``,
``φ = exp(-T / tau)``; ``quantise`` rounds to the quantum and carries the remainder to the next sample (a zero
quantum: none). Noise comes from the sample's own key (the executive's ``fold_in`` of the trajectory key, the
slot and ``k``). References: IEEE Std 952-1997 (gyro error model, Allan variance); Titterton & Weston,
*Strapdown Inertial Navigation Technology*, 2nd ed., ch. 4 and 8; Savage, *Strapdown Analytics*, ch. 7.

Sample 0 at the trajectory's start has no earlier sample: its true increment is zero (the IMU at rest before
``t_ref``). After an event that sets the IMU's parameters (the sample count restarts at the event), the first
increment spans the time since the last sample; its errors are scaled with ``T`` all the same.

The sensors slot's output is the navigation state; this model measures and does not navigate: it passes the true
state through (:class:`~flightsim_jax.gnc.navigation.StrapdownIMU` measures the same way and navigates). The
increments are outputs: ``discrete.sensors.dtheta`` [rad] and ``discrete.sensors.dv`` [m/s], body axes, held
between samples.
"""

from typing import ClassVar, final

import equinox as eqx
import jax
import jax.numpy as jnp

from .._checks import check_finite, check_positive, check_scalars, check_shape
from ._base import AbstractSampled, AbstractSensors


def _vec(default=0.0):
    return eqx.field(converter=lambda x: jnp.broadcast_to(jnp.asarray(x, dtype=float), (3,)) + 0.0,
                     default_factory=lambda: jnp.full(3, default))


def _scalar(default):
    return eqx.field(converter=lambda x: jnp.asarray(x, dtype=float), default_factory=lambda: jnp.asarray(default))


def _matrix():
    return eqx.field(converter=lambda x: jnp.asarray(x, dtype=float), default_factory=lambda: jnp.zeros((3, 3)))


def triad_measurement(delta_true, period, scale, misalignment, bias, bias_gm, white, quantum, limit, residual, noise):
    """One triad's measured increment and the quantisation remainder carried forward (see the module docstring).

    ``delta_true`` (3,) true increment over the period [rad or m/s]; ``noise`` (3,) unit normal draws. Returns
    ``(measured increment (3,), remainder (3,))``."""
    rate = (jnp.eye(3) + jnp.diag(scale) + misalignment) @ (delta_true / period) + bias + bias_gm
    rate = jnp.clip(rate, -limit, limit)
    total = period * rate + white * jnp.sqrt(period) * noise + residual
    safe = jnp.where(quantum > 0, quantum, 1.0)
    out = jnp.where(quantum > 0, safe * jnp.round(total / safe), total)
    return out, total - out


def gauss_markov_step(b, period, sigma, tau, noise):
    """Exact discretisation of ``db/dt = -b / tau + w`` with stationary standard deviation ``sigma``."""
    phi = jnp.exp(-period / tau)
    return phi * b + sigma * jnp.sqrt(1.0 - phi**2) * noise


class AbstractInertialSensors(eqx.Module):
    """The fields of a strapdown IMU (its sample period and error model) and their checks, shared by the models that
    measure with one (:class:`IMU`; :class:`~flightsim_jax.gnc.navigation.StrapdownIMU`, which also navigates):
    one set of deck keys, defaults and checks.

    Per-axis fields are (3,) (a scalar is broadcast); misalignments are (3, 3) small-angle matrices (zero
    diagonal by convention). Defaults: an ideal IMU (no errors, no quantisation, ranges 1e3 rad/s and 1e4 m/s²).
    """

    period: jnp.ndarray = _scalar(0.01)  # [s]
    t_ref: jnp.ndarray = _scalar(0.0)  # [s] (the selecting event's, set by the executive)
    gyro_bias: jnp.ndarray = _vec()  # [rad/s]
    gyro_scale: jnp.ndarray = _vec()  # scale-factor error [-]
    gyro_misalignment: jnp.ndarray = _matrix()  # [rad]
    gyro_arw: jnp.ndarray = _vec()  # angle random walk [rad/sqrt(s)]
    gyro_bias_instability: jnp.ndarray = _vec()  # Gauss-Markov standard deviation [rad/s]
    gyro_bias_tau: jnp.ndarray = _vec(100.0)  # Gauss-Markov correlation time [s]
    gyro_quantum: jnp.ndarray = _vec()  # delta-angle quantum [rad] (0: none)
    gyro_range: jnp.ndarray = _vec(1.0e3)  # saturation [rad/s]
    accel_bias: jnp.ndarray = _vec()  # [m/s^2]
    accel_scale: jnp.ndarray = _vec()  # [-]
    accel_misalignment: jnp.ndarray = _matrix()  # [rad]
    accel_vrw: jnp.ndarray = _vec()  # velocity random walk [(m/s)/sqrt(s)]
    accel_bias_instability: jnp.ndarray = _vec()  # [m/s^2]
    accel_bias_tau: jnp.ndarray = _vec(100.0)  # [s]
    accel_quantum: jnp.ndarray = _vec()  # delta-velocity quantum [m/s] (0: none)
    accel_range: jnp.ndarray = _vec(1.0e4)  # saturation [m/s^2]

    def __check_init__(self):
        name = type(self).__name__  # the concrete model's, which input processing maps to the deck field
        check_scalars(self, "period", "t_ref")
        check_positive(f"{name}.period", self.period)
        for field in ("gyro_misalignment", "accel_misalignment"):
            check_shape(f"{name}.{field}", getattr(self, field), (3, 3))
        for field in ("gyro_arw", "gyro_bias_instability", "gyro_quantum", "accel_vrw", "accel_bias_instability",
                      "accel_quantum"):
            check_positive(f"{name}.{field}", getattr(self, field), allow_zero=True)
        for field in ("gyro_bias_tau", "gyro_range", "accel_bias_tau", "accel_range"):
            check_positive(f"{name}.{field}", getattr(self, field))
        for field in ("t_ref", "gyro_bias", "gyro_scale", "accel_bias", "accel_scale"):
            check_finite(f"{name}.{field}", getattr(self, field))


@final
class IMU(AbstractInertialSensors, AbstractSampled, AbstractSensors):
    """Strapdown IMU (three gyros, three accelerometers along the body axes), sampled every ``period``.

    Fields: :class:`AbstractInertialSensors`.
    """

    integrated_outputs: ClassVar[tuple] = ("body_rate", "specific_force_body")

    def init_discrete(self):
        z = jnp.zeros(3)
        return {"dtheta": z, "dv": z, "theta_prev": z, "v_prev": z, "gyro_gm": z, "accel_gm": z,
                "gyro_rem": z, "accel_rem": z}

    def update(self, d, k, t, truth, earth=None, *, key):
        n = jax.random.normal(key, (4, 3))
        theta, vel = truth.integrals["body_rate"], truth.integrals["specific_force_body"]
        T = self.period
        dtheta, gyro_rem = triad_measurement(theta - d["theta_prev"], T, self.gyro_scale, self.gyro_misalignment,
                                             self.gyro_bias, d["gyro_gm"], self.gyro_arw, self.gyro_quantum,
                                             self.gyro_range, d["gyro_rem"], n[0])
        dv, accel_rem = triad_measurement(vel - d["v_prev"], T, self.accel_scale, self.accel_misalignment,
                                          self.accel_bias, d["accel_gm"], self.accel_vrw, self.accel_quantum,
                                          self.accel_range, d["accel_rem"], n[1])
        return {"dtheta": dtheta, "dv": dv, "theta_prev": theta, "v_prev": vel,
                "gyro_gm": gauss_markov_step(d["gyro_gm"], T, self.gyro_bias_instability, self.gyro_bias_tau, n[2]),
                "accel_gm": gauss_markov_step(d["accel_gm"], T, self.accel_bias_instability, self.accel_bias_tau,
                                              n[3]),
                "gyro_rem": gyro_rem, "accel_rem": accel_rem}

    def output(self, d, truth, earth=None):
        return truth

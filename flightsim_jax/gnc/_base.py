"""Abstract interfaces and typed messages of the sensors, guidance and control slots."""

import abc

import equinox as eqx
import jax.numpy as jnp

from .._math.quaternion import quat_conjugate, quat_multiply, rotation_angle, safe_norm


class Navigation(eqx.Module):
    """Vehicle state as known to the flight software (the truth, for ideal sensors)."""

    t: jnp.ndarray  # [s]
    r_eci: jnp.ndarray  # [m], (3,)
    v_eci: jnp.ndarray  # inertial velocity [m/s], ECI, (3,)
    v_rel_eci: jnp.ndarray  # Earth-relative velocity [m/s], ECI components, (3,)
    q_eci_body: jnp.ndarray  # attitude (state), (4,)
    w_body: jnp.ndarray  # body rate w.r.t. ECI [rad/s], body axes, (3,)
    mass: jnp.ndarray  # [kg]
    latitude: jnp.ndarray  # geodetic [rad]
    longitude: jnp.ndarray  # [rad]
    altitude: jnp.ndarray  # geodetic [m]
    q_eci_ned: jnp.ndarray  # local NED orientation in ECI, (4,)
    gravity_eci: jnp.ndarray  # gravitational acceleration [m/s^2], ECI, (3,)
    mu: jnp.ndarray  # gravitational parameter [m^3/s^2]
    integrals: dict = eqx.field(default_factory=dict)  # the state's integrated outputs (State.extras), name ->
    # value: an IMU's true increments are differences of "body_rate" [rad] and "specific_force_body" [m/s]


class GuidanceCommand(eqx.Module):
    """Steering and engine commands."""

    q_eci_body: jnp.ndarray  # commanded attitude, (4,)
    throttle: jnp.ndarray  # commanded throttle [-]
    v_go: jnp.ndarray  # velocity to be gained [m/s], ECI, (3,); zero where not applicable
    v_go_magnitude: jnp.ndarray  # |v_go| [m/s]
    # guidance internals (zero for models that do not compute them)
    t_go: jnp.ndarray = eqx.field(default_factory=lambda: jnp.zeros(()))  # time to go to cut-off [s]
    v_go_axial: jnp.ndarray = eqx.field(default_factory=lambda: jnp.zeros(()))  # v_go . thrust axis [m/s]
    pitch: jnp.ndarray = eqx.field(default_factory=lambda: jnp.zeros(()))  # thrust elevation, local NED [rad]
    yaw: jnp.ndarray = eqx.field(default_factory=lambda: jnp.zeros(()))  # thrust heading from north [rad]
    converged: jnp.ndarray = eqx.field(default_factory=lambda: jnp.zeros(()))  # 1: iteration converged [-]


class ControlOut(eqx.Module):
    """Actuator outputs."""

    q_eci_body: jnp.ndarray  # attitude commanded to the rotational model (3DOF follows it), (4,)
    throttle: jnp.ndarray  # engine throttle [-]
    moment_body: jnp.ndarray  # control moment [N m], body axes, (3,)
    gimbal: jnp.ndarray = eqx.field(default_factory=lambda: jnp.zeros(2))  # nozzle deflections (pitch, yaw) [rad]
    # (the TVC actuators' positions, read by a gimballed engine; zero without TVC)


class NavigationError(eqx.Module):
    """Navigated minus true state (the output segment ``navigation_error``; zero for ideal sensors)."""

    position: jnp.ndarray  # r_nav - r_true [m], ECI, (3,)
    velocity: jnp.ndarray  # v_nav - v_true [m/s], ECI, (3,)
    attitude: jnp.ndarray  # 2 vec(q_true* q_nav) [rad], body axes, (3,): the small rotation from the true to the
    # navigated body axes (sign of the scalar part taken >= 0)
    position_norm: jnp.ndarray  # |position| [m]
    velocity_norm: jnp.ndarray  # |velocity| [m/s]
    attitude_angle: jnp.ndarray  # angle of the rotation from the true to the navigated attitude [rad], in [0, pi]


def navigation_error(nav: Navigation, r_true, v_true, q_true) -> NavigationError:
    """:class:`NavigationError` of the navigated state ``nav`` against the true ECI position ``r_true`` [m],
    velocity ``v_true`` [m/s] and acting attitude ``q_true`` (q_eci_body). Reference: Titterton & Weston,
    *Strapdown Inertial Navigation Technology*, 2nd ed., section 12.2 (attitude error as a small rotation)."""
    dr, dv = nav.r_eci - r_true, nav.v_eci - v_true
    dq = quat_multiply(quat_conjugate(q_true), nav.q_eci_body)
    dq = jnp.where(dq[0] < 0, -dq, dq)
    vec = dq[1:]
    return NavigationError(dr, dv, 2.0 * vec, safe_norm(dr), safe_norm(dv), rotation_angle(q_true, nav.q_eci_body))


class AbstractSensors(eqx.Module):
    @abc.abstractmethod
    def __call__(self, truth: Navigation, earth=None) -> Navigation:
        """Measured / navigated state from the true state; ``earth``: the Earth model (shape and rotation, which
        the flight software knows), for the geodetic quantities of a navigated position."""


class AbstractGuidance(eqx.Module):
    @abc.abstractmethod
    def __call__(self, nav: Navigation) -> GuidanceCommand:
        """Steering and engine commands from the navigated state."""


class AbstractControl(eqx.Module):
    @abc.abstractmethod
    def __call__(self, cmd: GuidanceCommand, nav: Navigation) -> ControlOut:
        """Actuator outputs from the commands."""


class AbstractSampled(eqx.Module):
    """A discrete-time (sampled-data) model of the sensors, guidance or control slot (DESIGN 8).

    It runs at the sample instants ``t_k = t_ref + k period`` [s], ``k = 0, 1, ...``: exact times, not events.
    Its discrete state (a pytree of float arrays, :meth:`init_discrete`) is carried in
    ``State.discrete[slot]`` and changes only at the sample instants (:meth:`update`); between samples the
    slot's output is :meth:`output` of the discrete state: held (zero-order hold). ``t_ref`` takes the time of
    the event that sets the model's parameters (the executive restarts the sample count there).

    A concrete sampled model subclasses this and its slot's interface (e.g. ``AbstractControl``); the slot's
    ``__call__`` is this class's: the output held from the initial discrete state (outside the executive).
    """

    period: eqx.AbstractVar[jnp.ndarray]  # sample period T [s], > 0
    t_ref: eqx.AbstractVar[jnp.ndarray]  # time of sample k = 0 [s]

    @abc.abstractmethod
    def init_discrete(self):
        """The discrete state before the first sample (a pytree of float arrays; its shapes are fixed)."""

    @abc.abstractmethod
    def update(self, discrete, k, t, *inputs, key):
        """The discrete state after sample ``k`` at ``t_k`` [s], from the state before it and the slot's inputs at
        ``t_k`` (sensors: the truth; guidance: the navigation; control: the command and the navigation).
        ``key``: a PRNG key of this sample alone (``fold_in`` of the trajectory's key, the slot and ``k``)."""

    @abc.abstractmethod
    def output(self, discrete, *inputs):
        """The slot's output between samples from the held discrete state (and the slot's inputs, for outputs
        that pass through)."""

    def __call__(self, *inputs):
        return self.output(self.init_discrete(), *inputs)


def is_sampled(model) -> bool:
    """True for a sampled-data model (:class:`AbstractSampled`)."""
    return isinstance(model, AbstractSampled)


def is_sampled_class(cls) -> bool:
    """True for a sampled-data model class (input processing decides on classes, before building models)."""
    return isinstance(cls, type) and issubclass(cls, AbstractSampled)

"""Thrust-vector-control actuators: a first-order lag with a rate limit and a position limit.

The actuator is a position servo whose rate saturates (the usual TVC servo model: Greensite, *Analysis and Design
of Space Vehicle Flight Control Systems*, 1970, section 6.2; Blakelock, *Automatic Control of Aircraft and
Missiles*, 2nd ed., section 11.4)::

    d delta / dt = clip(lag (delta_c - delta), -rate_limit, rate_limit),   delta_c clipped to the position limits

per axis. The defaults come from JSBSim's J246 launch-vehicle example (``aircraft/J246``: lag 60 1/s, rate limit
0.085 rad/s, position limits +-0.17 rad). JSBSim's ``<actuator>`` applies its lag, rate limit and clip one after
the other, as separate filter stages; here the rate limit acts on the lag's own rate (one state per axis), so the
two agree while the rate limit is not reached and differ in how a saturated actuator catches up.

Why the actuator is not a continuous state integrated with the body: its input, the digital autopilot's command,
is held constant between samples (zero-order hold). For a constant command the equation above has the closed form
:func:`rate_limited_lag` (a constant-rate ramp until ``|delta_c - delta| = rate_limit / lag``, then the exponential
approach), so the sampled autopilot carries the actuator position only at its sample instants, and the vector field
evaluates the exact position at any time between them. The position and rate limits then hold exactly (no
integration error, no solver steps across the saturation kinks to resolve), and the state pytree and the executive
stay as they are. An actuator driven by a command that varies between samples would need a continuous state.
"""

import jax.numpy as jnp

LAG = 60.0  # J246 actuator lag [1/s]
RATE_LIMIT = 0.085  # J246 actuator rate limit [rad/s]
POSITION_LIMIT = 0.17  # J246 actuator position limit [rad] (symmetric)


def rate_limited_lag(delta0, delta_cmd, dt, lag, rate_limit):
    """Actuator position ``dt`` [s] (>= 0) after it stood at ``delta0`` [rad] with the command ``delta_cmd`` [rad]
    held since then: the exact solution of ``d delta/dt = clip(lag (delta_cmd - delta), -rate_limit, rate_limit)``
    (``lag`` [1/s] > 0, ``rate_limit`` [rad/s] > 0), elementwise.

    With ``e0 = delta_cmd - delta0`` and ``e* = rate_limit / lag``: the actuator ramps at ``rate_limit`` toward the
    command for ``t_s = max(|e0| - e*, 0) / rate_limit``, then the error decays as ``e(t) = clip(e0, -e*, e*)
    exp(-lag (t - t_s))``. The position never passes the command, so it stays between ``delta0`` and
    ``delta_cmd``."""
    dt = jnp.maximum(dt, 0.0)
    e0 = delta_cmd - delta0
    threshold = rate_limit / lag
    t_sat = jnp.maximum(jnp.abs(e0) - threshold, 0.0) / rate_limit
    ramp = delta0 + jnp.sign(e0) * rate_limit * jnp.minimum(dt, t_sat)
    decay = delta_cmd - jnp.clip(e0, -threshold, threshold) * jnp.exp(-lag * jnp.maximum(dt - t_sat, 0.0))
    return jnp.where(dt <= t_sat, ramp, decay)

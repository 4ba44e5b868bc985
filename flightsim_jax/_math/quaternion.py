"""Quaternion and rotation kernels.

Convention: Hamilton quaternions, scalar first, ``q = [q0, q1, q2, q3]``. ``q_a_b`` is the orientation of
frame *b* relative to frame *a*: it maps *b* components to *a* components, ``v_a = q_a_b ⊗ v_b ⊗ q_a_b*``,
and orientations compose as ``q_a_c = q_a_b ⊗ q_b_c``. The matching direction cosine matrix is
``C_a_b = dcm(q_a_b)`` with ``v_a = C_a_b @ v_b``. Reference: J. Diebel, "Representing Attitude: Euler
Angles, Unit Quaternions, and Rotation Vectors" (2006); Stevens, Lewis & Johnson, *Aircraft Control and
Simulation*, 3rd ed., §1.8.
"""

import jax.numpy as jnp


def quat_multiply(p, q):
    """Hamilton product ``p ⊗ q`` of two (..., 4) quaternions."""
    p0, p1, p2, p3 = jnp.moveaxis(p, -1, 0)
    q0, q1, q2, q3 = jnp.moveaxis(q, -1, 0)
    return jnp.stack(
        [
            p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
            p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
            p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
            p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
        ],
        axis=-1,
    )


def quat_conjugate(q):
    """Conjugate (the inverse, for a unit quaternion): ``q_b_a`` from ``q_a_b``."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0])


def rotation_angle(q_a_b, q_a_c):
    """Angle [rad], in [0, pi], of the rotation from frame *b* to frame *c*, both given relative to *a* ((..., 4)
    unit quaternions): ``2 atan2(|v|, |s|)`` of ``q_b_c = q_a_b* ⊗ q_a_c = (s, v)``, the shorter way round."""
    dq = quat_multiply(quat_conjugate(q_a_b), q_a_c)
    return 2.0 * jnp.arctan2(safe_norm(dq[..., 1:]), jnp.abs(dq[..., 0]))


def quat_normalize(q):
    """``q / |q|``."""
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def quat_about_axis(axis: int, angle):
    """Orientation quaternion of a frame rotated by ``angle`` [rad] about its own axis 0=x, 1=y, 2=z."""
    half = 0.5 * angle
    c, s = jnp.cos(half), jnp.sin(half)
    z = jnp.zeros_like(c)
    vec = [z, z, z]
    vec[axis] = s
    return jnp.stack([c, *vec], axis=-1)


def dcm_from_quat(q_a_b):
    """Direction cosine matrix ``C_a_b`` (3x3, ``v_a = C_a_b @ v_b``) of a unit quaternion ``q_a_b``."""
    q0, q1, q2, q3 = q_a_b[..., 0], q_a_b[..., 1], q_a_b[..., 2], q_a_b[..., 3]
    return jnp.stack(
        [
            jnp.stack([q0**2 + q1**2 - q2**2 - q3**2, 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)], -1),
            jnp.stack([2 * (q1 * q2 + q0 * q3), q0**2 - q1**2 + q2**2 - q3**2, 2 * (q2 * q3 - q0 * q1)], -1),
            jnp.stack([2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), q0**2 - q1**2 - q2**2 + q3**2], -1),
        ],
        -2,
    )


def rotate(q_a_b, v_b):
    """Components in frame *a* of the vector whose components in frame *b* are ``v_b``."""
    return dcm_from_quat(q_a_b) @ v_b


def rotate_inverse(q_a_b, v_a):
    """Components in frame *b* of the vector whose components in frame *a* are ``v_a``."""
    return dcm_from_quat(q_a_b).T @ v_a


def quat_derivative(q_a_b, w_b):
    """``dq_a_b/dt = ½ q_a_b ⊗ [0, w_b]`` for the angular rate ``w_b`` [rad/s] of *b* w.r.t. *a*, in *b* axes."""
    return 0.5 * quat_multiply(q_a_b, jnp.concatenate([jnp.zeros(1), w_b]))


def quat_from_euler321(roll, pitch, yaw):
    """Orientation ``q_n_b`` of body *b* relative to reference *n* from 3-2-1 Euler angles [rad]
    (yaw about z, then pitch about the new y, then roll about the new x)."""
    return quat_multiply(
        quat_multiply(quat_about_axis(2, yaw), quat_about_axis(1, pitch)), quat_about_axis(0, roll)
    )


def euler321_from_quat(q_n_b):
    """3-2-1 Euler angles ``(roll, pitch, yaw)`` [rad] of ``q_n_b``; pitch clipped to ±90° at gimbal lock."""
    q0, q1, q2, q3 = q_n_b[..., 0], q_n_b[..., 1], q_n_b[..., 2], q_n_b[..., 3]
    roll = jnp.arctan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1**2 + q2**2))
    pitch = jnp.arcsin(jnp.clip(2 * (q0 * q2 - q3 * q1), -1.0, 1.0))
    yaw = jnp.arctan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2**2 + q3**2))
    return roll, pitch, yaw


def quat_from_dcm(C_a_b):
    """Unit quaternion ``q_a_b`` of a rotation matrix (Shepperd's method; scalar part made >= 0).

    Branching on the largest diagonal term keeps it accurate for every rotation; meant for
    initialisation and output, not inside differentiated dynamics.
    """
    C = jnp.asarray(C_a_b)
    tr = jnp.trace(C)
    cands = jnp.stack(
        [
            jnp.array([1 + tr, C[2, 1] - C[1, 2], C[0, 2] - C[2, 0], C[1, 0] - C[0, 1]]),
            jnp.array([C[2, 1] - C[1, 2], 1 + 2 * C[0, 0] - tr, C[0, 1] + C[1, 0], C[0, 2] + C[2, 0]]),
            jnp.array([C[0, 2] - C[2, 0], C[0, 1] + C[1, 0], 1 + 2 * C[1, 1] - tr, C[1, 2] + C[2, 1]]),
            jnp.array([C[1, 0] - C[0, 1], C[0, 2] + C[2, 0], C[1, 2] + C[2, 1], 1 + 2 * C[2, 2] - tr]),
        ]
    )
    k = jnp.argmax(jnp.array([tr, C[0, 0], C[1, 1], C[2, 2]]))
    q = cands[k]
    q = q / jnp.linalg.norm(q)
    return jnp.where(q[0] < 0, -q, q)


def safe_norm(v, eps: float = 1e-300):
    """``|v|`` whose gradient is finite (zero) at ``v = 0`` (DESIGN 5: no NaN behind a ``where``)."""
    sq = jnp.sum(v * v, axis=-1)
    safe = jnp.where(sq > eps, sq, 1.0)
    return jnp.where(sq > eps, jnp.sqrt(safe), 0.0)


def safe_unit(v, eps: float = 1e-300):
    """``v / |v|``, and zero (with finite gradient) at ``v = 0``."""
    n = safe_norm(v, eps)
    return v / jnp.where(n > 0, n, 1.0)[..., None]

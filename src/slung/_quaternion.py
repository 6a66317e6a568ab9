"""Unit quaternions, scalar first: q = [q0, q1, q2, q3]. Batched over leading axes."""

from __future__ import annotations

import jax.numpy as jnp


def qmul(p, q):
    """Hamilton product p (x) q (`q-product`). Shapes (..., 4)."""
    p0, pv = p[..., :1], p[..., 1:]
    q0, qv = q[..., :1], q[..., 1:]
    s = p0 * q0 - jnp.sum(pv * qv, axis=-1, keepdims=True)
    v = p0 * qv + q0 * pv + jnp.cross(pv, qv)
    return jnp.concatenate([s, v], axis=-1)


def qconj(q):
    """Inverse of a unit quaternion, q* = [q0, -q]."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0])


def rotmat(q):
    """Rotation matrix R(q) (`model:RotMat`), body to world. (..., 4) -> (..., 3, 3)."""
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = [
        [1 - 2 * (q2**2 + q3**2), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
        [2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1**2 + q3**2), 2 * (q2 * q3 - q0 * q1)],
        [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1**2 + q2**2)],
    ]
    return jnp.stack([jnp.stack(row, axis=-1) for row in r], axis=-2)


def body_z(q):
    """Third column of R(q): the thrust axis R e3 in the world frame. (..., 4) -> (..., 3)."""
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [2 * (q1 * q3 + q0 * q2), 2 * (q2 * q3 - q0 * q1), 1 - 2 * (q1**2 + q2**2)], axis=-1
    )


def qdot(q, w):
    """Kinematics `model:att`: dq/dt = 1/2 q (x) [0, Omega], Omega in the body frame."""
    wq = jnp.concatenate([jnp.zeros_like(w[..., :1]), w], axis=-1)
    return 0.5 * qmul(q, wq)


def axis_angle(axis, angle):
    """Quaternion of a rotation by ``angle`` (rad) about unit ``axis``."""
    axis = jnp.asarray(axis, dtype=float)
    return jnp.concatenate([jnp.cos(angle / 2)[..., None], jnp.sin(angle / 2)[..., None] * axis], -1)

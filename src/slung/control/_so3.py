"""Geometric attitude control on SO(3) (Lee, Leok, McClamroch, "Geometric tracking control of a
quadrotor UAV on SE(3)", CDC 2010).

For one rigid body with rotation R (body to world), body rate W and diagonal inertia J,
tracking R_d(t) with Rdot_d = R_d hat(W_d):

    e_R = 1/2 vee(R_d' R - R' R_d)                                          (eq. 10 of the paper)
    e_W = W - R' R_d W_d                                                    (eq. 11)
    tau = -k_R e_R - k_W e_W + W x J W - J (hat(W) R' R_d W_d - R' R_d dW_d)   (eq. 16)
    Psi = 1/2 tr(I - R_d' R)                                                (the error function)

With this torque the closed loop is exponentially stable for any initial error with
Psi < 2 (rotation error below 180 deg) and e_W small enough (the paper's Proposition 1,
almost-global attraction). Lee uses scalar k_R, k_W; here they are diagonals, per axis
(a positive-definite diagonal gain keeps the same Lyapunov argument for the linearisation and
reduces to the paper's law for equal entries).

Units: k_R in N m/rad, k_W in N m s/rad, J in kg m^2, W in rad/s, tau in N m. For a
rotation by angle theta about a unit axis a, e_R = sin(theta) a, so near the set point the
paper's quaternion law (tau = -K_d (Omega_e + rho q_ev), q_ev = sin(theta/2) a) has the
same linearisation as this law with k_R = K_d rho / 2 and k_W = K_d; the defaults
(500 N m/rad, 16 N m s/rad) use that equivalence with the paper's Table, so a comparison
of the two laws compares their structure, not their stiffness.

Every function is batched over leading axes: R (..., 3, 3), vectors (..., 3).

``gains.attitude.law = "so3"`` (:data:`SO3`) swaps this law in for the paper's quaternion law
inside the paper's controller: R_d is the rotation of the paper's q_id (`qdxy`) and W_d its
Omega_id (`omegad`, the body-frame rate, erratum 3); the paper's controller passes
dW_d = 0, so that term of eq. 16 is dropped there. The gains are ``gains.attitude.k_R`` and
``gains.attitude.k_W``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._quaternion import rotmat
from ..plugins import AttitudeLaw


class SO3Gains(NamedTuple):
    """Gains of the SO(3) attitude law (diagonals, per agent).

    Attributes
    ----------
    k_R : jax.Array
        (n, 3) attitude gain, N m/rad
    k_W : jax.Array
        (n, 3) rate gain, N m s/rad
    """

    k_R: jax.Array  # (n, 3) attitude gain, N m/rad
    k_W: jax.Array  # (n, 3) rate gain, N m s/rad


def hat(v):
    """The skew matrix hat(v) with hat(v) w = v x w. (..., 3) -> (..., 3, 3)."""
    z = jnp.zeros_like(v[..., 0])
    v1, v2, v3 = v[..., 0], v[..., 1], v[..., 2]
    return jnp.stack(
        [jnp.stack([z, -v3, v2], -1), jnp.stack([v3, z, -v1], -1), jnp.stack([-v2, v1, z], -1)], -2
    )


def vee(M):
    """Inverse of :func:`hat` on the skew part: vee(hat(v)) = v. (..., 3, 3) -> (..., 3)."""
    return jnp.stack([M[..., 2, 1], M[..., 0, 2], M[..., 1, 0]], -1)


def _mT(A):
    return jnp.swapaxes(A, -1, -2)


def _mv(A, v):
    return jnp.sum(A * v[..., None, :], -1)


def attitude_errors(R, W, R_d, W_d):
    """The attitude and rate errors e_R, e_W (eqs. 10-11), both (..., 3), rad and rad/s.

    ``R``, ``R_d`` are body-to-world rotations (..., 3, 3); ``W`` is the body rate and
    ``W_d`` the desired body rate, rad/s.
    """
    RdR = _mT(R_d) @ R
    e_R = 0.5 * vee(RdR - _mT(RdR))
    e_W = W - _mv(_mT(RdR), W_d)
    return e_R, e_W


def error_function(R, R_d):
    """Psi = 1/2 tr(I - R_d' R) in [0, 2]; 1 - cos(theta) for a rotation error of theta rad.

    Parameters
    ----------
    R : jax.Array
        (..., 3, 3) rotation matrices, body to world.
    R_d : jax.Array
        (..., 3, 3) desired rotations.
    """
    return 0.5 * (3.0 - jnp.sum(R_d * R, axis=(-2, -1)))


def so3_torque(R, W, R_d, W_d, dW_d, J, k_R, k_W):
    """Body torque of the SO(3) tracking law (eq. 16), N m, shape (..., 3).

    Parameters
    ----------
    R, R_d : (..., 3, 3)
        Actual and desired rotations, body to world.
    W, W_d, dW_d : (..., 3)
        Body rate, desired body rate (rad/s) and its time derivative (rad/s^2).
    J : (..., 3)
        Inertia diagonal, kg m^2.
    k_R, k_W : (..., 3)
        Diagonal gains, N m/rad and N m s/rad.
    """
    e_R, e_W = attitude_errors(R, W, R_d, W_d)
    RtRd = _mT(R) @ R_d
    Wd_b = _mv(RtRd, W_d)  # R' R_d W_d: the desired rate in the body frame
    dWd_b = _mv(RtRd, dW_d)
    gyro = jnp.cross(W, J * W)
    return -k_R * e_R - k_W * e_W + gyro - J * (jnp.cross(W, Wd_b) - dWd_b)


def so3_attitude_torque(q, w, q_d, w_d, J, gains: SO3Gains, dw_d=None):
    """The SO(3) law on quaternion inputs, as a drop-in for the paper's attitude layer.

    ``q``, ``q_d`` are scalar-first unit quaternions (..., 4), body to world; ``w``, ``w_d``
    body rates (..., 3), rad/s; ``dw_d`` the desired angular acceleration (rad/s^2),
    zero when ``None``. Returns the body torque (..., 3), N m. Because e_R and Psi are
    functions of the rotation only, q and -q give the same torque: no unwinding.
    """
    dw_d = jnp.zeros_like(w_d) if dw_d is None else dw_d
    return so3_torque(rotmat(q), w, rotmat(q_d), w_d, dw_d, J, gains.k_R, gains.k_W)


def quat_from_rotmat(R):
    """Unit quaternion [q0, q1, q2, q3] (scalar first, q0 >= 0) of a rotation (..., 3, 3).

    Shepperd's method: the largest of the four candidate pivots is used, so the result is
    accurate for every rotation.
    """
    r00, r11, r22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = r00 + r11 + r22
    d = jnp.stack([tr, r00, r11, r22], -1)
    k = jnp.argmax(d, -1)
    # Each pivot gives a quaternion up to scale; pick the best-conditioned one.
    c0 = jnp.stack([1 + tr, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    c1 = jnp.stack([R[..., 2, 1] - R[..., 1, 2], 1 + r00 - r11 - r22, R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0]], -1)
    c2 = jnp.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0], 1 - r00 + r11 - r22, R[..., 1, 2] + R[..., 2, 1]], -1)
    c3 = jnp.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1], 1 - r00 - r11 + r22], -1)
    c = jnp.stack([c0, c1, c2, c3], -2)
    q = jnp.take_along_axis(c, k[..., None, None], -2)[..., 0, :]
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    return jnp.where(q[..., :1] < 0, -q, q)


@dataclasses.dataclass(frozen=True)
class SO3Attitude(AttitudeLaw):
    """The SO(3) law in the attitude-law protocol::

        law(q (n,4), w (n,3), q_d (n,4), w_d (n,3), dw_d (n,3), J (n,3), gains) -> tau (n,3) N m

    ``gains`` is :class:`SO3Gains`; :meth:`params` reads them from ``gains.attitude``.
    """

    def __call__(self, q, w, q_d, w_d, dw_d, J, gains: SO3Gains):
        return so3_attitude_torque(q, w, q_d, w_d, J, gains, dw_d)

    def params(self, sc) -> SO3Gains:
        """k_R (n, 3) N m/rad and k_W (n, 3) N m s/rad from the scenario's ``gains.attitude``."""
        from .._config import per_agent
        from ._gains import resolve

        n, a = sc.team.n, resolve(sc).gains.attitude
        return SO3Gains(jnp.asarray(per_agent(a.k_R, n)), jnp.asarray(per_agent(a.k_W, n)))


SO3 = SO3Attitude()

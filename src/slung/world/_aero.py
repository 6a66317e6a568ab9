"""Aerodynamic drag on the UAVs and the load, on the air-relative velocity.

    UAV i:  F_i = -R_i D_i R_i' (v_i - w)          D_i = diag(d_x, d_y, d_z), N s/m (body frame)
    load:   F_L = -1/2 rho C_d A |v_L - w| (v_L - w)

The UAV term is the linear rotor drag (blade flapping and induced drag, proportional to the
air speed in the rotor plane); the load term is quadratic form drag. Both enter the plant as
the external forces ``Inputs.F`` (n, 3) and ``Inputs.F_L`` (3,), evaluated at the state at the
start of each control period and held over it (zero-order hold, like the rotor inputs).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._quaternion import rotmat


class AeroParams(NamedTuple):
    """Drag parameters (a pytree).

    Attributes
    ----------
    D : jax.Array
        (n, 3) body-frame linear drag diagonals, N s/m
    c_L : jax.Array
        () 1/2 rho C_d A of the load, kg/m
    """

    D: jax.Array  # (n, 3) body-frame linear drag diagonals, N s/m
    c_L: jax.Array  # () 1/2 rho C_d A of the load, kg/m


def uav_drag(q, v, w, D):
    """Linear rotor drag (n, 3), N: -R D R' (v - w) for q (n, 4), v (n, 3), w (3,), D (n, 3).

    Parameters
    ----------
    q : jax.Array
        (n, 4) attitude quaternions.
    v : jax.Array
        (n, 3) UAV velocities, m/s.
    w : jax.Array
        (3,) air velocity, m/s.
    D : jax.Array
        (n, 3) drag coefficients per body axis, N s/m.
    """
    R = rotmat(q)
    rel = v - w
    body = jnp.einsum("nji,nj->ni", R, rel)  # R' (v - w)
    return -jnp.einsum("nij,nj->ni", R, D * body)


def load_drag(v_L, w, c_L):
    """Quadratic drag on the load (3,), N: -c_L |v_L - w| (v_L - w), c_L = 1/2 rho C_d A (kg/m).

    Parameters
    ----------
    v_L : jax.Array
        (3,) load velocity, m/s.
    w : jax.Array
        (3,) air velocity, m/s.
    c_L : float or jax.Array
        1/2 rho C_d A, kg/m.
    """
    rel = v_L - w
    # |rel| rel is differentiable at rel = 0 (derivative 0) but sqrt is not: the sqrt of a
    # stand-in there keeps forward-mode derivatives finite, and the value is the same bits
    s = jnp.sum(rel * rel)
    speed = jnp.where(s > 0, jnp.sqrt(jnp.where(s > 0, s, 1.0)), 0.0)
    return -c_L * speed * rel

"""Sensing: Gaussian measurement noise on what the controller reads, and a latency of k
control periods held in a ring buffer in the scan's carry.

Noise is drawn per component each period: UAV and load positions and velocities, body rates,
and attitude as a small body-frame rotation q_meas = q (x) exp(dtheta / 2),
dtheta ~ N(0, sigma_att^2 I_3). The measured quaternion is renormalised and kept on the
hemisphere of the true one (q0 sign), so it is a valid unit quaternion.

Latency: at step k the controller reads the measurement taken at step k - latency. The
buffer starts filled with the noise-free initial state (the estimator is initialised on the
ground truth at t = 0).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._quaternion import qmul


class SensorParams(NamedTuple):
    """Measurement noise levels (a pytree).

    Attributes
    ----------
    sigma : jax.Array
        (4,) position (m), velocity (m/s), attitude (rad), body-rate (rad/s) noise
    """

    sigma: jax.Array  # (4,) position (m), velocity (m/s), attitude (rad), body-rate (rad/s) noise


def small_rotation(dtheta):
    """Unit quaternion exp(dtheta/2) (..., 4) of a rotation vector dtheta (..., 3), rad.

    Parameters
    ----------
    dtheta : jax.Array
        (..., 3) rotation vectors, rad.
    """
    a = jnp.sqrt(jnp.sum(dtheta * dtheta, -1, keepdims=True))
    safe = jnp.where(a > 1e-12, a, 1.0)
    k = jnp.where(a > 1e-12, jnp.sin(0.5 * a) / safe, 0.5 - a * a / 48.0)
    return jnp.concatenate([jnp.cos(0.5 * a), k * dtheta], -1)


def measure(s, key, p: SensorParams):
    """A noisy copy of the plant state ``s`` (same pytree) with key ``key``.

    Parameters
    ----------
    s : slung.dynamics.State
        The plant state.
    key : jax.Array
        A ``jax.random`` key.
    p : SensorParams
        The noise levels.
    """
    n = s.x.shape[0]
    k = jax.random.split(key, 7)
    sp, sv, sa, sw = p.sigma[0], p.sigma[1], p.sigma[2], p.sigma[3]
    nrm = jax.random.normal
    q = qmul(s.q, small_rotation(sa * nrm(k[4], (n, 3))))
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    return s._replace(
        x=s.x + sp * nrm(k[0], (n, 3)),
        v=s.v + sv * nrm(k[1], (n, 3)),
        x_L=s.x_L + sp * nrm(k[2], (3,)),
        v_L=s.v_L + sv * nrm(k[3], (3,)),
        q=q,
        w=s.w + sw * nrm(k[5], (n, 3)),
    )


def buffer_init(s, latency: int):
    """A ring buffer (leading axis ``latency``) filled with ``s``."""
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (latency,) + x.shape), s)


def delay(buf, meas, k):
    """Read the measurement of step k - latency and store the one of step k: (read, new buffer).

    Parameters
    ----------
    buf : pytree
        The ring buffer of past measurements (:func:`buffer_init`).
    meas : pytree
        This step's measurement.
    k : int or jax.Array
        The control step index.
    """
    lat = jax.tree_util.tree_leaves(buf)[0].shape[0]
    i = jnp.mod(k, lat)
    read = jax.tree_util.tree_map(lambda b: b[i], buf)
    buf = jax.tree_util.tree_map(lambda b, m: b.at[i].set(m), buf, meas)
    return read, buf

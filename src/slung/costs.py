"""Built-in costs of a run, for :func:`slung.value_and_grad`: JAX functions of the rows.

Each takes a :class:`slung.Log` of arrays with a leading axis of one row per control period
and returns a scalar. Combine them in a function of your own, e.g.
``lambda log: costs.rms_load_error(log) + 1e-4 * costs.thrust_penalty(log)``.
"""

from __future__ import annotations

import jax.numpy as jnp


def rms_load_error(log):
    """RMS over the rows of the load's position error |x_L - x_Ld|, m."""
    e = log.state.x_L - log.x_Ld
    return jnp.sqrt(jnp.mean(jnp.sum(e * e, axis=-1)))


def rms_uav_error(log):
    """RMS over the rows and agents of the UAVs' position errors |x_i - x_id|, m."""
    e = log.state.x - log.x_id
    return jnp.sqrt(jnp.mean(jnp.sum(e * e, axis=-1)))


def thrust_penalty(log):
    """Mean over the rows of the summed squared thrusts, sum_i f_i^2, N^2."""
    return jnp.mean(jnp.sum(log.f * log.f, axis=-1))


def tension_spread(log):
    """Mean over the rows of the squared deviation of the tensions from their desired values,
    sum_i (T_i - T_id)^2, N^2."""
    d = log.T - log.T_d
    return jnp.mean(jnp.sum(d * d, axis=-1))


#: The built-in costs by name (``cost="rms_load_error"`` in :func:`slung.value_and_grad`).
BUILTIN = {f.__name__: f for f in (rms_load_error, rms_uav_error, thrust_penalty, tension_spread)}

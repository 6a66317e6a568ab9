"""Desired load trajectories x_Ld(t) and their time derivatives.

A reference is a pure function ``(t, params) -> x_Ld`` (shape (3,), m), ``params`` a pytree. Derivatives up to the fourth
(snap) come from forward-mode autodiff, so the controller can build its feed-forward and the
model-based derivatives of its virtual controls without differencing.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class SpiralParams(NamedTuple):
    center: jax.Array  # (3,) m
    radius: jax.Array  # () m
    omega: jax.Array  # () angular rate 2 pi / period, rad/s
    climb: jax.Array  # () climb rate, m/s
    warp: jax.Array  # () smooth-start length, s (0: as printed)


def spiral_params(center=(0.0, 0.0, 0.0), radius=1.0, period=5.0, climb_rate=0.1, warp=0.0):
    """Parameters of the paper's ascending spiral `eq:traj` (defaults as printed)."""
    f = lambda v: np.asarray(v, dtype=float)
    return SpiralParams(f(center), f(radius), f(2 * np.pi / period), f(climb_rate), f(warp))


def time_warp(t, T_w):
    """s(t) with s(0) = 0, ds/dt rising from 0 to 1 over [0, T_w] (C^4), s = t - T_w/2 after.

    ds/dt is the septic smoothstep 35 u^4 - 84 u^5 + 70 u^6 - 20 u^7, u = t / T_w, whose first
    three derivatives vanish at both ends; T_w = 0 gives s(t) = t.
    """
    Tw = jnp.maximum(T_w, 1e-12)
    u = jnp.clip(t / Tw, 0.0, 1.0)
    S = Tw * (7 * u**5 - 14 * u**6 + 10 * u**7 - 2.5 * u**8)
    warped = jnp.where(t < Tw, S, t - 0.5 * Tw)
    return jnp.where(T_w > 0, warped, t)


def spiral(t, p: SpiralParams):
    """x_Ld(t) = c + [r (1 - cos w s), r sin w s, climb s], s = time_warp(t) (`eq:traj`)."""
    s = time_warp(t, p.warp)
    ws = p.omega * s
    return p.center + jnp.stack([p.radius * (1 - jnp.cos(ws)), p.radius * jnp.sin(ws), p.climb * s])


def derivatives(ref, t, order: int = 4):
    """[x, dx, ddx, ..., d^order x] of ``ref`` at t, stacked to shape (order + 1, 3)."""
    fs = [ref]
    for _ in range(order):
        prev = fs[-1]
        fs.append(lambda tt, prev=prev: jax.jvp(prev, (tt,), (jnp.ones_like(tt),))[1])
    t = jnp.asarray(t, dtype=float)
    return jnp.stack([f(t) for f in fs])


def from_scenario(sc):
    """The scenario's reference as ``(fn, params)``: the spiral `eq:traj` with its ``[reference]``
    fields (``circle`` has no climb, ``hover`` no radius). A reference plug-in has the same form:
    a pure ``fn(t, params) -> x_Ld`` (3,) m with ``params`` a pytree."""
    r = sc.reference
    climb = 0.0 if r.kind in ("circle", "hover") else r.climb_rate
    radius = 0.0 if r.kind == "hover" else r.radius
    return spiral, spiral_params(r.center, radius, r.period, climb, r.warp)

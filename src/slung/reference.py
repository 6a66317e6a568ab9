"""Desired load trajectories x_Ld(t) and their time derivatives.

A reference is a pure function ``(t, params) -> x_Ld`` (shape (3,), m), ``params`` a pytree. Derivatives up to the fourth
(snap) come from forward-mode autodiff, so the controller can build its feed-forward and the
model-based derivatives of its virtual controls without differencing. A reference that knows its
derivatives in closed form says so with an attribute ``fn.derivatives(t, params) -> (5, 3)``
(:func:`reference_derivatives` then uses it); the built-in spiral does, because four nested
``jvp`` of its sines and time warp are a sizeable part of the compiled step (measured: see
benchmarks/README.md, *Behind the code*).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class SpiralParams(NamedTuple):
    """Parameters of the spiral `eq:traj` (see :func:`spiral_params`).

    Attributes
    ----------
    center : jax.Array
        (3,) centre c, m
    radius : jax.Array
        () radius r, m
    omega : jax.Array
        () angular rate 2 pi / period, rad/s
    climb : jax.Array
        () climb rate, m/s
    warp : jax.Array
        () smooth-start length T_w, s (0: as printed)
    """

    center: jax.Array  # (3,) m
    radius: jax.Array  # () m
    omega: jax.Array  # () angular rate 2 pi / period, rad/s
    climb: jax.Array  # () climb rate, m/s
    warp: jax.Array  # () smooth-start length, s (0: as printed)


def spiral_params(center=(0.0, 0.0, 0.0), radius=1.0, period=5.0, climb_rate=0.1, warp=0.0):
    """Parameters of the paper's ascending spiral `eq:traj` (defaults as printed).

    Parameters
    ----------
    center : array_like
        (3,) centre c, m.
    radius : float
        Radius r, m.
    period : float
        Period of one turn, s.
    climb_rate : float
        Climb rate, m/s.
    warp : float
        Length of the smooth start T_w, s (0: as printed).
    """
    f = lambda v: np.asarray(v, dtype=float)
    return SpiralParams(f(center), f(radius), f(2 * np.pi / period), f(climb_rate), f(warp))


def time_warp(t, T_w):
    """s(t) with s(0) = 0, ds/dt rising from 0 to 1 over [0, T_w] (C^4), s = t - T_w/2 after.

    ds/dt is the septic smoothstep 35 u^4 - 84 u^5 + 70 u^6 - 20 u^7, u = t / T_w, whose first
    three derivatives vanish at both ends; T_w = 0 gives s(t) = t.

    Parameters
    ----------
    t : float or jax.Array
        Time, s.
    T_w : float or jax.Array
        Length of the smooth start, s.
    """
    Tw = jnp.maximum(T_w, 1e-12)
    u = jnp.clip(t / Tw, 0.0, 1.0)
    S = Tw * (7 * u**5 - 14 * u**6 + 10 * u**7 - 2.5 * u**8)
    warped = jnp.where(t < Tw, S, t - 0.5 * Tw)
    return jnp.where(T_w > 0, warped, t)


def _time_warp_derivatives(t, T_w):
    """[s, ds/dt, ..., d^4 s/dt^4] of :func:`time_warp` at t, shape (5,): the septic smoothstep
    and its derivatives inside [0, T_w), [t - T_w/2, 1, 0, 0, 0] after it."""
    Tw = jnp.maximum(T_w, 1e-12)
    u = jnp.clip(t / Tw, 0.0, 1.0)
    inside = (T_w > 0) & (t < Tw)
    d = jnp.stack([
        Tw * (7 * u**5 - 14 * u**6 + 10 * u**7 - 2.5 * u**8),
        35 * u**4 - 84 * u**5 + 70 * u**6 - 20 * u**7,
        (140 * u**3 - 420 * u**4 + 420 * u**5 - 140 * u**6) / Tw,
        (420 * u**2 - 1680 * u**3 + 2100 * u**4 - 840 * u**5) / Tw**2,
        (840 * u - 5040 * u**2 + 8400 * u**3 - 4200 * u**4) / Tw**3,
    ])
    after = jnp.stack([jnp.where(T_w > 0, t - 0.5 * Tw, t), 1.0, 0.0, 0.0, 0.0])
    return jnp.where(inside, d, after)


def spiral_derivatives(t, p: SpiralParams):
    """[x_Ld, dx_Ld, ..., d^4 x_Ld] of :func:`spiral` at t, shape (5, 3), in closed form.

    With phi = w s(t) and a_k = d^k phi / dt^k, the k-th derivative of e^{i phi} is
    e^{i phi} B_k(i a_1, ..., i a_k) (Faa di Bruno; B_k the complete Bell polynomials:
    B_1 = a_1, B_2 = a_1^2 + a_2, B_3 = a_1^3 + 3 a_1 a_2 + a_3,
    B_4 = a_1^4 + 6 a_1^2 a_2 + 4 a_1 a_3 + 3 a_2^2 + a_4); cos and sin are its real and
    imaginary parts. Agrees with forward-mode autodiff of :func:`spiral` to rounding
    (``tests/test_control.py``).

    Parameters
    ----------
    t : float or jax.Array
        Time, s.
    p : SpiralParams
        The spiral's parameters.
    """
    t = jnp.asarray(t, dtype=float)
    s = _time_warp_derivatives(t, p.warp)
    a = p.omega * s
    c, sn = jnp.cos(a[0]), jnp.sin(a[0])
    a1, a2, a3, a4 = a[1], a[2], a[3], a[4]
    # (real, imaginary) parts of B_k(i a_1, ..., i a_k)
    bell = [(1.0, 0.0), (0.0, a1), (-a1**2, a2), (-3 * a1 * a2, a3 - a1**3),
            (a1**4 - 4 * a1 * a3 - 3 * a2**2, a4 - 6 * a1**2 * a2)]
    rows = []
    for k, (re, im) in enumerate(bell):
        cos_k, sin_k = c * re - sn * im, sn * re + c * im  # d^k/dt^k of cos phi, sin phi
        rows.append(jnp.stack([p.radius * ((k == 0) - cos_k), p.radius * sin_k, p.climb * s[k]])
                    + (p.center if k == 0 else 0.0))
    return jnp.stack(rows)


def spiral(t, p: SpiralParams):
    """x_Ld(t) = c + [r (1 - cos w s), r sin w s, climb s], s = time_warp(t) (`eq:traj`).

    Parameters
    ----------
    t : float or jax.Array
        Time, s.
    p : SpiralParams
        The spiral's parameters.
    """
    s = time_warp(t, p.warp)
    ws = p.omega * s
    return p.center + jnp.stack([p.radius * (1 - jnp.cos(ws)), p.radius * jnp.sin(ws), p.climb * s])


spiral.derivatives = spiral_derivatives


def reference_derivatives(fn, t, params):
    """[x_Ld, ..., d^4 x_Ld] of the reference ``fn(t, params)`` at t, shape (5, 3): its own
    closed form ``fn.derivatives`` where it has one, else forward-mode autodiff.

    Parameters
    ----------
    fn : callable
        The reference ``fn(t, params) -> x_Ld`` (3,) m.
    t : float or jax.Array
        Time, s.
    params : pytree
        The reference's parameters."""
    closed = getattr(fn, "derivatives", None)
    if closed is not None:
        return closed(t, params)
    return derivatives(lambda tt: fn(tt, params), t, 4)


def derivatives(ref, t, order: int = 4):
    """[x, dx, ddx, ..., d^order x] of ``ref`` at t, stacked to shape (order + 1, 3).

    Parameters
    ----------
    ref : callable
        A reference ``ref(t) -> (3,)``.
    t : float or jax.Array
        Time, s.
    order : int
        Highest derivative.
    """
    fs = [ref]
    for _ in range(order):
        prev = fs[-1]
        fs.append(lambda tt, prev=prev: jax.jvp(prev, (tt,), (jnp.ones_like(tt),))[1])
    t = jnp.asarray(t, dtype=float)
    return jnp.stack([f(t) for f in fs])


def from_scenario(sc):
    """The scenario's reference as ``(fn, params)``: the spiral `eq:traj` with its ``[reference]``
    fields (``circle`` has no climb, ``hover`` no radius). A reference plug-in has the same form:
    a pure ``fn(t, params) -> x_Ld`` (3,) m with ``params`` a pytree.

    Parameters
    ----------
    sc : Scenario
        The scenario.
    """
    r = sc.reference
    climb = 0.0 if r.kind in ("circle", "hover") else r.climb_rate
    radius = 0.0 if r.kind == "hover" else r.radius
    return spiral, spiral_params(r.center, radius, r.period, climb, r.warp)

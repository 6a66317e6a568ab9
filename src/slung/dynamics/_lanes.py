"""The plant step of :mod:`._plant` for a batch of trials laid out with the lane index last.

``jax.vmap`` puts the batch axis first: a team's positions become (B, n, 3), and every
component, agent sum and cable row is a strided access that XLA's CPU code does not vectorise
across lanes. Here every array carries the lanes as its last axis instead:

    State.x (n, 3, B), v (n, 3, B), q (n, 4, B), w (n, 3, B), x_L (3, B), v_L (3, B)
    Params.m (n, B), J (n, 3, B), L (n, B), m_L (B,), g (B,)
    Inputs.f (n, B), tau (n, 3, B), F (n, 3, B), F_L (3, B)

so that every operation works on contiguous B-wide rows. The equations, the event loop and
the cable problems are those of :func:`slung.dynamics.step`, line for line (see there); the
loops keep ``vmap``'s semantics: a loop runs while any lane needs it, and a lane's carry only
changes while its own condition holds. Each lane equals the ``vmap``-ed step to rounding.

Only the built-in cable models (pull-only and rigid) have a lane-last form
(:func:`supports`); a user's cable model runs under ``vmap``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._cables import _BLOCK_ITERS, PullOnly, Rigid, adjugate
from ._plant import (_BISECT, _MAX_EVENTS, Inputs, Params, State, StepInfo, _hermite, _segment_done,
                     _segments_left)

E3 = np.array([0.0, 0.0, 1.0])[:, None]  # (3, 1): broadcasts over lanes


def supports(cable) -> bool:
    """Whether ``cable`` has a lane-last form here (the built-in models)."""
    return type(cable) in (PullOnly, Rigid)


def all_finite(tree, axis: int = -1):
    """(B,): whether every floating value of each lane of ``tree`` is finite; the lanes are each
    leaf's ``axis`` (last here; batched programs' rows have them first).

    A sum with a NaN or an infinity in it is not finite, whatever the order, so a finite sum
    of everything says every lane is finite; only otherwise (a lane that is not, or a sum that
    overflows) are the lanes checked one by one. The per-lane check reduces over the other
    axes, which XLA's CPU code does slowly, so one sum first is faster (figures in
    benchmarks/README.md, *Behind the code*).
    """
    leaves = [x for x in jax.tree_util.tree_leaves(tree) if jnp.issubdtype(jnp.result_type(x), jnp.inexact)]
    B = leaves[0].shape[axis]
    others = lambda x: tuple(i for i in range(x.ndim) if i != axis % x.ndim)  # noqa: E731
    each = lambda: jnp.all(jnp.stack([jnp.all(jnp.isfinite(x), axis=others(x)) for x in leaves]),  # noqa: E731
                           axis=0)
    return jax.lax.cond(jnp.isfinite(sum(jnp.sum(x) for x in leaves)), lambda: jnp.ones(B, bool), each)


def to_lanes(tree):
    """A batch-first pytree (B, ...) as lane-last (..., B)."""
    return jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, 0, -1), tree)


def from_lanes(tree):
    """A lane-last pytree (..., B) as batch-first (B, ...)."""
    return jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, -1, 0), tree)


# ------------------------------------------------------------------ small algebra, lanes last
def colsum(z, alpha):
    """sum_i z_i alpha_i: (n, B), (n, 3, B) -> (3, B)."""
    return jnp.sum(z[:, None] * alpha, axis=0)


def rowdot(alpha, c):
    """alpha_i . c for every row: (n, 3, B), (3, B) -> (n, B)."""
    return jnp.sum(alpha * c[None], axis=1)


def _norm(d):
    return jnp.sqrt(jnp.sum(d * d, axis=1))


def solve3(C, y):
    """C z = y for C (3, 3, B), y (3, B), by the adjugate (as ``_cables._solve3``)."""
    adj, det = adjugate(C)
    return jnp.stack([r[0] * y[0] + r[1] * y[1] + r[2] * y[2] for r in adj]) / det


def solve_active(m, m_L, alpha, b, s):
    """M_SS z_S = b_S with z = 0 outside S (mask s (n, B)), by the Woodbury identity."""
    ms = m * s
    y = ms * b
    C = m_L * jnp.eye(3)[:, :, None] + jnp.sum(ms[:, None, None] * alpha[:, :, None] * alpha[:, None, :], axis=0)
    c = solve3(C, colsum(y, alpha))
    return y - ms * rowdot(alpha, c)


def solve_lcp(m, m_L, alpha, b, K, bilateral: bool):
    """The cable LCP on the candidates K (n, B) of every lane (``_cables.solve_lcp``)."""
    n = b.shape[0]
    Kf = K.astype(b.dtype)
    if bilateral:
        return solve_active(m, m_L, alpha, b, Kf), jnp.ones(b.shape[1:], bool)
    tol = 1e-12 * (1.0 + jnp.max(jnp.abs(b * Kf), axis=0))
    max_iter = _BLOCK_ITERS + 2 * n + 2
    idx = jnp.arange(n)[:, None]

    def infeasible(s, z):
        w = z / m + rowdot(alpha, colsum(z, alpha)) / m_L - b
        return ((s > 0) & (z < -tol)) | ((s == 0) & K & (w < -tol))

    s0 = Kf * (b > 0)

    def going(it, bad):
        return (it == 0) | (jnp.any(bad, axis=0) & (it <= max_iter))

    def body(c):
        s, z, bad, it = c
        live = going(it, bad)
        block = jnp.where(bad, 1.0 - s, s)
        last = jnp.max(jnp.where(bad, idx, -1), axis=0)
        murty = jnp.where(idx == last, 1.0 - s, s)
        s2 = jnp.where(it == 0, s0, jnp.where(it <= _BLOCK_ITERS, block, murty) * Kf)
        z2 = solve_active(m, m_L, alpha, b, s2)
        bad2 = infeasible(s2, z2)
        return (jnp.where(live, s2, s), jnp.where(live, z2, z), jnp.where(live, bad2, bad),
                jnp.where(live, it + 1, it))

    B = b.shape[1:]
    s, z, bad, _ = jax.lax.while_loop(lambda c: jnp.any(going(c[3], c[2])), body,
                                      (s0, jnp.zeros_like(b), jnp.ones_like(K), jnp.zeros(B, int)))
    return jnp.maximum(z, 0.0) * Kf, ~jnp.any(bad, axis=0)


# ------------------------------------------------------------------ the plant, lanes last
def geometry(s: State):
    d = s.x_L[None] - s.x
    r = _norm(d)
    alpha = d / r[:, None]
    dv = s.v_L[None] - s.v
    rdot = jnp.sum(alpha * dv, axis=1)
    return r, alpha, dv, rdot


def _body_z(q):
    q0, q1, q2, q3 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return jnp.stack([2 * (q1 * q3 + q0 * q2), 2 * (q2 * q3 - q0 * q1), 1 - 2 * (q1**2 + q2**2)], axis=1)


def _qdot(q, w):
    # 1/2 q (x) [0, w], the Hamilton product written out (``_quaternion.qmul``)
    p0, pv = q[:, :1], q[:, 1:]
    s = -jnp.sum(pv * w, axis=1, keepdims=True)
    v = p0 * w + jnp.cross(pv, w, axis=1)
    return 0.5 * jnp.concatenate([s, v], axis=1)


def _field(s: State, u: Inputs, p: Params, K):
    r, alpha, dv, rdot = geometry(s)
    a0 = (u.f[:, None] * _body_z(s.q) + u.F) / p.m[:, None] - p.g * E3
    aL0 = u.F_L / p.m_L - p.g * E3
    b = jnp.sum(alpha * (aL0[None] - a0), axis=1) + (jnp.sum(dv * dv, axis=1) - rdot**2) / r
    T, ok = solve_lcp(p.m, p.m_L, alpha, b, K, p.cable.bilateral)
    a = a0 + (T / p.m)[:, None] * alpha
    a_L = aL0 - colsum(T, alpha) / p.m_L
    Jw = p.J * s.w
    wdot = (u.tau - jnp.cross(s.w, Jw, axis=1)) / p.J
    return State(s.v, a, _qdot(s.q, s.w), wdot, s.v_L, a_L), T, ok


def _tmap(f, *trees):
    return jax.tree_util.tree_map(f, *trees)


def rk4(s: State, u: Inputs, p: Params, K, h):
    """One RK4 step of lengths h (B,) with K fixed: (state, tensions at the start, ok)."""
    hs = jnp.array([0.0, 0.5, 0.5, 1.0])
    ws = jnp.array([1.0, 2.0, 2.0, 1.0])

    def stage(i, c):
        acc, k, T0, ok = c
        k, T, o = _field(_tmap(lambda x, d: x + (hs[i] * h) * d, s, k), u, p, K)
        acc = _tmap(lambda a, b: jnp.where(i == 0, b, a + ws[i] * b), acc, k)
        return acc, k, jnp.where(i == 0, T, T0), ok & o

    zero = _tmap(jnp.zeros_like, s)
    acc, _, T0, ok = jax.lax.fori_loop(0, 4, stage, (zero, zero, jnp.zeros_like(p.L), jnp.ones_like(p.m_L, bool)))
    return _tmap(lambda x, a: x + h / 6 * a, s, acc), T0, ok


def _spread(z, alpha, p: Params):
    return (z / p.m)[:, None] * alpha, colsum(z, alpha) / p.m_L


def settle(s: State, p: Params, iters: int = 2):
    """``_plant.settle`` for the built-in models: two projection passes and the impulse."""

    def one(j, c):
        x, v, x_L, v_L, _, _ = c
        d = x_L[None] - x
        r = _norm(d)
        alpha = d / r[:, None]
        moving = j == iters
        K = jnp.where(moving, p.cable.at_length(r, p.L), True)
        rhs = jnp.where(moving, jnp.sum(alpha * (v_L[None] - v), axis=1), r - p.L)
        z, ok = solve_lcp(p.m, p.m_L, alpha, rhs, K, p.cable.bilateral)
        dz, dzL = _spread(z, alpha, p)
        x, x_L = jnp.where(moving, x, x + dz), jnp.where(moving, x_L, x_L - dzL)
        v, v_L = jnp.where(moving, v + dz, v), jnp.where(moving, v_L - dzL, v_L)
        return x, v, x_L, v_L, z, ok

    x, v, x_L, v_L, P, ok = jax.lax.fori_loop(
        0, iters + 1, one, (s.x, s.v, s.x_L, s.v_L, jnp.zeros_like(p.L), jnp.ones_like(p.m_L, bool)))
    corr = jnp.maximum(jnp.max(jnp.abs(x - s.x), axis=(0, 1)), jnp.max(jnp.abs(x_L - s.x_L), axis=0))
    q = s.q / jnp.sqrt(jnp.sum(s.q * s.q, axis=1, keepdims=True))
    return s._replace(x=x, v=v, x_L=x_L, v_L=v_L, q=q), corr, P, ok


def _event_fraction(s0: State, s1: State, p: Params, slack, h, locate):
    def gap(th):
        x = _hermite(s0.x, s0.v, s1.x, s1.v, th, h)
        xL = _hermite(s0.x_L, s0.v_L, s1.x_L, s1.v_L, th, h)
        r = _norm(xL[None] - x)
        return jnp.max(jnp.where(slack, r - p.L, -jnp.inf), axis=0)

    def going(c_):
        return locate & (c_[0] < _BISECT)

    def bis(c_):
        i, a, b = c_
        live = going(c_)
        c = 0.5 * (a + b)
        hit = gap(c) >= 0
        return (jnp.where(live, i + 1, i), jnp.where(live, jnp.where(hit, a, c), a),
                jnp.where(live, jnp.where(hit, c, b), b))

    B = locate.shape
    _, _, th = jax.lax.while_loop(lambda c_: jnp.any(going(c_)), bis,
                                  (jnp.zeros(B, int), jnp.zeros(B), jnp.ones(B)))
    return th


def step(s: State, u: Inputs, p: Params, h) -> tuple[State, StepInfo]:
    """:func:`slung.dynamics.step` for lanes-last trials; every StepInfo field gains a last (B,)."""
    n = p.L.shape[0]
    B = p.m_L.shape
    h = jnp.asarray(h, float)

    def body(c):
        live = _segments_left(c, h)
        s_, h_left, h_try, ev = c[0], c[1], c[2], c[4]
        K = p.cable.at_length(geometry(s_)[0], p.L)
        tr, T, ok_t = rk4(s_, u, p, K, h_try)
        r1 = geometry(tr)[0]
        slack = ~K
        full = h_try >= h_left
        crossing = jnp.any(slack & (r1 > p.L), axis=0) & full
        locate = crossing & (ev < _MAX_EVENTS)
        th = _event_fraction(s_, tr, p, slack, h_try, locate)
        new = _segment_done(c, settle(tr, p), T, ok_t, th, locate, crossing)
        return _tmap(lambda a, b: jnp.where(live, a, b), new, c)

    init = (s, jnp.full(B, h), jnp.full(B, h), jnp.zeros((n,) + B), jnp.zeros(B, int), jnp.zeros(B),
            jnp.ones(B, bool), jnp.zeros((n,) + B), jnp.zeros(B, int), jnp.zeros(B, bool))
    s1, h_left, _, P, ev, corr, ok, T0, _, missed = jax.lax.while_loop(lambda c: jnp.any(_segments_left(c, h)), body, init)
    return s1, StepInfo(T0, P, ev, corr, ok, missed | (h_left > 1e-12 * h))

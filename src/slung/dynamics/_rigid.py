"""The Newton-Euler plant of n quadrotors and a rigid-body load on pull-only cables.

The UAVs are those of :mod:`._plant`. The load has a pose: position x_L, unit quaternion q_L
(body to world, R_L = R(q_L)), velocity v_L and body rate w_L, a mass m_L and an inertia
tensor J_L (3 x 3, body frame). Cable i is tied to the load at r_i (body frame), the point
p_i = x_L + R_L r_i, and stays pull-only and inextensible:

    |x_i - p_i| <= L_i,            alpha_i = (p_i - x_i) / |p_i - x_i|      (UAV towards load)
    m_L xdd_L = -m_L g e3 - sum_i T_i alpha_i + F_L
    J_L dw_L/dt + w_L x J_L w_L = - sum_i T_i c_i,   c_i = r_i x (R_L' alpha_i)
    dq_L/dt = 1/2 q_L (x) [0, w_L]

Every cable problem (tensions, impulses, position corrections) is the LCP of :mod:`._cables`
with the matrix

    M = diag(1/m_i) + G W G',   G = [alpha_i', c_i'] (n x 6),   W = blockdiag(I_3 / m_L, J_L^-1),

diagonal plus rank 6, solved on an active set S in O(|S|) by the Woodbury identity
    M_SS^-1 = D^-1 - D^-1 G_S (blockdiag(m_L I_3, J_L) + G_S' D^-1 G_S)^-1 G_S' D^-1,
with one 6 x 6 solve. M is symmetric positive definite, so each LCP has one solution.

The generalised load velocity is (v_L in the world frame, w_L in the body frame), whose
kinetic energy is 1/2 m_L |v_L|^2 + 1/2 w_L' J_L w_L; the Jacobian row of cable i is
G_i, so an impulse P moves v_i by P_i alpha_i / m_i, v_L by -sum P_i alpha_i / m_L and w_L
by -J_L^-1 sum P_i c_i, which keeps the total linear and angular momentum.

The step has the structure of :func:`slung.dynamics.step`: RK4 with the taut candidates held,
located taut events on a cubic Hermite interpolant of the attachment points, inelastic
impulses, and a projection after each accepted segment (mass-weighted, the load turned by a
small rotation), then the quaternions are renormalised.

With every r_i = 0 the load's rotation decouples (c_i = 0) and the translation is that of the
point-mass plant; the two agree to rounding (the tests hold 1e-9).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._quaternion import body_z, qdot, qmul, rotmat
from ._cables import PULL_ONLY, CableModel, _solve3, adjugate, colsum, pivot_lcp, rowdot
from ._plant import _BISECT, Inputs, StepInfo, _hermite, event_loop, rk4_stages

Array = jax.Array
E3 = np.array([0.0, 0.0, 1.0])


class BodyState(NamedTuple):
    """Plant state with a rigid-body load (SI). The first six fields are those of
    :class:`slung.dynamics.State`.

    Attributes
    ----------
    x : Array
        (n, 3) UAV positions, m (world, z up)
    v : Array
        (n, 3) UAV velocities, m/s
    q : Array
        (n, 4) UAV attitude quaternions, body to world
    w : Array
        (n, 3) UAV body rates, rad/s
    x_L : Array
        (3,) load position (its centre of mass), m
    v_L : Array
        (3,) load velocity, m/s
    q_L : Array
        (4,) load attitude quaternion [q0, q1, q2, q3], body to world
    w_L : Array
        (3,) load body rate, rad/s (load body frame)
    """

    x: Array
    v: Array
    q: Array
    w: Array
    x_L: Array
    v_L: Array
    q_L: Array
    w_L: Array


@functools.partial(jax.tree_util.register_dataclass, data_fields=["m", "J", "L", "m_L", "g", "J_L", "r"],
                   meta_fields=["cable"])
@dataclasses.dataclass(frozen=True)
class BodyParams:
    """Physical parameters with a rigid-body load. ``cable`` is static, as in
    :class:`slung.dynamics.Params` (its ``at_length`` and ``bilateral`` are used).

    Attributes
    ----------
    m : Array
        (n,) UAV masses, kg
    J : Array
        (n, 3) UAV inertia diagonals, kg m^2
    L : Array
        (n,) cable lengths, m
    m_L : Array
        () load mass, kg
    g : Array
        () gravity, m/s^2
    J_L : Array
        (3, 3) load inertia tensor about its centre of mass, body frame, kg m^2
    r : Array
        (n, 3) attachment points in the load's body frame, m
    cable : CableModel
        the cable model (static)
    """

    m: Array
    J: Array
    L: Array
    m_L: Array
    g: Array
    J_L: Array
    r: Array
    cable: CableModel = PULL_ONLY

    def __post_init__(self):
        if isinstance(self.cable, str):
            from .._registry import CABLE_MODELS

            object.__setattr__(self, "cable", CABLE_MODELS.get(self.cable))

    @property
    def rigid(self) -> bool:
        """Whether the cables are bilateral rods (not whether the load is a body: it is)."""
        return bool(self.cable.bilateral)


def attachments(s: BodyState, p: BodyParams):
    """World positions (n, 3) and velocities (n, 3) of the attachment points."""
    R = rotmat(s.q_L)
    rho = jnp.sum(R[None, :, :] * p.r[:, None, :], axis=-1)  # R r_i, (n, 3)
    wr = jnp.cross(jnp.broadcast_to(s.w_L, p.r.shape), p.r)  # w x r_i (body)
    pdot = s.v_L + jnp.sum(R[None, :, :] * wr[:, None, :], axis=-1)
    return s.x_L + rho, pdot, R


def geometry(s: BodyState, p: BodyParams):
    """Cable distances r (n,), directions alpha (n, 3), relative velocities (n, 3), extension
    rates (n,), the Jacobian's angular part c (n, 3) and R_L (3, 3)."""
    P, Pdot, R = attachments(s, p)
    d = P - s.x
    dist = jnp.linalg.norm(d, axis=-1)
    alpha = d / dist[:, None]
    dv = Pdot - s.v
    rdot = jnp.sum(alpha * dv, axis=-1)
    beta = jnp.sum(alpha[:, :, None] * R[None, :, :], axis=1)  # R' alpha_i, rows (broadcast: fuses, unlike a dot)
    c = jnp.cross(p.r, beta)
    return dist, alpha, dv, rdot, c, R


#: A pull-only cable within this fraction of its length counts as taut (see :func:`taut`).
ENVELOPE = 1e-6


def taut(dist, p: BodyParams):
    """The cables held as taut, (n,) bool: those the cable model has at length, and (pull-only)
    those within ``ENVELOPE`` of it. A body on several cables can rock between them: an
    impulse on one pair of corners leaves the other pair a fraction of a micrometre slack and
    closing, and with a 1e-9 envelope every step then has a new taut event on alternate pairs
    (more than the step resolves: ``event_limit``). Within the envelope those cables join the
    impulse and tension problems at once, which then decide (T >= 0, complementarity) whether
    each one pulls; a cable the envelope holds but that is not pulled stays as slack as it was."""
    near = dist >= p.L * (1.0 - ENVELOPE)
    return p.cable.at_length(dist, p.L) | (near & (not p.cable.bilateral))


def at_length(s: BodyState, p: BodyParams):
    """Cables held as taut (see :func:`taut`), (n,) bool."""
    return taut(geometry(s, p)[0], p)


def _inv_JL(p: BodyParams):
    adj, det = adjugate(p.J_L)
    return jnp.array(adj) / det


def _solve_J(p: BodyParams, y):
    """J_L^-1 y by the adjugate (no LAPACK call: it fuses, and a compiled program that holds
    one does not survive the program cache's serialisation)."""
    return _solve3(p.J_L, y)


def solve_spd(C, y):
    """Solve C z = y for a small symmetric positive-definite C (k x k, k static) by an unrolled
    Cholesky factorisation, in plain arithmetic (no LAPACK call)."""
    k = C.shape[0]
    Lm = [[None] * k for _ in range(k)]
    for j in range(k):
        d = C[j, j] - sum(Lm[j][i] ** 2 for i in range(j)) if j else C[j, j]
        Lm[j][j] = jnp.sqrt(d)
        for r_ in range(j + 1, k):
            v = C[r_, j] - sum(Lm[r_][i] * Lm[j][i] for i in range(j)) if j else C[r_, j]
            Lm[r_][j] = v / Lm[j][j]
    z = [None] * k
    for r_ in range(k):  # L z = y
        z[r_] = (y[r_] - sum(Lm[r_][i] * z[i] for i in range(r_))) / Lm[r_][r_] if r_ else y[0] / Lm[0][0]
    x = [None] * k
    for r_ in reversed(range(k)):  # L' x = z
        x[r_] = (z[r_] - sum(Lm[i][r_] * x[i] for i in range(r_ + 1, k))) / Lm[r_][r_]
    return jnp.stack(x)


def apply_M(p: BodyParams, alpha, c, z):
    """M z with M = diag(1/m) + G W G' (see the module docstring)."""
    Jinv = _inv_JL(p)
    return z / p.m + rowdot(alpha, colsum(z, alpha)) / p.m_L + rowdot(c, jnp.sum(Jinv * colsum(z, c), axis=-1))


def solve_active(p: BodyParams, alpha, c, b, s):
    """Solve M_SS z_S = b_S with z = 0 outside the 0/1 mask s, in O(n) (one 6 x 6 solve)."""
    G = jnp.concatenate([alpha, c], axis=-1)  # (n, 6)
    ms = p.m * s
    y = ms * b
    ML = jnp.zeros((6, 6)).at[:3, :3].set(p.m_L * jnp.eye(3)).at[3:, 3:].set(p.J_L)
    C = ML + jnp.sum(ms[:, None, None] * G[:, :, None] * G[:, None, :], axis=0)
    k = solve_spd(C, colsum(y, G))
    return y - ms * rowdot(G, k)


def solve_lcp(p: BodyParams, alpha, c, b, K):
    """The cable LCP on the candidate set K: ``(z, converged)``, z zero outside K (bilateral
    cables: the equations on K)."""
    Kf = K.astype(b.dtype)
    if p.cable.bilateral:
        return solve_active(p, alpha, c, b, Kf), jnp.array(True)
    return pivot_lcp(lambda z: apply_M(p, alpha, c, z), lambda s_: solve_active(p, alpha, c, b, s_), b, K)


def free_accelerations(s: BodyState, u: Inputs, p: BodyParams):
    """UAV (n, 3), load (3,) accelerations and load angular acceleration (3,, body) without cables."""
    a0 = (u.f[:, None] * body_z(s.q) + u.F) / p.m[:, None] - p.g * E3
    aL0 = u.F_L / p.m_L - p.g * E3
    wdot0 = _solve_J(p, -jnp.cross(s.w_L, jnp.sum(p.J_L * s.w_L, axis=-1)))
    return a0, aL0, wdot0


def tensions(s: BodyState, u: Inputs, p: BodyParams, K):
    """Cable tensions T (n,) for the candidate set K, and whether the LCP converged.

    Row i is  rdd_i = alpha_i.(a_L0 - a_i0) + c_i.wdot_0 + alpha_i.R_L(w_L x (w_L x r_i))
    + (|dv_i|^2 - rdot_i^2) / r_i - (M T)_i,  and the LCP asks rdd <= 0, T >= 0, T . rdd = 0.
    """
    return _tensions(s, u, p, K, geometry(s, p))[:2]


def _tensions(s, u, p, K, geo):
    dist, alpha, dv, rdot, c, R = geo
    a0, aL0, wdot0 = free_accelerations(s, u, p)
    wwr = jnp.cross(jnp.broadcast_to(s.w_L, p.r.shape), jnp.cross(jnp.broadcast_to(s.w_L, p.r.shape), p.r))
    centripetal = jnp.sum(jnp.sum(alpha[:, :, None] * R[None, :, :], axis=1) * wwr, axis=-1)
    b = (jnp.sum(alpha * (aL0 - a0), -1) + rowdot(c, wdot0) + centripetal
         + (jnp.sum(dv * dv, -1) - rdot**2) / dist)
    T, ok = solve_lcp(p, alpha, c, b, K)
    return T, ok, a0, aL0, wdot0


def _field(s: BodyState, u: Inputs, p: BodyParams, K):
    geo = geometry(s, p)
    alpha, c = geo[1], geo[4]
    T, ok, a0, aL0, wdot0 = _tensions(s, u, p, K, geo)
    a = a0 + (T / p.m)[:, None] * alpha
    a_L = aL0 - colsum(T, alpha) / p.m_L
    wdot_L = wdot0 - _solve_J(p, colsum(T, c))
    Jw = p.J * s.w
    wdot = (u.tau - jnp.cross(s.w, Jw)) / p.J
    return BodyState(s.v, a, qdot(s.q, s.w), wdot, s.v_L, a_L, qdot(s.q_L, s.w_L), wdot_L), T, ok


def vector_field(s: BodyState, u: Inputs, p: BodyParams, K):
    """Time derivative of the state with the taut-candidate set K held fixed."""
    return _field(s, u, p, K)[0]


def _axpy(a, dx, x):
    return jax.tree_util.tree_map(lambda xi, di: xi + a * di, x, dx)


def rk4(s: BodyState, u: Inputs, p: BodyParams, K, h, *, with_tension: bool = False):
    """One classical Runge-Kutta step of length h (s) with K fixed (the stages in one loop, as
    :func:`slung.dynamics.rk4`)."""
    return rk4_stages(_field, _axpy, s, u, p, K, h, with_tension=with_tension)


def _spread(z, alpha, c, p: BodyParams):
    """What cable quantities z (n,) do: to the UAVs z_i alpha_i / m_i (n, 3); to the load, with
    the opposite sign, sum z_i alpha_i / m_L (3,) and J_L^-1 sum z_i c_i (3,, body)."""
    return (z / p.m)[:, None] * alpha, colsum(z, alpha) / p.m_L, _solve_J(p, colsum(z, c))


def _turn(q, dth):
    """q (x) [1, dth / 2], renormalised: q turned by the small body-frame rotation dth."""
    dq = jnp.concatenate([jnp.ones(1), 0.5 * dth])
    q2 = qmul(q, dq)
    return q2 / jnp.linalg.norm(q2)


def impulse(s: BodyState, p: BodyParams, K):
    """Inelastic cable impulses P (n,) on K that leave no cable extending: ``(state, P, ok)``."""
    _, alpha, _, rdot, c, _ = geometry(s, p)
    P, ok = solve_lcp(p, alpha, c, rdot, K)
    dv, dv_L, dw_L = _spread(P, alpha, c, p)
    return s._replace(v=s.v + dv, v_L=s.v_L - dv_L, w_L=s.w_L - dw_L), P, ok


def project(s: BodyState, p: BodyParams, iters: int = 2):
    """Pull over-length cables back to L (mass- and inertia-weighted; the load is moved and
    turned), renormalise the quaternions. Returns the state and the largest position change
    (m) of a UAV, the load's centre or an attachment point."""
    s1 = s
    for _ in range(iters):
        dist, alpha, _, _, c, _ = geometry(s1, p)
        lam, _ = solve_lcp(p, alpha, c, dist - p.L, jnp.ones(p.L.shape, bool))
        dx, dx_L, dth = _spread(lam, alpha, c, p)
        s1 = s1._replace(x=s1.x + dx, x_L=s1.x_L - dx_L, q_L=_turn(s1.q_L, -dth))
    return _finish(s, s1, p)


def _finish(s, s1, p):
    P0 = attachments(s, p)[0]
    P1 = attachments(s1, p)[0]
    corr = jnp.maximum(jnp.maximum(jnp.max(jnp.abs(s1.x - s.x)), jnp.max(jnp.abs(s1.x_L - s.x_L))),
                       jnp.max(jnp.abs(P1 - P0)))
    q = s1.q / jnp.linalg.norm(s1.q, axis=-1, keepdims=True)
    return s1._replace(q=q, q_L=s1.q_L / jnp.linalg.norm(s1.q_L)), corr


def settle(s: BodyState, p: BodyParams, iters: int = 2):
    """:func:`project` and then :func:`impulse` on the cables at length, in one loop of
    ``iters + 1`` passes (one copy of the LCP in the program): ``(state, correction, P, ok)``."""

    def one(j, cr):
        s_, _, _ = cr
        dist, alpha, _, rdot, c, _ = geometry(s_, p)
        moving = j == iters
        K = jnp.where(moving, taut(dist, p), True)
        rhs = jnp.where(moving, rdot, dist - p.L)
        z, ok = solve_lcp(p, alpha, c, rhs, K)
        d, dL, dth = _spread(z, alpha, c, p)
        pos = s_._replace(x=s_.x + d, x_L=s_.x_L - dL, q_L=_turn(s_.q_L, -dth))
        vel = s_._replace(v=s_.v + d, v_L=s_.v_L - dL, w_L=s_.w_L - dth)
        s2 = jax.tree_util.tree_map(lambda a, b: jnp.where(moving, a, b), vel, pos)
        return s2, z, ok

    s1, P, ok = jax.lax.fori_loop(0, iters + 1, one, (s, jnp.zeros_like(p.L), jnp.array(True)))
    s1, corr = _finish(s, s1, p)
    return s1, corr, P, ok


def _fraction(s0: BodyState, s1: BodyState, p: BodyParams, slack, h, locate):
    """Earliest fraction th in (0, 1] of the step at which a slack cable reaches its length, on
    the cubic Hermite interpolants of the UAVs and of the attachment points (bisection, only
    when ``locate``)."""
    P0, V0, _ = attachments(s0, p)
    P1, V1, _ = attachments(s1, p)

    def gap(th):
        x = _hermite(s0.x, s0.v, s1.x, s1.v, th, h)
        xp = _hermite(P0, V0, P1, V1, th, h)
        return jnp.max(jnp.where(slack, jnp.linalg.norm(xp - x, axis=-1) - p.L, -jnp.inf))

    def bis(c_):
        i, a, b = c_
        c = 0.5 * (a + b)
        hit = gap(c) >= 0
        return i + 1, jnp.where(hit, a, c), jnp.where(hit, c, b)

    _, _, th = jax.lax.while_loop(lambda c_: locate & (c_[0] < _BISECT), bis,
                                  (jnp.array(0), jnp.array(0.0), jnp.array(1.0)))
    return jax.lax.stop_gradient(th)


def step(s: BodyState, u: Inputs, p: BodyParams, h) -> tuple[BodyState, StepInfo]:
    """Advance the plant by h seconds with the inputs held, resolving cable events exactly (the
    loop of :func:`slung.dynamics.step`: trial RK4, located crossing, redo up to it, project and
    impulse)."""
    return event_loop(s, u, p, h, at_length=at_length, rk4=rk4, distance=lambda s_, p_: geometry(s_, p_)[0],
                      fraction=_fraction, settle=settle)


def energy(s: BodyState, p: BodyParams, include_uav_potential: bool = True):
    """Kinetic (translation and rotation of every body) plus gravitational potential energy, J."""
    ke = 0.5 * jnp.sum(p.m * jnp.sum(s.v**2, -1)) + 0.5 * p.m_L * jnp.sum(s.v_L**2)
    ke = ke + 0.5 * jnp.sum(p.J * s.w**2) + 0.5 * s.w_L @ (p.J_L @ s.w_L)
    pe = p.m_L * p.g * s.x_L[2]
    if include_uav_potential:
        pe = pe + jnp.sum(p.m * p.g * s.x[:, 2])
    return ke + pe


def momentum(s: BodyState, p: BodyParams):
    """Total linear momentum (3,), kg m/s, and angular momentum about the world origin (3,),
    kg m^2/s (every body's orbital and spin parts)."""
    lin = jnp.sum(p.m[:, None] * s.v, 0) + p.m_L * s.v_L
    spin_i = jnp.einsum("nij,nj->ni", rotmat(s.q), p.J * s.w)
    spin_L = rotmat(s.q_L) @ (p.J_L @ s.w_L)
    ang = (jnp.sum(jnp.cross(s.x, p.m[:, None] * s.v), 0) + jnp.cross(s.x_L, p.m_L * s.v_L)
           + jnp.sum(spin_i, 0) + spin_L)
    return lin, ang


def body_state(s, q_L=None, w_L=None) -> BodyState:
    """A :class:`BodyState` from a point-mass :class:`slung.dynamics.State` (load level and at
    rest in rotation unless given)."""
    q_L = jnp.array([1.0, 0.0, 0.0, 0.0]) if q_L is None else jnp.asarray(q_L, float)
    w_L = jnp.zeros(3) if w_L is None else jnp.asarray(w_L, float)
    return BodyState(s.x, s.v, s.q, s.w, s.x_L, s.v_L, q_L, w_L)

"""The Newton-Euler plant of n quadrotors and a point-mass load on pull-only cables.

    m_i xdd_i  = f_i R(q_i) e3 - m_i g e3 + T_i alpha_i + F_i      (`model:pos`, F_i external)
    dq_i/dt    = 1/2 q_i (x) [0, Omega_i]                           (`model:att`)
    J_i dOmega_i/dt + Omega_i x J_i Omega_i = tau_i                 (`model:ori`)
    m_L xdd_L  = -m_L g e3 - sum_i T_i alpha_i + F_L                (`model:load`)
    alpha_i    = (x_L - x_i) / |x_L - x_i|,  |x_L - x_i| <= L_i     (`model:restriction`, unilateral)

A cable is taut while it is at its length and its tension, found from the acceleration-level
constraint of all taut cables together (see ``_cables``), is positive; otherwise it is slack and
carries nothing. When a slack cable reaches its length with positive extension rate, the step
is cut at that instant (cubic Hermite event location), an inelastic impulse along the cables
removes the extension rate while conserving total linear momentum, and the rest of the step is
integrated. After every plant step the positions and velocities are projected back onto the
cable constraints (mass-weighted, so the centre of mass does not move) and the quaternions
are renormalised; the size of that correction is returned so drift can be reported.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._quaternion import body_z, qdot
from . import _transposable
from ._cables import PULL_ONLY, CableModel, colsum

Array = jax.Array
E3 = np.array([0.0, 0.0, 1.0])

_MAX_EVENTS = 4
_BISECT = 40


class State(NamedTuple):
    """Plant state (SI). Batched runs add leading axes.

    Attributes
    ----------
    x : Array
        (n, 3) UAV positions, m (world, z up)
    v : Array
        (n, 3) UAV velocities, m/s
    q : Array
        (n, 4) attitude quaternions [q0, q1, q2, q3], body to world
    w : Array
        (n, 3) body rates Omega_i, rad/s (body frame)
    x_L : Array
        (3,) load position, m
    v_L : Array
        (3,) load velocity, m/s
    """

    x: Array  # (n, 3) UAV positions, m (world, z up)
    v: Array  # (n, 3) UAV velocities, m/s
    q: Array  # (n, 4) attitude quaternions [q0, q1, q2, q3], body to world
    w: Array  # (n, 3) body rates Omega_i, rad/s (body frame)
    x_L: Array  # (3,) load position, m
    v_L: Array  # (3,) load velocity, m/s


@functools.partial(jax.tree_util.register_dataclass, data_fields=["m", "J", "L", "m_L", "g"],
                   meta_fields=["cable"])
@dataclasses.dataclass(frozen=True)
class Params:
    """Physical parameters. ``cable`` is static: a :class:`CableModel`, or the name of a
    registered one: ``"pull-only"`` (default, the physical cable) or ``"rigid"`` (a bilateral
    rod that may push, as the paper's analysis assumes).

    Attributes
    ----------
    m : Array
        (n,) UAV masses, kg
    J : Array
        (n, 3) inertia diagonals, kg m^2
    L : Array
        (n,) cable lengths, m
    m_L : Array
        () load mass, kg
    g : Array
        () gravity, m/s^2
    cable : CableModel
        the cable model (static): a CableModel, or a registered name
    """

    m: Array  # (n,) UAV masses, kg
    J: Array  # (n, 3) inertia diagonals, kg m^2
    L: Array  # (n,) cable lengths, m
    m_L: Array  # () load mass, kg
    g: Array  # () gravity, m/s^2
    cable: CableModel = PULL_ONLY

    def __post_init__(self):
        if isinstance(self.cable, str):
            from .._registry import CABLE_MODELS

            object.__setattr__(self, "cable", CABLE_MODELS.get(self.cable))

    @property
    def rigid(self) -> bool:
        """Whether the cables are bilateral rods."""
        return bool(self.cable.bilateral)


class Inputs(NamedTuple):
    """Actuator inputs and external forces, held constant over a plant step.

    Attributes
    ----------
    f : Array
        (n,) thrust along body z, N
    tau : Array
        (n, 3) body torques, N m
    F : Array
        (n, 3) external forces on the UAVs (world), N
    F_L : Array
        (3,) external force on the load (world), N
    """

    f: Array  # (n,) thrust along body z, N
    tau: Array  # (n, 3) body torques, N m
    F: Array  # (n, 3) external forces on the UAVs (world), N
    F_L: Array  # (3,) external force on the load (world), N


class StepInfo(NamedTuple):
    """What happened inside one call to :func:`step`.

    Attributes
    ----------
    tension : Array
        (n,) cable tensions at the start of the step, N
    impulse : Array
        (n,) cable impulses applied during the step, N s
    events : Array
        () number of located taut events
    correction : Array
        () largest position correction of the projection, m
    lcp_ok : Array
        () bool, every cable LCP converged
    event_limit : Array
        () bool, a crossing went unlocated (more events than the step resolves)
    """

    tension: Array  # (n,) cable tensions at the start of the step, N
    impulse: Array  # (n,) cable impulses applied during the step, N s
    events: Array  # () number of located taut events
    correction: Array  # () largest position correction of the projection, m
    lcp_ok: Array  # () bool, every cable LCP converged
    event_limit: Array  # () bool, a crossing went unlocated (more events than the step resolves)


def inputs(f, tau, F=None, F_L=None) -> Inputs:
    """Build :class:`Inputs` for one team, with zero external forces unless given.

    Parameters
    ----------
    f : array_like
        (n,) thrusts along body z, N.
    tau : array_like
        (n, 3) body torques, N m.
    F : array_like, optional
        (n, 3) external forces on the UAVs (world), N; default zero.
    F_L : array_like, optional
        (3,) external force on the load (world), N; default zero.
    """
    f = jnp.asarray(f, dtype=float)
    n = f.shape[0]
    F = jnp.zeros((n, 3)) if F is None else jnp.asarray(F, dtype=float)
    F_L = jnp.zeros(3) if F_L is None else jnp.asarray(F_L, dtype=float)
    return Inputs(f, jnp.asarray(tau, dtype=float), F, F_L)


def geometry(s: State):
    """Cable distances r (n,), unit directions alpha (n, 3), relative velocity (n, 3), extension rate (n,).

    Parameters
    ----------
    s : State
        The plant state (SI).
    """
    d = s.x_L - s.x
    r = jnp.linalg.norm(d, axis=-1)
    alpha = d / r[:, None]
    dv = s.v_L - s.v
    rdot = jnp.sum(alpha * dv, axis=-1)
    return r, alpha, dv, rdot


def at_length(s: State, p: Params):
    """Cables at their length (all of them for rigid cables). (n,) bool.

    Parameters
    ----------
    s : State
        The plant state (SI).
    p : Params
        The physical parameters, with the cable model.
    """
    r, *_ = geometry(s)
    return p.cable.at_length(r, p.L)


def free_accelerations(s: State, u: Inputs, p: Params):
    """UAV and load accelerations without cable forces: (n, 3), (3,)."""
    a0 = (u.f[:, None] * body_z(s.q) + u.F) / p.m[:, None] - p.g * E3
    aL0 = u.F_L / p.m_L - p.g * E3
    return a0, aL0


def tensions(s: State, u: Inputs, p: Params, K):
    """Cable tensions T (n,) for the candidate set K, and whether the LCP converged.

    Row i of the acceleration constraint is  rdd_i = alpha_i.(a_L0 - a_i0) + (|dv|^2 - rdot^2)/r - (M T)_i,
    and the LCP asks rdd <= 0, T >= 0, T . rdd = 0.

    Parameters
    ----------
    s : State
        The plant state (SI).
    u : Inputs
        Thrusts, torques and external forces, held over the step.
    p : Params
        The physical parameters, with the cable model.
    K : jax.Array
        (n,) bool: the candidate set, the cables that may carry tension (those at their length).
    """
    r, alpha, dv, rdot = geometry(s)
    a0, aL0 = free_accelerations(s, u, p)
    b = jnp.sum(alpha * (aL0 - a0), -1) + (jnp.sum(dv * dv, -1) - rdot**2) / r
    return p.cable.tensions(p.m, p.m_L, alpha, b, K)


def vector_field(s: State, u: Inputs, p: Params, K):
    """Time derivative of the state with the taut-candidate set K held fixed.

    Parameters
    ----------
    s : State
        The plant state (SI).
    u : Inputs
        Thrusts, torques and external forces, held over the step.
    p : Params
        The physical parameters, with the cable model.
    K : jax.Array
        (n,) bool: the candidate set, the cables that may carry tension (those at their length).
    """
    return _field(s, u, p, K)[0]


def _field(s: State, u: Inputs, p: Params, K):
    r, alpha, *_ = geometry(s)
    T, ok = tensions(s, u, p, K)
    a0, aL0 = free_accelerations(s, u, p)
    a = a0 + (T / p.m)[:, None] * alpha
    a_L = aL0 - colsum(T, alpha) / p.m_L
    Jw = p.J * s.w
    wdot = (u.tau - jnp.cross(s.w, Jw)) / p.J
    return State(s.v, a, qdot(s.q, s.w), wdot, s.v_L, a_L), T, ok


def _axpy(a, dx, x):
    return jax.tree_util.tree_map(lambda xi, di: xi + a * di, x, dx)


def rk4(s: State, u: Inputs, p: Params, K, h, *, with_tension: bool = False):
    """One classical Runge-Kutta step of length h (s) with K fixed.

    With ``with_tension`` also returns the tensions at the start of the step and whether
    every stage's LCP converged.

    Parameters
    ----------
    s : State
        The plant state (SI).
    u : Inputs
        Thrusts, torques and external forces, held over the step.
    p : Params
        The physical parameters, with the cable model.
    K : jax.Array
        (n,) bool: the candidate set, the cables that may carry tension (those at their length).
    h : float
        Step length, s.
    """
    return rk4_stages(_field, _axpy, s, u, p, K, h, with_tension=with_tension)


def rk4_stages(field, axpy, s, u, p, K, h, *, with_tension: bool = False):
    """The RK4 step of :func:`rk4` for a plant given by ``field(s, u, p, K) -> (ds/dt, T, ok)``
    and ``axpy(a, ds, s) -> s + a ds`` (the point-mass load here, the rigid body in
    :mod:`slung.dynamics._rigid`)."""
    # The four stages run in one loop, so the vector field (and its LCP) is compiled once, not
    # four times; the arithmetic is the same: x + h/6 (((k1 + 2 k2) + 2 k3) + k4).
    hs = jnp.array([0.0, 0.5, 0.5, 1.0]) * h
    ws = jnp.array([1.0, 2.0, 2.0, 1.0])

    def stage(i, c):
        acc, k, T0, ok = c
        k, T, o = field(axpy(hs[i], k, s), u, p, K)
        acc = jax.tree_util.tree_map(lambda a, b: jnp.where(i == 0, b, a + ws[i] * b), acc, k)
        return acc, k, jnp.where(i == 0, T, T0), ok & o

    zero = jax.tree_util.tree_map(jnp.zeros_like, s)
    acc, _, T0, ok = jax.lax.fori_loop(0, 4, stage, (zero, zero, jnp.zeros_like(p.L), jnp.array(True)))
    out = jax.tree_util.tree_map(lambda x, a: x + h / 6 * a, s, acc)
    return (out, T0, ok) if with_tension else out


def impulse(s: State, p: Params, K):
    """Inelastic cable impulses P (n,) on K that leave no cable extending; returns (state, P, ok).

    Velocity jumps: v_i += P_i alpha_i / m_i, v_L -= sum P_i alpha_i / m_L, so the total
    momentum sum m_i v_i + m_L v_L is unchanged.

    Parameters
    ----------
    s : State
        The plant state (SI).
    p : Params
        The physical parameters, with the cable model.
    K : jax.Array
        (n,) bool: the candidate set, the cables that may carry tension (those at their length).
    """
    _, alpha, _, rdot = geometry(s)
    P, ok = p.cable.impulse(p.m, p.m_L, alpha, rdot, K)
    dv, dv_L = _spread(P, alpha, p)
    return s._replace(v=s.v + dv, v_L=s.v_L - dv_L), P, ok


def _spread(z, alpha, p: Params):
    """What cable quantities z (n,) along alpha do to the UAVs (n, 3) and, with the opposite sign,
    to the load (3,): z_i alpha_i / m_i and sum z_i alpha_i / m_L."""
    return (z / p.m)[:, None] * alpha, colsum(z, alpha) / p.m_L


def _projected(s: State, x, x_L):
    """The largest position change from s to (x, x_L), and s's quaternions renormalised."""
    corr = jnp.maximum(jnp.max(jnp.abs(x - s.x)), jnp.max(jnp.abs(x_L - s.x_L)))
    return corr, s.q / jnp.linalg.norm(s.q, axis=-1, keepdims=True)


def project(s: State, p: Params, iters: int = 2):
    """Pull over-length cables back to L (mass-weighted), renormalise quaternions.

    Returns the projected state and the largest position change (m).

    Parameters
    ----------
    s : State
        The plant state (SI).
    p : Params
        The physical parameters, with the cable model.
    iters : int
        Projection passes.
    """
    K = jnp.ones(p.L.shape, bool)
    x, x_L = s.x, s.x_L
    for _ in range(iters):
        d = x_L - x
        r = jnp.linalg.norm(d, axis=-1)
        alpha = d / r[:, None]
        lam, _ = p.cable.projection(p.m, p.m_L, alpha, r - p.L, K)
        dx, dx_L = _spread(lam, alpha, p)
        x, x_L = x + dx, x_L - dx_L
    corr, q = _projected(s, x, x_L)
    return s._replace(x=x, x_L=x_L, q=q), corr


def settle(s: State, p: Params, iters: int = 2):
    """:func:`project` and then :func:`impulse` on the cables at length: ``(state, correction, P, ok)``.

    When the cable model solves its projection and impulse problems with its tension LCP (the
    built-in models do), the ``iters`` projection passes and the impulse run as one loop of
    ``iters + 1`` passes, so the compiled step holds one copy of that LCP instead of three
    (each copy lengthened the XLA compile; figures in benchmarks/README.md, *Behind the code*). The arithmetic is that of the two functions.

    Parameters
    ----------
    s : State
        The plant state (SI).
    p : Params
        The physical parameters, with the cable model.
    iters : int
        Projection passes before the impulse.
    """
    cable = type(p.cable)
    if cable.projection is not CableModel.projection or cable.impulse is not CableModel.impulse:
        s1, corr = project(s, p, iters)
        s1, P, ok = impulse(s1, p, at_length(s1, p))
        return s1, corr, P, ok

    def one(j, c):
        x, v, x_L, v_L, _, _ = c
        d = x_L - x
        r = jnp.linalg.norm(d, axis=-1)
        alpha = d / r[:, None]
        moving = j == iters  # the last pass is the impulse on the (projected) cables at length
        K = jnp.where(moving, p.cable.at_length(r, p.L), True)
        rhs = jnp.where(moving, jnp.sum(alpha * (v_L - v), axis=-1), r - p.L)
        z, ok = p.cable.tensions(p.m, p.m_L, alpha, rhs, K)
        dz, dzL = _spread(z, alpha, p)
        x, x_L = jnp.where(moving, x, x + dz), jnp.where(moving, x_L, x_L - dzL)
        v, v_L = jnp.where(moving, v + dz, v), jnp.where(moving, v_L - dzL, v_L)
        return x, v, x_L, v_L, z, ok

    x, v, x_L, v_L, P, ok = jax.lax.fori_loop(
        0, iters + 1, one, (s.x, s.v, s.x_L, s.v_L, jnp.zeros_like(p.L), jnp.array(True)))
    corr, q = _projected(s, x, x_L)
    return s._replace(x=x, v=v, x_L=x_L, v_L=v_L, q=q), corr, P, ok


def _hermite(x0, v0, x1, v1, th, h):
    h00 = 2 * th**3 - 3 * th**2 + 1
    h10 = th**3 - 2 * th**2 + th
    h01 = -2 * th**3 + 3 * th**2
    h11 = th**3 - th**2
    return h00 * x0 + h10 * h * v0 + h01 * x1 + h11 * h * v1


def _event_fraction(s0: State, s1: State, p: Params, slack, h, locate):
    """See :func:`_bisected_fraction`; its derivative is the implicit-function one (dth = -dg / g_th
    at the root), which a derivative through the bisection's comparisons (zero) would drop."""
    return _located(s0, s1, p.L, slack, jnp.asarray(h, float), locate)


@jax.custom_jvp
def _located(s0, s1, L, slack, h, locate):
    return _bisected_fraction(s0, s1, L, slack, h, locate)


def _gap_of(i, th, s0, s1, L, h):
    """r - L of cable i on the step's Hermite interpolant at fraction th."""
    x = _hermite(s0.x[i], s0.v[i], s1.x[i], s1.v[i], th, h)
    xL = _hermite(s0.x_L, s0.v_L, s1.x_L, s1.v_L, th, h)
    return jnp.linalg.norm(xL - x) - L[i]


@_located.defjvp
def _located_jvp(primals, tangents):
    s0, s1, L, slack, h, locate = primals
    ds0, ds1, dL, _, dh, _ = tangents
    th = _bisected_fraction(s0, s1, L, slack, h, locate)
    # the cable that reaches its length at th (the largest gap there)
    x = _hermite(s0.x, s0.v, s1.x, s1.v, th, h)
    xL = _hermite(s0.x_L, s0.v_L, s1.x_L, s1.v_L, th, h)
    i = jnp.argmax(jnp.where(slack, jnp.linalg.norm(xL - x, axis=-1) - L, -jnp.inf))
    _, g_th = jax.jvp(lambda t: _gap_of(i, t, s0, s1, L, h), (th,), (jnp.ones_like(th),))
    _, g_p = jax.jvp(lambda a, b, c, d: _gap_of(i, th, a, b, c, d), (s0, s1, L, h), (ds0, ds1, dL, dh))
    dth = jnp.where(locate & (g_th != 0), -g_p / jnp.where(g_th != 0, g_th, 1.0), 0.0)
    return th, dth


def _bisected_fraction(s0: State, s1: State, L, slack, h, locate):
    """Earliest fraction th in (0, 1] of the step at which a slack cable reaches its length.

    Bisects only when ``locate`` (otherwise th = 1). The bisection is a ``while_loop`` gated on
    ``locate`` rather than a ``lax.cond``: under ``vmap`` a cond becomes a select that runs the
    bisection for every lane at every step, whereas the loop runs only while some lane locates.
    """

    def gap(th):
        x = _hermite(s0.x, s0.v, s1.x, s1.v, th, h)
        xL = _hermite(s0.x_L, s0.v_L, s1.x_L, s1.v_L, th, h)
        r = jnp.linalg.norm(xL - x, axis=-1)
        return jnp.max(jnp.where(slack, r - L, -jnp.inf))

    def bis(c_):
        i, a, b = c_
        c = 0.5 * (a + b)
        hit = gap(c) >= 0
        return i + 1, jnp.where(hit, a, c), jnp.where(hit, c, b)

    _, _, th = jax.lax.while_loop(lambda c_: locate & (c_[0] < _BISECT), bis,
                                  (jnp.array(0), jnp.array(0.0), jnp.array(1.0)))
    return th


def _segment_done(c, settled, T, ok_t, th, locate, crossing):
    """The event loop's carry after one segment (see :func:`step`): a located crossing redoes the
    segment up to ``th`` of it; otherwise the projected, impulsed state ``settled`` is accepted.
    Element-wise, so any trailing axes (the lanes of ``_lanes.step``) broadcast."""
    s_, h_left, h_try, P_acc, ev, corr, ok, T0, it, missed = c
    s_acc, c_, P, ok_i = settled
    acc = ~locate
    h_left2 = jnp.where(acc, h_left - h_try, h_left)
    return (
        jax.tree_util.tree_map(lambda x, y: jnp.where(acc, x, y), s_acc, s_),
        h_left2,
        jnp.where(acc, h_left2, th * h_try),
        P_acc + jnp.where(acc, P, 0.0),
        ev + locate,
        jnp.maximum(corr, jnp.where(acc, c_, 0.0)),
        ok & ok_t & (ok_i | locate),
        jnp.where(it == 0, T, T0),
        it + 1,
        missed | (crossing & ~locate),
    )


def _segments_left(c, h):
    """Whether the event loop goes on: time left in the step, and fewer passes than its cap."""
    return (c[1] > 1e-12 * h) & (c[-2] < 2 * _MAX_EVENTS + 2)


def step(s: State, u: Inputs, p: Params, h) -> tuple[State, StepInfo]:
    """Advance the plant by h seconds with the inputs held, resolving cable events exactly.

    One loop body does every kind of segment, so the vector field is compiled once: a trial
    RK4 step over the time left; if a slack cable would pass its length, the crossing time is
    located on the step's cubic Hermite interpolant and the segment is redone up to it; an
    accepted segment is projected, and the cables at length receive the inelastic impulse.
    Without events the loop runs once.

    Parameters
    ----------
    s : State
        The plant state (SI).
    u : Inputs
        Thrusts, torques and external forces, held over the step.
    p : Params
        The physical parameters, with the cable model.
    h : float
        Step length, s.
    """
    return event_loop(s, u, p, h, at_length=at_length, rk4=rk4, distance=lambda s_, p_: geometry(s_)[0],
                      fraction=_event_fraction, settle=settle)


def event_loop(s, u, p, h, *, at_length, rk4, distance, fraction, settle):
    """The loop of :func:`step` for a plant given by its functions (the point-mass load here,
    the rigid body in :mod:`slung.dynamics._rigid`): ``at_length(s, p)`` the cables at their
    length, ``rk4(s, u, p, K, h, with_tension=True)`` a trial step, ``distance(s, p)`` (n,) the
    cables' end-to-end distances, ``fraction(s0, s1, p, slack, h, locate)`` the located crossing
    and ``settle(s, p)`` the projection and impulse. Returns (state, :class:`StepInfo`)."""
    n = p.L.shape[0]

    def body(c):
        s_, h_left, h_try, ev = c[0], c[1], c[2], c[4]
        K = at_length(s_, p)
        tr, T, ok_t = rk4(s_, u, p, K, h_try, with_tension=True)
        r1 = distance(tr, p)
        slack = ~K
        full = h_try >= h_left
        crossing = jnp.any(slack & (r1 > p.L)) & full
        locate = crossing & (ev < _MAX_EVENTS)
        th = fraction(s_, tr, p, slack, h_try, locate)
        return _segment_done(c, settle(tr, p), T, ok_t, th, locate, crossing)

    h = jnp.asarray(h, float)
    init = (s, h, h, jnp.zeros(n), jnp.array(0), jnp.array(0.0), jnp.array(True), jnp.zeros(n), jnp.array(0),
            jnp.array(False))
    if _transposable.on():  # reverse mode: the fixed cap of passes, each one run only when needed
        out = jax.lax.fori_loop(0, 2 * _MAX_EVENTS + 2,
                                lambda _, c: jax.lax.cond(_segments_left(c, h), body, lambda c_: c_, c), init)
    else:
        out = jax.lax.while_loop(lambda c: _segments_left(c, h), body, init)
    s1, h_left, _, P, ev, corr, ok, T0, _, missed = out
    # Time left over when the loop's cap is reached is time the step did not resolve.
    return s1, StepInfo(T0, P, ev, corr, ok, missed | (h_left > 1e-12 * h))


def energy(s: State, p: Params, include_uav_potential: bool = True):
    """Kinetic plus gravitational potential energy (J).

    Parameters
    ----------
    s : State
        The plant state (SI).
    p : Params
        The physical parameters, with the cable model.
    include_uav_potential : bool
        Include the UAVs' gravitational potential (the load's is always in).
    """
    ke = 0.5 * jnp.sum(p.m * jnp.sum(s.v**2, -1)) + 0.5 * p.m_L * jnp.sum(s.v_L**2)
    ke = ke + 0.5 * jnp.sum(p.J * s.w**2)
    pe = p.m_L * p.g * s.x_L[2]
    if include_uav_potential:
        pe = pe + jnp.sum(p.m * p.g * s.x[:, 2])
    return ke + pe


def momentum(s: State, p: Params):
    """Total linear momentum (kg m/s), shape (3,).

    Parameters
    ----------
    s : State
        The plant state (SI).
    p : Params
        The physical parameters, with the cable model.
    """
    return jnp.sum(p.m[:, None] * s.v, 0) + p.m_L * s.v_L

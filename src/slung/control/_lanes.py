"""The paper's hierarchical controller for a batch of trials laid out with the lane index last.

The layers of :mod:`._hierarchical` (load law, allocation with its two forward-mode
derivatives, UAV law, the opt-in team force observer, desired attitude and rate, the quaternion
attitude law), line for line, on arrays whose last axis is the lane: ``state.x`` (n, 3, B),
``ref`` (5, 3, B), gains (3, B) and (n, 3, B), masses (n, B) and (B,), the observer's state
(3, B) and (B,). Batched programs run it through the batching rule of :func:`lane_last` (see
``slung.sim._batching``), because ``vmap`` puts the lanes first, where XLA's CPU code does not
vectorise across them. Each lane equals the ``vmap``-ed controller to rounding
(``tests/test_lanes.py``, ``tests/test_lanes_observer.py``).

Only the built-in composition has this form (:func:`supports`): :class:`Hierarchical` with
its own load and UAV layers, the ``paper`` or ``min-norm`` allocation on every agent, and the
:class:`QuaternionAttitude` law with the controller's gains. Any other controller or layer runs
under ``vmap``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .. import allocation as _alloc
from ..dynamics import Inputs
from ..dynamics._lanes import all_finite, solve3
from ..plugins import Allocation, FunctionAllocation
from ._hierarchical import (ControlOut, Hierarchical, Memory, PaperSignals, QuaternionAttitude, load_law,
                            uav_law)

E3 = np.array([0.0, 0.0, 1.0])[:, None]  # (3, 1): broadcasts over lanes


def supports(controller) -> bool:
    """Whether ``controller`` (static, as a run builds it) has the lane-last form here."""
    return (type(controller) is Hierarchical and controller.load is load_law and controller.uav is uav_law
            and _lane_allocation(controller.allocate) is not None
            and type(controller.attitude) is QuaternionAttitude)


def paper(F, team):
    """``allocation.paper``: F (3, B), team.a (n, 3, B) -> t (n, 3, B)."""
    n = team.a.shape[0]
    fixed = (team.m_L * team.g / n) * team.a
    is_last = (jnp.arange(n) == n - 1)[:, None, None]
    rest = F - jnp.sum(jnp.where(is_last, 0.0, fixed), axis=0)
    return jnp.where(is_last, rest[None], fixed)


def min_norm(F, team):
    """``allocation.min_norm`` on every agent: F (3, B), team.a (n, 3, B) -> t (n, 3, B)."""
    a = team.a
    aa = a[:, :, None] * a[:, None, :]
    Winv = (jnp.eye(3)[:, :, None] - aa) / team.weight + aa
    lam = solve3(jnp.sum(Winv, axis=0), F)
    return jnp.sum(Winv * lam[None, None], axis=2)


_ALLOCATIONS = {FunctionAllocation(_alloc.paper): paper, FunctionAllocation(_alloc.min_norm): min_norm}


def _lane_allocation(allocate):
    """The lane-last form of a built-in allocation (given as its function or wrapped by
    :class:`slung.plugins.FunctionAllocation`), else None."""
    if callable(allocate) and not isinstance(allocate, Allocation):
        allocate = FunctionAllocation(allocate)
    try:
        return _ALLOCATIONS.get(allocate)
    except TypeError:  # an unhashable allocation is not a built-in one
        return None


def _qmul(p, q):
    p0, pv = p[:, :1], p[:, 1:]
    q0, qv = q[:, :1], q[:, 1:]
    s = p0 * q0 - jnp.sum(pv * qv, axis=1, keepdims=True)
    v = p0 * qv + q0 * pv + jnp.cross(pv, qv, axis=1)
    return jnp.concatenate([s, v], axis=1)


def _rotmat(q):
    q0, q1, q2, q3 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = [
        [1 - 2 * (q2**2 + q3**2), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
        [2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1**2 + q3**2), 2 * (q2 * q3 - q0 * q1)],
        [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1**2 + q2**2)],
    ]
    return jnp.stack([jnp.stack(row, axis=1) for row in r], axis=1)  # (n, 3, 3, B)


def _normalize_rows(t):
    return t / jnp.sqrt(jnp.sum(t * t, axis=1, keepdims=True))


def control(ctrl: Hierarchical, t, s, ref, p, mem: Memory, *, finite: bool = False):
    """One control period of ``ctrl`` (see :meth:`Hierarchical.__call__`), lanes last.

    ``finite``: also return (B,) whether every value of the :class:`ControlOut` is finite,
    ``((u, memory, out), finite)``. The error state ``chi`` is checked through the parts it
    joins (the same answer): a program that keeps no rows then never builds it (its join,
    lane-last, was a tenth of a lane's step; figures in benchmarks/README.md).
    """
    n = p.m.shape[0]
    g = p.gains
    ga = g if p.attitude is None else p.attitude  # the attitude law's gains
    sign = {"consistent": 1.0, "printed": -1.0}[ctrl.load_sign]
    # Layer 1: the load law with two model derivatives (load_law)
    x_Ld, v_Ld, a_Ld, j_Ld, s_Ld = ref
    e, de = s.x_L - x_Ld, s.v_L - v_Ld
    nu_L = -g.kpL * e - g.kdL * de - g.kiL * mem.int_eL
    dde = nu_L / p.m_L
    dnu_L = -g.kpL * de - g.kdL * dde - g.kiL * e
    ddde = dnu_L / p.m_L
    ddnu_L = -g.kpL * dde - g.kdL * ddde - g.kiL * de
    u_L = sign * (p.m_L * (p.g * E3 + a_Ld) + nu_L)
    du_L = sign * (p.m_L * j_Ld + dnu_L)
    ddu_L = sign * (p.m_L * s_Ld + ddnu_L)

    # Layer 2: the allocation and the desired directions, each with two derivatives (allocation_layer)
    allocate = _lane_allocation(ctrl.allocate)
    split = lambda F: allocate(F, p.team)  # noqa: E731
    split_d = lambda F, dF: jax.jvp(split, (F,), (dF,))  # noqa: E731
    (t_d, dt_d), (_, ddt_d) = jax.jvp(split_d, (-u_L, -du_L), (-du_L, -ddu_L))
    direction_d = lambda tt, dtt: jax.jvp(_normalize_rows, (tt,), (dtt,))  # noqa: E731
    (alpha_d, dalpha_d), (_, ddalpha_d) = jax.jvp(direction_d, (t_d, dt_d), (dt_d, ddt_d))

    # Layer 3: the UAV law (uav_law)
    L = p.L[:, None]
    x_id = x_Ld - L * alpha_d
    v_id = v_Ld - L * dalpha_d
    e_i, de_i = s.x - x_id, s.v - v_id
    de_nu = de_i if ctrl.alpha_rate_term else s.v - v_Ld
    m = p.m[:, None]
    nu_i = -g.kp * e_i - g.kd * de_nu - g.ki * mem.int_e
    a_id = a_Ld - L * ddalpha_d
    u_i = m * (p.g * E3 + (a_Ld if ctrl.feedforward == "load" else a_id)) - t_d + nu_i
    du_ff = m * j_Ld
    if p.drag is not None:  # rotor drag at the desired velocity, and its rate along a_id (uav_law)
        R = _rotmat(s.q)
        u_i = u_i + jnp.einsum("nijb,njb,nkjb,nkb->nib", R, p.drag, R, v_id)
        du_ff = du_ff + jnp.einsum("nijb,njb,nkjb,nkb->nib", R, p.drag, R, a_id)
    if (ctrl.feedforward == "load") == ctrl.alpha_rate_term:
        dde_i = nu_i / m + L * ddalpha_d if ctrl.alpha_rate_term else nu_i / m - L * ddalpha_d
    else:
        dde_i = nu_i / m
    du_i = du_ff - dt_d - g.kp * de_i - g.kd * dde_i - g.ki * e_i
    if ctrl.observer > 0:  # the team force observer (Hierarchical.__call__): f_hat = w_o (P - xi)
        M = jnp.sum(p.m, axis=0) + p.m_L
        P = jnp.sum(m * s.v, axis=0) + p.m_L * s.v_L
        xi = jnp.where(mem.started > 0, mem.xi, P)
        f_hat = ctrl.observer * (P - xi)
        u_i = u_i - (p.m / jnp.sum(p.m, axis=0))[:, None] * jnp.clip(f_hat, -p.observer_limit, p.observer_limit)

    # Thrust, desired attitude and rate, the attitude law (Hierarchical.__call__, attitude_torque)
    f_d = jnp.sqrt(jnp.sum(u_i * u_i, axis=1))
    u_hat = u_i / f_d[:, None]
    du_hat = (du_i - u_hat * jnp.sum(u_hat * du_i, axis=1, keepdims=True)) / f_d[:, None]
    u1, u2, u3 = u_hat[:, 0], u_hat[:, 1], u_hat[:, 2]
    d1, d2, d3 = du_hat[:, 0], du_hat[:, 1], du_hat[:, 2]
    c = jnp.sqrt(2 * u3 + 2)
    q_d = jnp.stack([0.5 * c, -u2 / c, u1 / c, jnp.zeros_like(c)], axis=1)
    w_d = jnp.stack([-d2 + d3 * u2 / (u3 + 1), d1 - d3 * u1 / (u3 + 1), (u2 * d1 - u1 * d2) / (u3 + 1)], axis=1)
    q_e = _qmul(q_d * jnp.array([1.0, -1.0, -1.0, -1.0])[:, None], s.q)
    q_e = jnp.where(q_e[:, :1] < 0, -q_e, q_e)
    w_ref = w_d
    if ctrl.attitude.rate_error == "frame-consistent":
        w_ref = jnp.sum(_rotmat(q_e) * w_d[:, :, None], axis=1)  # R_e' Omega_d
    sl = (s.w - w_ref) + ga.rho * q_e[:, 1:]
    tau = -ga.Kd * sl - ga.beta * jnp.clip(ga.gamma * sl, -1.0, 1.0)

    B = p.m_L.shape
    chi = jnp.concatenate([jnp.stack([mem.int_eL, e, de]),
                           jnp.stack([mem.int_e, e_i, de_i], 1).reshape((3 * n, 3) + B)]).reshape((-1,) + B)
    new_mem = Memory(mem.int_eL + p.dt * e, mem.int_e + p.dt * e_i)
    if p.int_limits is not None:  # anti-windup (the hardware gain set), as in Hierarchical.__call__
        lim_L, lim_u = p.int_limits
        new_mem = Memory(jnp.clip(new_mem.int_eL, -lim_L, lim_L), jnp.clip(new_mem.int_e, -lim_u, lim_u))
    if ctrl.observer > 0:  # dxi/dt = sum_i (u_i - u_drag,i) - M g e3 + f_hat, with the thrust as commanded
        R = _rotmat(s.q)
        U = jnp.sum(f_d[:, None] * R[:, :, 2], axis=0)
        if p.drag is not None:
            U = U - jnp.sum(jnp.einsum("nijb,njb,nkjb,nkb->nib", R, p.drag, R, v_id), axis=0)
        new_mem = new_mem._replace(xi=xi + p.dt * (U - M * p.g * E3 + f_hat), started=jnp.ones_like(mem.started))
    u = Inputs(f_d, tau, jnp.zeros((n, 3) + B), jnp.zeros((3,) + B))
    extra = PaperSignals(dalpha_d, ddalpha_d, v_id, u_i, q_d, w_d, chi, jnp.zeros(B))
    res = u, new_mem, ControlOut(x_Ld, x_id, t_d, extra)
    if not finite:
        return res
    parts = (x_Ld, x_id, t_d, extra._replace(chi=(mem.int_eL, e, de, mem.int_e, e_i, de_i)))
    return res, all_finite(parts)

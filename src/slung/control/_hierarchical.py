"""The paper's hierarchical controller: load virtual control -> tension allocation ->
UAV position control -> quaternion attitude control.

Signature (one pure call per control period):

    controller(t, state, reference, params, memory) -> (inputs, memory, aux)

Departures from the printed paper (see PAPER_NOTES):
* erratum 1: the load law is u_L = m_L (g e3 + ddx_Ld) + nu_L, the sign consistent with
  `virtual:load` and `model:load`; the printed `control:uL` is kept as ``load_sign="printed"``
  for comparison (it asks the cables to push, and the load falls);
* erratum 3: `omegad` is written with the desired thrust direction hat-u_id throughout, and
  its third component takes the sign that matches `qdxy` (the printed sign is reversed);
* erratum 4: Omega_e = Omega - Omega_d as printed by default; ``rate_error="frame-consistent"``
  uses Omega - R_e' Omega_d;
* erratum 6: the attitude error takes the short way round (q_e0 >= 0).

Derivatives inside the controller (dalpha_id, ddalpha_id and d/dt hat-u_id) never use a
measured acceleration, which would close an algebraic loop through the current thrust.
They are propagated in forward mode through the closed-loop *design model* of each layer:
    load:  ddx_e  = nu_L / m_L                      (the load loop with zeta_L = 0)
    UAV :  ddx_ei = nu_i / m_i + L_i ddalpha_id      (the UAV loop with zeta_i = zeta_Li = 0)
so every derivative is a function of the measured state, the reference and the controller
memory only.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from .._quaternion import qconj, qmul, rotmat
from ..allocation import Team
from ..dynamics import Inputs, State

E3 = jnp.array([0.0, 0.0, 1.0])


class Gains(NamedTuple):
    """Controller gains (diagonals, per axis). Defaults are the paper's Table."""

    kpL: jax.Array  # (3,) N/m
    kdL: jax.Array  # (3,) N s/m
    kiL: jax.Array  # (3,) N/(m s)
    kp: jax.Array  # (n, 3) N/m
    kd: jax.Array  # (n, 3) N s/m
    ki: jax.Array  # (n, 3) N/(m s)
    rho: jax.Array  # (n, 3) 1/s
    Kd: jax.Array  # (n, 3) N m s/rad
    beta: jax.Array  # (n, 3) N m
    gamma: jax.Array  # (n, 3) s/rad


class ControlParams(NamedTuple):
    gains: Gains
    m: jax.Array  # (n,) UAV masses used by the controller, kg
    L: jax.Array  # (n,) cable lengths, m
    m_L: jax.Array  # () load mass, kg
    g: jax.Array  # () m/s^2
    team: Team  # allocation data
    dt: jax.Array  # () control period, s (integrators)
    ref: object  # parameters of the reference function (a pytree)


class Memory(NamedTuple):
    """Controller state: the PID integrals."""

    int_eL: jax.Array  # (3,) int x_e dt, m s
    int_e: jax.Array  # (n, 3) int x_ei dt, m s


class Aux(NamedTuple):
    """Signals the controller computed, for logging and certification."""

    x_Ld: jax.Array  # (3,) desired load position, m
    x_id: jax.Array  # (n, 3) desired UAV positions, m
    t_d: jax.Array  # (n, 3) desired cable forces T_id alpha_id, N
    T_d: jax.Array  # (n,) desired tensions, N
    dalpha_d: jax.Array  # (n, 3) model time derivative of alpha_id, 1/s
    ddalpha_d: jax.Array  # (n, 3) model second derivative of alpha_id, 1/s^2
    v_id: jax.Array  # (n, 3) desired UAV velocities, m/s
    u_d: jax.Array  # (n, 3) virtual controls u_id = f_id R_id e3, N
    q_d: jax.Array  # (n, 4) desired attitudes
    w_d: jax.Array  # (n, 3) desired body rates, rad/s
    chi: jax.Array  # (9 (n + 1),) error state [int x_e, x_e, dx_e, int x_e1, x_e1, dx_e1, ...]


def zero_memory(n: int) -> Memory:
    """Controller memory at t = 0 for n agents: every PID integral zero."""
    return Memory(jnp.zeros(3), jnp.zeros((n, 3)))


def _normalize_rows(t):
    return t / jnp.linalg.norm(t, axis=-1, keepdims=True)


def desired_attitude(u_hat):
    """Minimal-tilt quaternion taking e3 to hat-u_id, zero rotation about e3 (`qdxy`)."""
    c = jnp.sqrt(2 * u_hat[..., 2] + 2)
    return jnp.stack([0.5 * c, -u_hat[..., 1] / c, u_hat[..., 0] / c, jnp.zeros_like(c)], -1)


def desired_rate(u_hat, du_hat):
    """Omega_id from hat-u_id and its time derivative (`omegad`, erratum 3 applied).

    Departs from the printed `omegad` in the sign of the third component: the body rate of
    the quaternion `qdxy`, Omega_d = 2 vec(q_d* (x) dq_d/dt), has
    Omega_d3 = (u2 du1 - u1 du2) / (u3 + 1); the printed (u1 du2 - u2 du1) / (u3 + 1) is its
    negative (checked against finite differences in the tests).
    """
    u1, u2, u3 = u_hat[..., 0], u_hat[..., 1], u_hat[..., 2]
    d1, d2, d3 = du_hat[..., 0], du_hat[..., 1], du_hat[..., 2]
    return jnp.stack(
        [
            -d2 + d3 * u2 / (u3 + 1),
            d1 - d3 * u1 / (u3 + 1),
            (u2 * d1 - u1 * d2) / (u3 + 1),
        ],
        -1,
    )


def attitude_torque(q, w, q_d, w_d, g: Gains, rate_error: str = "paper"):
    """Sliding-surface attitude law `control:attitude`: tau = -K_d s - beta sat(gamma s)."""
    q_e = qmul(qconj(q_d), q)
    q_e = jnp.where(q_e[..., :1] < 0, -q_e, q_e)  # erratum 6: short way round
    if rate_error == "frame-consistent":
        w_d = jnp.einsum("...ji,...j->...i", rotmat(q_e), w_d)  # R_e' Omega_d
    s = (w - w_d) + g.rho * q_e[..., 1:]
    return -g.Kd * s - g.beta * jnp.clip(g.gamma * s, -1.0, 1.0)


def make_controller(
    reference: Callable,
    allocate: Callable,
    *,
    load_sign: str = "consistent",
    rate_error: str = "paper",
):
    """Assemble the controller for a reference ``(t, params.ref) -> x_Ld`` and an allocation.

    Returns ``controller(t, state, params, memory) -> (Inputs, Memory, Aux)``, a pure function
    suitable for ``jit``/``vmap``. ``load_sign`` is ``"consistent"`` (erratum 1) or ``"printed"``.
    """
    from ..reference import derivatives

    sign = {"consistent": 1.0, "printed": -1.0}[load_sign]

    def controller(t, s: State, p: ControlParams, mem: Memory, accel: dict | None = None):
        """One control period. ``accel`` (tests only) replaces the design-model accelerations
        with given ones: ``{"a_L": (3,), "j_L": (3,), "a": (n, 3)}`` (load acceleration and
        jerk, UAV accelerations)."""
        g = p.gains
        n = p.m.shape[0]
        xd = derivatives(lambda tt: reference(tt, p.ref), t, 4)  # x_Ld .. 4th derivative, (5, 3)
        x_Ld, v_Ld, a_Ld, j_Ld, s_Ld = xd

        # Load virtual control (`virtual:load`, `control:uL`, erratum 1).
        e, de = s.x_L - x_Ld, s.v_L - v_Ld
        nu_L = -g.kpL * e - g.kdL * de - g.kiL * mem.int_eL
        dde = nu_L / p.m_L if accel is None else accel["a_L"] - a_Ld  # design model of the load loop
        dnu_L = -g.kpL * de - g.kdL * dde - g.kiL * e
        ddde = dnu_L / p.m_L if accel is None else accel["j_L"] - j_Ld
        ddnu_L = -g.kpL * dde - g.kdL * ddde - g.kiL * de
        u_L = sign * (p.m_L * (p.g * E3 + a_Ld) + nu_L)
        du_L = sign * (p.m_L * j_Ld + dnu_L)
        ddu_L = sign * (p.m_L * s_Ld + ddnu_L)

        # Allocation F = -u_L -> t_i = T_id alpha_id, with two forward-mode derivatives.
        def split(F):
            return allocate(F, p.team)

        def split_d(F, dF):
            return jax.jvp(split, (F,), (dF,))

        (t_d, dt_d), (_, ddt_d) = jax.jvp(split_d, (-u_L, -du_L), (-du_L, -ddu_L))
        T_d = jnp.linalg.norm(t_d, axis=-1)

        def direction(tt):
            return _normalize_rows(tt)

        def direction_d(tt, dtt):
            return jax.jvp(direction, (tt,), (dtt,))

        (alpha_d, dalpha_d), (_, ddalpha_d) = jax.jvp(direction_d, (t_d, dt_d), (dt_d, ddt_d))

        # UAV position control (`xid`, `control:ui`).
        L = p.L[:, None]
        x_id = x_Ld - L * alpha_d
        v_id = v_Ld - L * dalpha_d
        e_i, de_i = s.x - x_id, s.v - v_id
        m = p.m[:, None]
        nu_i = -g.kp * e_i - g.kd * de_i - g.ki * mem.int_e
        u_i = m * (p.g * E3 + a_Ld) - t_d + nu_i
        a_id = a_Ld - L * ddalpha_d
        dde_i = nu_i / m + L * ddalpha_d if accel is None else accel["a"] - a_id  # design model
        du_i = m * j_Ld - dt_d - g.kp * de_i - g.kd * dde_i - g.ki * e_i

        # Thrust and desired attitude (`ud`, `qdxy`, `omegad`).
        f_d = jnp.linalg.norm(u_i, axis=-1)
        u_hat = u_i / f_d[:, None]
        du_hat = (du_i - u_hat * jnp.sum(u_hat * du_i, -1, keepdims=True)) / f_d[:, None]
        q_d = desired_attitude(u_hat)
        w_d = desired_rate(u_hat, du_hat)
        tau = attitude_torque(s.q, s.w, q_d, w_d, g, rate_error)

        chi = jnp.concatenate(
            [jnp.stack([mem.int_eL, e, de]), jnp.stack([mem.int_e, e_i, de_i], 1).reshape(3 * n, 3)]
        ).reshape(-1)
        new_mem = Memory(mem.int_eL + p.dt * e, mem.int_e + p.dt * e_i)
        u = Inputs(f_d, tau, jnp.zeros((n, 3)), jnp.zeros(3))
        aux = Aux(x_Ld, x_id, t_d, T_d, dalpha_d, ddalpha_d, v_id, u_i, q_d, w_d, chi)
        return u, new_mem, aux

    return controller

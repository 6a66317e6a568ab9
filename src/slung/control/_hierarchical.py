"""The paper's hierarchical controller, as four named pure layers composed by :class:`Hierarchical`:

1. :func:`load_law`: the load's virtual control u_L with integral action (`virtual:load`, `control:uL`);
2. :func:`allocation_layer`: the split of -u_L into T_id alpha_id (any allocation, `eq:t1`..`eq:t3`
   by default) and the desired cable directions alpha_id with two model time derivatives;
3. :func:`uav_law`: UAV position control, x_id = x_Ld - L_i alpha_id (`xid`) gives u_id (`control:ui`);
4. an attitude law (`control:attitude` by default, :class:`QuaternionAttitude`), fed with q_id
   (`qdxy`) and Omega_id (`omegad`).

Each layer can be swapped alone: ``Hierarchical(allocate=..., attitude=..., load=..., uav=...)``.

The controller protocol (what :func:`slung.simulate` accepts as ``controller=``)::

    controller(t, state, ref, params, memory) -> (Inputs, memory, ControlOut)

``t`` () s; ``state`` a :class:`slung.dynamics.State`; ``ref`` (5, 3): x_Ld and its first four
time derivatives (m, m/s, ..., m/s^4); ``params`` and ``memory`` are pytrees. Optional hooks:
``init(scenario, plant) -> (params, memory)`` (host side, once per run; without it a plain function
receives :func:`paper_params` and :func:`zero_memory`) and ``specialise(scenario, allocate=...,
attitude=...) -> controller`` (receives the layers the scenario names). ``ControlOut`` holds what
every controller logs; ``ControlOut.extra`` is the controller's own typed signals.

Departures from the printed paper (see PAPER_NOTES):
* erratum 1: the load law is u_L = m_L (g e3 + ddx_Ld) + nu_L, the sign consistent with
  `virtual:load` and `model:load`; the printed `control:uL` is ``controller.load_sign = "printed"``
  (it asks the cables to push, and the load falls);
* erratum 3: `omegad` is written with the desired thrust direction hat-u_id throughout, and it is
  the body-frame rate 2 vec(q_d* (x) dq_d); the printed vector is the world-frame rate
  2 vec(dq_d (x) q_d*) = R_d Omega_d, whose third component has the opposite sign;
* erratum 4: Omega_e = Omega - Omega_d as printed by default; ``rate_error="frame-consistent"``
  uses Omega - R_e' Omega_d;
* erratum 6: the attitude error takes the short way round (q_e0 >= 0).

``gains.uav.alpha_rate_term = false`` drops the printed -k_d L_i dalpha_id term from nu_i (the
rate error becomes dx_i - dx_Ld); x_id, v_id and the logged error state keep it.

Derivatives inside the controller (dalpha_id, ddalpha_id and d/dt hat-u_id) never use a
measured acceleration, which would close an algebraic loop through the current thrust.
They are propagated in forward mode through the closed-loop *design model* of each layer:
    load:  ddx_e  = nu_L / m_L                      (the load loop with zeta_L = 0)
    UAV :  ddx_ei = nu_i / m_i + L_i ddalpha_id      (the UAV loop with zeta_i = zeta_Li = 0)
so every derivative is a function of the measured state, the reference and the controller
memory only.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._quaternion import body_z, qconj, qmul, rotmat
from ..allocation import Team
from ..dynamics import Inputs, State
from ..plugins import Allocation, AttitudeLaw, Controller, adapt

E3 = np.array([0.0, 0.0, 1.0])


class Gains(NamedTuple):
    """Controller gains (diagonals, per axis). Defaults are the paper's Table.

    Attributes
    ----------
    kpL : jax.Array
        (3,) N/m
    kdL : jax.Array
        (3,) N s/m
    kiL : jax.Array
        (3,) N/(m s)
    kp : jax.Array
        (n, 3) N/m
    kd : jax.Array
        (n, 3) N s/m
    ki : jax.Array
        (n, 3) N/(m s)
    rho : jax.Array
        (n, 3) 1/s
    Kd : jax.Array
        (n, 3) N m s/rad
    beta : jax.Array
        (n, 3) N m
    gamma : jax.Array
        (n, 3) s/rad
    """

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
    """Per-run data of the hierarchical controller (a pytree; every leaf can be batched).

    Attributes
    ----------
    gains : Gains
        the controller's gains
    m : jax.Array
        (n,) UAV masses used by the controller, kg
    L : jax.Array
        (n,) cable lengths, m
    J : jax.Array
        (n, 3) inertia diagonals, kg m^2 (for attitude laws that use them)
    m_L : jax.Array
        () load mass, kg
    g : jax.Array
        () m/s^2
    team : Team
        allocation data
    dt : jax.Array
        () control period, s (integrators)
    attitude : Any
        parameters of a custom attitude law (None: the law receives ``gains``)
    int_limits : Any
        anti-windup bounds of the integrals (load (3,), UAVs (n, 3)), m s; None: no clamp (the
        printed gains), set by the hardware gain set
    drag : Any
        (n, 3) body-frame rotor drag diagonals the controller compensates, N s/m
        (``gains.uav.drag_feedforward``); None: no drag feed-forward
    observer_limit : Any
        (3,) bound on the force the team force observer feeds forward, N; None without it
    """

    gains: Gains
    m: jax.Array  # (n,) UAV masses used by the controller, kg
    L: jax.Array  # (n,) cable lengths, m
    J: jax.Array  # (n, 3) inertia diagonals, kg m^2 (for attitude laws that use them)
    m_L: jax.Array  # () load mass, kg
    g: jax.Array  # () m/s^2
    team: Team  # allocation data
    dt: jax.Array  # () control period, s (integrators)
    attitude: Any = None  # parameters of a custom attitude law (None: the law receives ``gains``)
    int_limits: Any = None  # anti-windup bounds (load (3,), UAVs (n, 3)) of the integrals, m s (None: no clamp)
    drag: Any = None  # (n, 3) body-frame rotor drag diagonals compensated, N s/m (None: no drag feed-forward)
    observer_limit: Any = None  # (3,) bound on the team force observer's output, N (None: no observer)


class Memory(NamedTuple):
    """Controller state: the PID integrals.

    Attributes
    ----------
    int_eL : jax.Array
        (3,) int x_e dt, m s
    int_e : jax.Array
        (n, 3) int x_ei dt, m s
    xi : Any
        (3,) the team force observer's integral, N s (``gains.uav.observer``); None without it
    started : Any
        () 1 once ``xi`` holds the team's momentum; None without the observer
    """

    int_eL: jax.Array  # (3,) int x_e dt, m s
    int_e: jax.Array  # (n, 3) int x_ei dt, m s
    xi: Any = None  # (3,) observer integral, N s (None: no observer)
    started: Any = None  # () 1 once xi holds the team's momentum


class ControlOut(NamedTuple):
    """What every controller reports each control period (logged, and used by the metrics).

    Attributes
    ----------
    x_Ld : jax.Array
        (3,) desired load position, m
    x_id : jax.Array
        (n, 3) desired UAV positions, m
    t_d : jax.Array
        (n, 3) desired cable forces T_id alpha_id, N
    extra : Any
        the controller's own signals (a pytree of arrays), logged as they are
    """

    x_Ld: jax.Array  # (3,) desired load position, m
    x_id: jax.Array  # (n, 3) desired UAV positions, m
    t_d: jax.Array  # (n, 3) desired cable forces T_id alpha_id, N
    extra: Any = ()  # the controller's own signals (a pytree of arrays), logged as they are


class PaperSignals(NamedTuple):
    """The hierarchical controller's own signals (``ControlOut.extra``), used by certification.

    Attributes
    ----------
    dalpha_d : jax.Array
        (n, 3) model time derivative of alpha_id, 1/s
    ddalpha_d : jax.Array
        (n, 3) model second derivative of alpha_id, 1/s^2
    v_id : jax.Array
        (n, 3) desired UAV velocities, m/s
    u_d : jax.Array
        (n, 3) virtual controls u_id = f_id R_id e3, N
    q_d : jax.Array
        (n, 4) desired attitudes
    w_d : jax.Array
        (n, 3) desired body rates, rad/s
    chi : jax.Array
        (9 (n + 1),) error state [int x_e, x_e, dx_e, int x_e1, x_e1, dx_e1, ...]
    alloc_infeasible : Any
        () 1.0 when the allocation's constraints were infeasible
    """

    dalpha_d: jax.Array  # (n, 3) model time derivative of alpha_id, 1/s
    ddalpha_d: jax.Array  # (n, 3) model second derivative of alpha_id, 1/s^2
    v_id: jax.Array  # (n, 3) desired UAV velocities, m/s
    u_d: jax.Array  # (n, 3) virtual controls u_id = f_id R_id e3, N
    q_d: jax.Array  # (n, 4) desired attitudes
    w_d: jax.Array  # (n, 3) desired body rates, rad/s
    chi: jax.Array  # (9 (n + 1),) error state [int x_e, x_e, dx_e, int x_e1, x_e1, dx_e1, ...]
    alloc_infeasible: Any = 0.0  # () 1.0 when the allocation's constraints were infeasible


class LoadOut(NamedTuple):
    """Output of :func:`load_law`.

    Attributes
    ----------
    u_L : jax.Array
        (3,) load virtual control, N
    du_L : jax.Array
        (3,) its model time derivative, N/s
    ddu_L : jax.Array
        (3,) its model second derivative, N/s^2
    e : jax.Array
        (3,) load position error x_L - x_Ld, m
    de : jax.Array
        (3,) load velocity error, m/s
    """

    u_L: jax.Array  # (3,) load virtual control, N
    du_L: jax.Array  # (3,) its model time derivative, N/s
    ddu_L: jax.Array  # (3,) its model second derivative, N/s^2
    e: jax.Array  # (3,) load position error x_L - x_Ld, m
    de: jax.Array  # (3,) load velocity error, m/s


class Allocated(NamedTuple):
    """Output of :func:`allocation_layer`: desired cable forces and directions with derivatives.

    Attributes
    ----------
    t_d : jax.Array
        (n, 3) T_id alpha_id, N
    dt_d : jax.Array
        (n, 3) N/s
    alpha_d : jax.Array
        (n, 3) unit
    dalpha_d : jax.Array
        (n, 3) 1/s
    ddalpha_d : jax.Array
        (n, 3) 1/s^2
    infeasible : Any
        () 1.0 when a constrained allocation returned its least-violation split
    """

    t_d: jax.Array  # (n, 3) T_id alpha_id, N
    dt_d: jax.Array  # (n, 3) N/s
    alpha_d: jax.Array  # (n, 3) unit
    dalpha_d: jax.Array  # (n, 3) 1/s
    ddalpha_d: jax.Array  # (n, 3) 1/s^2
    infeasible: Any = 0.0  # () 1.0 when a constrained allocation returned its least-violation split


class UavOut(NamedTuple):
    """Output of :func:`uav_law`.

    Attributes
    ----------
    x_id : jax.Array
        (n, 3) desired positions, m
    v_id : jax.Array
        (n, 3) desired velocities, m/s
    u_i : jax.Array
        (n, 3) virtual controls u_id, N
    du_i : jax.Array
        (n, 3) their model time derivatives, N/s
    e_i : jax.Array
        (n, 3) position errors x_i - x_id, m
    de_i : jax.Array
        (n, 3) velocity errors v_i - v_id, m/s
    """

    x_id: jax.Array  # (n, 3) desired positions, m
    v_id: jax.Array  # (n, 3) desired velocities, m/s
    u_i: jax.Array  # (n, 3) virtual controls u_id, N
    du_i: jax.Array  # (n, 3) their model time derivatives, N/s
    e_i: jax.Array  # (n, 3) position errors x_i - x_id, m
    de_i: jax.Array  # (n, 3) velocity errors v_i - v_id, m/s


def zero_memory(n: int) -> Memory:
    """Controller memory at t = 0 for n agents: every PID integral zero.

    Parameters
    ----------
    n : int
        Number of agents.
    """
    return Memory(np.zeros(3), np.zeros((n, 3)))


def _normalize_rows(t):
    return t / jnp.linalg.norm(t, axis=-1, keepdims=True)


def desired_attitude(u_hat):
    """Minimal-tilt quaternion taking e3 to hat-u_id, zero rotation about e3 (`qdxy`).

    u_hat (..., 3) unit -> q_d (..., 4), scalar first.

    Parameters
    ----------
    u_hat : jax.Array
        (..., 3) unit desired thrust directions.
    """
    c = jnp.sqrt(2 * u_hat[..., 2] + 2)
    return jnp.stack([0.5 * c, -u_hat[..., 1] / c, u_hat[..., 0] / c, jnp.zeros_like(c)], -1)


def desired_rate(u_hat, du_hat):
    """Body-frame Omega_id (rad/s) from hat-u_id (..., 3) and its time derivative (`omegad`, erratum 3).

    It is Omega_d = 2 vec(q_d* (x) dq_d/dt) for the quaternion of `qdxy`, so
    Omega_d3 = (u2 du1 - u1 du2) / (u3 + 1). The printed `omegad` is the world-frame rate
    2 vec(dq_d (x) q_d*) = R_d Omega_d, whose third component (u1 du2 - u2 du1) / (u3 + 1) is the
    negative of this one (both checked against finite differences in the tests).

    Parameters
    ----------
    u_hat : jax.Array
        (..., 3) unit desired thrust directions.
    du_hat : jax.Array
        (..., 3) their time derivatives, 1/s.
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
    """Sliding-surface attitude law `control:attitude`: tau = -K_d s - beta sat(gamma s), N m.

    s = Omega_e + rho q_ev with q_e = q_d* (x) q (short way round) and Omega_e = Omega - Omega_d
    (``rate_error="paper"``) or Omega - R_e' Omega_d (``"frame-consistent"``). q, q_d (n, 4);
    w, w_d (n, 3) rad/s.

    Parameters
    ----------
    q : jax.Array
        (n, 4) attitude quaternions, scalar first.
    w : jax.Array
        (n, 3) body rates, rad/s.
    q_d : jax.Array
        (n, 4) desired attitudes.
    w_d : jax.Array
        (n, 3) desired body rates, rad/s.
    g : Gains
        The attitude gains rho, K_d, beta, gamma.
    rate_error : str
        ``"paper"`` or ``"frame-consistent"``, as above.
    """
    q_e = qmul(qconj(q_d), q)
    q_e = jnp.where(q_e[..., :1] < 0, -q_e, q_e)  # erratum 6: short way round
    if rate_error == "frame-consistent":
        w_d = jnp.einsum("...ji,...j->...i", rotmat(q_e), w_d)  # R_e' Omega_d
    s = (w - w_d) + g.rho * q_e[..., 1:]
    return -g.Kd * s - g.beta * jnp.clip(g.gamma * s, -1.0, 1.0)


@dataclasses.dataclass(frozen=True)
class QuaternionAttitude(AttitudeLaw):
    """The paper's attitude law (`control:attitude`) in the attitude-law protocol::

        law(q (n,4), w (n,3), q_d (n,4), w_d (n,3), dw_d (n,3), J (n,3), gains) -> tau (n,3) N m

    ``dw_d`` (rad/s^2) and ``J`` (kg m^2) are unused by this law; ``gains`` is :class:`Gains`
    (rho, Kd, beta, gamma). ``specialise(scenario)`` reads ``gains.attitude.rate_error``.

    Parameters
    ----------
    rate_error : str
        ``"paper"`` (Omega - Omega_d, as printed) or ``"frame-consistent"`` (Omega - R_e' Omega_d).
    """

    rate_error: str = "paper"

    def __call__(self, q, w, q_d, w_d, dw_d, J, gains):
        return attitude_torque(q, w, q_d, w_d, gains, self.rate_error)

    def specialise(self, sc) -> "QuaternionAttitude":
        """The law with the scenario's ``gains.attitude.rate_error``."""
        from ._gains import resolve

        return QuaternionAttitude(resolve(sc).gains.attitude.rate_error)


def load_law(ref, s: State, p: ControlParams, mem: Memory, accel: dict | None = None,
             sign: float = 1.0) -> LoadOut:
    """Layer 1: u_L = sign (m_L (g e3 + ddx_Ld) + nu_L) with two model derivatives (`virtual:load`,
    `control:uL`, erratum 1). ``ref`` (5, 3) holds x_Ld .. its 4th derivative; ``sign`` is +1
    (consistent) or -1 (as printed), a Python number (static).

    Parameters
    ----------
    ref : jax.Array
        (5, 3) x_Ld and its first four derivatives, m, m/s, ...
    s : slung.dynamics.State
        The measured plant state.
    p : ControlParams
        Gains, masses and the control period.
    mem : Memory
        The PID integrals.
    accel : dict, optional
        Model accelerations to use instead of the closed-loop design model (forward-mode
        derivatives only; None for the layer's own model).
    sign : float
        +1 or -1, as above."""
    g = p.gains
    x_Ld, v_Ld, a_Ld, j_Ld, s_Ld = ref
    e, de = s.x_L - x_Ld, s.v_L - v_Ld
    nu_L = -g.kpL * e - g.kdL * de - g.kiL * mem.int_eL
    dde = nu_L / p.m_L if accel is None else accel["a_L"] - a_Ld  # design model of the load loop
    dnu_L = -g.kpL * de - g.kdL * dde - g.kiL * e
    ddde = dnu_L / p.m_L if accel is None else accel["j_L"] - j_Ld
    ddnu_L = -g.kpL * dde - g.kdL * ddde - g.kiL * de
    u_L = sign * (p.m_L * (p.g * E3 + a_Ld) + nu_L)
    du_L = sign * (p.m_L * j_Ld + dnu_L)
    ddu_L = sign * (p.m_L * s_Ld + ddnu_L)
    return LoadOut(u_L, du_L, ddu_L, e, de)


def thrust_and_attitude(attitude, uo, s, p):
    """The thrust f_i = |u_i|, the desired attitude and rate of u_i (`ud`, `qdxy`, `omegad`) and
    the attitude law's torques towards them: (f_d (n,), q_d (n, 4), w_d (n, 3), tau (n, 3))."""
    f_d = jnp.linalg.norm(uo.u_i, axis=-1)
    u_hat = uo.u_i / f_d[:, None]
    du_hat = (uo.du_i - u_hat * jnp.sum(u_hat * uo.du_i, -1, keepdims=True)) / f_d[:, None]
    q_d = desired_attitude(u_hat)
    w_d = desired_rate(u_hat, du_hat)
    gains = p.gains if p.attitude is None else p.attitude
    return f_d, q_d, w_d, attitude(s.q, s.w, q_d, w_d, jnp.zeros_like(w_d), p.J, gains)


def allocation_layer(allocate: Allocation, load: LoadOut, team: Team, ref=None) -> Allocated:
    """Layer 2: t_i = T_id alpha_id = allocate(-u_L, team) and alpha_id, each with two forward-mode
    derivatives through the allocation (`virtual:load`, `eq:t1`..`eq:t3`).

    The split is :meth:`slung.plugins.Allocation.with_context` ``(F, team, ref) -> (t, infeasible)``:
    the constrained allocations of :mod:`slung.allocation` use the reference ``ref`` (5, 3), for
    their feed-forward, and report whether their constraints were infeasible; the others return
    ``(allocate(F, team), 0)``.

    Parameters
    ----------
    allocate : callable or slung.plugins.Allocation
        ``allocate(F (3,), team) -> t (n, 3)``, N.
    load : LoadOut
        Layer 1's output (u_L and its two derivatives).
    team : slung.allocation.Team
        What the allocation may know about the team.
    ref : jax.Array, optional
        (5, 3) the reference and its derivatives, for allocations with ``with_context``."""
    allocate = adapt(allocate, Allocation, "allocation")

    def split(F):
        return allocate.with_context(F, team, ref)

    def split_d(F, dF):
        return jax.jvp(split, (F,), (dF,))

    ((t_d, infeasible), (dt_d, _)), ((_, _), (ddt_d, _)) = jax.jvp(
        split_d, (-load.u_L, -load.du_L), (-load.du_L, -load.ddu_L))

    def direction_d(tt, dtt):
        return jax.jvp(_normalize_rows, (tt,), (dtt,))

    (alpha_d, dalpha_d), (_, ddalpha_d) = jax.jvp(direction_d, (t_d, dt_d), (dt_d, ddt_d))
    return Allocated(t_d, dt_d, alpha_d, dalpha_d, ddalpha_d, infeasible)


def uav_law(ref, s: State, p: ControlParams, mem: Memory, al: Allocated, accel: dict | None = None,
            alpha_rate_term: bool = True, feedforward: str = "load") -> UavOut:
    """Layer 3: x_id = x_Ld - L_i alpha_id (`xid`) and u_id = m_i (g e3 + ddx_Ld) - T_id alpha_id + nu_i
    (`control:ui`), with its model time derivative. ``alpha_rate_term=False`` (static) drops the
    printed -k_d L_i dalpha_id term of nu_i.

    ``feedforward="uav"`` (static) replaces the printed feed-forward m_i ddx_Ld by the UAV's own
    desired acceleration, m_i ddx_id with ddx_id = ddx_Ld - L_i ddalpha_id: the printed law leaves
    the formation's own motion (the cables turning as the load accelerates) to the feedback, which
    a slow loop tracks late. With ``p.drag`` set it also adds the rotor drag at the desired
    velocity, R_i D_i R_i' dx_id (the drag of the plant's `slung.world` model, relative to still
    air; the wind's part is left to the integrator). The rate feed-forward du_id leaves out the
    third derivative of alpha_id and the rate of R_i.

    Parameters
    ----------
    ref : jax.Array
        (5, 3) x_Ld and its first four derivatives.
    s : slung.dynamics.State
        The measured plant state.
    p : ControlParams
        Gains, masses, cable lengths and the control period.
    mem : Memory
        The PID integrals.
    al : Allocated
        Layer 2's output (desired cable forces and directions with derivatives).
    accel : dict, optional
        Model accelerations to use instead of the closed-loop design model (None: the layer's own).
    alpha_rate_term : bool
        As above (static).
    feedforward : str
        ``"load"`` (as printed) or ``"uav"``, as above (static)."""
    g = p.gains
    x_Ld, v_Ld, a_Ld, j_Ld, _ = ref
    L = p.L[:, None]
    x_id = x_Ld - L * al.alpha_d
    v_id = v_Ld - L * al.dalpha_d
    a_id = a_Ld - L * al.ddalpha_d
    e_i, de_i = s.x - x_id, s.v - v_id
    # the rate error of nu_i: dx_i - dx_Ld + L_i dalpha_id as printed, or dx_i - dx_Ld without the term
    de_nu = de_i if alpha_rate_term else s.v - v_Ld
    m = p.m[:, None]
    nu_i = -g.kp * e_i - g.kd * de_nu - g.ki * mem.int_e
    a_ff = a_Ld if feedforward == "load" else a_id  # the acceleration fed forward
    u_i = m * (p.g * E3 + a_ff) - al.t_d + nu_i
    du_ff = m * j_Ld
    if p.drag is not None:  # rotor drag at the desired velocity, and its rate along a_id
        R = rotmat(s.q)
        u_i = u_i + rotate_diag(R, p.drag, v_id)
        du_ff = du_ff + rotate_diag(R, p.drag, a_id)
    # the design model m_i ddx_i = m_i a_ff + nu_i gives d(de_nu)/dt = nu_i / m_i + a_ff - (a_id or a_Ld)
    a_nu = a_id if alpha_rate_term else a_Ld
    if accel is not None:
        dde_i = accel["a"] - a_nu
    elif (feedforward == "load") == alpha_rate_term:  # a_ff - a_nu = +-L_i ddalpha_id
        dde_i = nu_i / m + L * al.ddalpha_d if alpha_rate_term else nu_i / m - L * al.ddalpha_d
    else:  # a_ff = a_nu
        dde_i = nu_i / m
    du_i = du_ff - al.dt_d - g.kp * de_i - g.kd * dde_i - g.ki * e_i
    return UavOut(x_id, v_id, u_i, du_i, e_i, de_i)


def rotate_diag(R, D, v):
    """R_i diag(D_i) R_i' v_i for every agent: (n, 3, 3), (n, 3), (n, 3) -> (n, 3)."""
    return jnp.einsum("nij,nj,nkj,nk->ni", R, D, R, v)


@dataclasses.dataclass(frozen=True)
class Hierarchical(Controller):
    """The paper's controller composed of its four layers (see the module docstring).

    Parameters
    ----------
    allocate : callable, optional
        ``allocate(F (3,), team) -> t (n, 3)``; default: the scenario's ``allocation.method``.
    attitude : callable, optional
        An attitude law (see :class:`QuaternionAttitude`); default: ``gains.attitude.law``.
    load, uav : callable
        Layers 1 and 3, with the signatures of :func:`load_law` and :func:`uav_law`.
    load_sign : str
        ``"consistent"`` (default) or ``"printed"``: the sign of u_L (``controller.load_sign``; the
        printed one drops the load, see the departures from the paper).
    alpha_rate_term : bool
        Keep the printed -k_d L_i dalpha_id term of nu_i (``gains.uav.alpha_rate_term``).
    feedforward : str
        The UAV layer's acceleration feed-forward, ``"load"`` (as printed) or ``"uav"``
        (``gains.uav.feedforward``; see :func:`uav_law`). A UAV layer of your own receives it as
        the keyword ``feedforward`` only when it is not ``"load"``.
    observer : float
        Bandwidth of the team force observer, rad/s (``gains.uav.observer``; 0: off, the default).
        With it on, each UAV's thrust also carries its share of the UAVs' mass of the team's
        external force observed from the team's momentum (see ``docs/hardware-gains.md``).
    """

    allocate: Callable | None = None
    attitude: Callable | None = None
    load: Callable = load_law
    uav: Callable = uav_law
    load_sign: str = "consistent"
    alpha_rate_term: bool = True
    feedforward: str = "load"
    observer: float = 0.0

    def specialise(self, sc, allocate=None, attitude=None) -> "Hierarchical":
        """Fill the layers left unset with the ones the scenario (or the simulate keywords) names,
        and take ``controller.load_sign``, ``gains.uav.alpha_rate_term`` and ``gains.uav.feedforward``
        (all static)."""
        from ._gains import resolve

        gu = resolve(sc).gains.uav
        return dataclasses.replace(self, allocate=adapt(self.allocate or allocate, Allocation, "allocation"),
                                   attitude=adapt(self.attitude or attitude, AttitudeLaw, "attitude"),
                                   load_sign=sc.controller.load_sign,
                                   alpha_rate_term=bool(gu.alpha_rate_term), feedforward=gu.feedforward,
                                   observer=float(gu.observer))

    def init(self, sc, plant):
        """Parameters (:class:`ControlParams`) and memory (:class:`Memory`) for a scenario."""
        p = paper_params(sc, plant)
        if self.allocate is not None:  # it may need more than the nominal directions (Allocation.team)
            p = p._replace(team=adapt(self.allocate, Allocation, "allocation").team(sc, plant, p.team))
        if self.observer > 0:  # the team force observer (opt-in): its bound and its state
            from ._gains import geometric_observer_limit

            p = p._replace(observer_limit=np.asarray(geometric_observer_limit(sc)))
            return p, zero_memory(sc.team.n)._replace(xi=jnp.zeros(3), started=jnp.zeros(()))
        return p, zero_memory(sc.team.n)

    def __call__(self, t, s: State, ref, p: ControlParams, mem: Memory, accel: dict | None = None):
        """One control period. ``accel`` (tests only) replaces the design-model accelerations
        with given ones: ``{"a_L": (3,), "j_L": (3,), "a": (n, 3)}`` (load acceleration and
        jerk, UAV accelerations)."""
        n = p.m.shape[0]
        ld = self.load(ref, s, p, mem, accel, sign={"consistent": 1.0, "printed": -1.0}[self.load_sign])
        al = allocation_layer(self.allocate, ld, p.team, ref)
        ff = {} if self.feedforward == "load" else {"feedforward": self.feedforward}
        uo = self.uav(ref, s, p, mem, al, accel, alpha_rate_term=self.alpha_rate_term, **ff)
        if self.observer > 0:
            # The team force observer (opt-in, ``gains.uav.observer``): the team's external force from
            # its momentum P = sum_i m_i v_i + m_L v_L, in which the cable tensions cancel,
            # dP/dt = sum_i u_i - M g e3 + f_ext. With the drag fed forward taken as known,
            # f_hat = w_o (P - xi), dxi/dt = sum_i (u_i - u_drag,i) - M g e3 + f_hat, is the rest of
            # f_ext low-passed at w_o. Each UAV's thrust carries its share of the UAVs' mass of -f_hat
            # (clamped to the thrust room), on top of the drag and the UAV integrals, which settle to
            # what the observer leaves.
            M = jnp.sum(p.m) + p.m_L
            P = jnp.sum(p.m[:, None] * s.v, 0) + p.m_L * s.v_L
            xi = jnp.where(mem.started > 0, mem.xi, P)
            f_hat = self.observer * (P - xi)
            uo = uo._replace(u_i=uo.u_i - (p.m / jnp.sum(p.m))[:, None] * jnp.clip(f_hat, -p.observer_limit,
                                                                                       p.observer_limit))

        # Thrust and desired attitude (`ud`, `qdxy`, `omegad`), then the attitude law.
        f_d, q_d, w_d, tau = thrust_and_attitude(self.attitude, uo, s, p)

        chi = jnp.concatenate(
            [jnp.stack([mem.int_eL, ld.e, ld.de]), jnp.stack([mem.int_e, uo.e_i, uo.de_i], 1).reshape(3 * n, 3)]
        ).reshape(-1)
        new_mem = Memory(mem.int_eL + p.dt * ld.e, mem.int_e + p.dt * uo.e_i)
        if p.int_limits is not None:  # anti-windup (the hardware gain set): clamp every integral
            lim_L, lim_u = p.int_limits
            new_mem = Memory(jnp.clip(new_mem.int_eL, -lim_L, lim_L), jnp.clip(new_mem.int_e, -lim_u, lim_u))
        if self.observer > 0:
            U = jnp.sum(f_d[:, None] * body_z(s.q), 0)  # the team's thrust, as commanded
            if p.drag is not None:
                U = U - jnp.sum(rotate_diag(rotmat(s.q), p.drag, uo.v_id), 0)
            new_mem = new_mem._replace(xi=xi + p.dt * (U - M * p.g * E3 + f_hat), started=jnp.ones_like(mem.started))
        u = Inputs(f_d, tau, jnp.zeros((n, 3)), jnp.zeros(3))
        extra = PaperSignals(al.dalpha_d, al.ddalpha_d, uo.v_id, uo.u_i, q_d, w_d, chi, al.infeasible)
        return u, new_mem, ControlOut(ref[0], uo.x_id, al.t_d, extra)


def paper_params(sc, plant) -> ControlParams:
    """The hierarchical controller's :class:`ControlParams` for a scenario and its plant params.

    Parameters
    ----------
    sc : Scenario
        The scenario.
    plant : slung.dynamics.Params
        The plant's parameters (masses and lengths the controller starts from).
    """
    from .._config import per_agent
    from ._gains import integral_limits, resolve

    limits = integral_limits(sc)
    sc = resolve(sc)  # the named gain set the scenario flies with
    n = sc.team.n
    f = lambda v: np.asarray(v, dtype=float)  # host arrays: no device dispatch per trial
    if sc.allocation.directions is not None:
        a = np.asarray(sc.allocation.directions, float)
    else:
        a = np.asarray(sc.load.position, float) - np.asarray(sc.team.position, float)
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    team = Team(f(a), plant.m_L, plant.g, f(sc.allocation.weight))
    gl, gu, ga = sc.gains.load, sc.gains.uav, sc.gains.attitude
    gains = Gains(
        f(gl.kp), f(gl.kd), f(gl.ki),
        f(per_agent(gu.kp, n)), f(per_agent(gu.kd, n)), f(per_agent(gu.ki, n)),
        f(per_agent(ga.rho, n)), f(per_agent(ga.kd, n)), f(per_agent(ga.beta, n)), f(per_agent(ga.gamma, n)),
    )
    limits = None if limits is None else (f(limits[0]), f(limits[1]))
    drag = None
    if gu.drag_feedforward:  # the controller's model of the rotor drag (default: the plant's)
        D = sc.controller.uav_drag if sc.controller.uav_drag is not None else sc.aero.uav_drag
        drag = f(np.broadcast_to(np.asarray(D, float), (n, 3)))
    return ControlParams(gains, plant.m, plant.L, plant.J, plant.m_L, plant.g, team, f(sc.sim.control_dt),
                         None, limits, drag)


PAPER = Hierarchical()
QUATERNION = QuaternionAttitude()

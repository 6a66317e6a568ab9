"""Named gain sets, and gains that fit the hardware: the cascade's bandwidths derived from the
actuator model, the gains derived from the bandwidths, and the linearised loop margins they give.

``gains.set`` names the gain set a run flies with:

* ``printed``: the gains of the configuration as they are (the paper's Table by default, and the
  geometric controller's defaults); their failure with rotor limits stays reproducible;
* ``hardware``: the gains of :func:`design` for the scenario's actuators, sensing and control
  period, for whichever controller flies (the paper's hierarchical law or the geometric law);
  the configured gain values are then not used;
* ``auto`` (the default): ``hardware`` when ``[actuators]`` is on, else ``printed``.

The derivation (one axis at a time, linearised about hover; see ``docs/hardware-gains.md``):

1. **The plant each loop sees.** Attitude: J theta'' = tau, the torque through the motors'
   first-order lag tau_m, the command held over the control period dt, the measurement
   ``sensors.latency`` periods old; discretised exactly (zero-order hold, matrix exponential).
2. **Attitude bandwidth** w_a: the largest for which the discrete attitude loop (a PD,
   K_p = J w_a^2, K_d = 2 zeta J w_a) keeps a phase margin of at least PM_MIN and a gain margin
   of at least GM_MIN, and no larger than the torque authority allows: an attitude error of
   THETA_LIN asks at most the torque the rotors can give about hover,
   w_a <= sqrt(tau_max / (J THETA_LIN)), with tau_max = 4 (l / sqrt 2) delta (roll and pitch) or
   4 kappa delta (yaw), delta = min(f_max - f_h, f_h - f_min) the rotor's room about its hover
   thrust f_h = (m_i + m_L / n) g / 4. Yaw has its own bandwidth by the same rules.
3. **Separation.** Each outer loop is SEPARATION times slower than the loop inside it:
   UAV position (and the geometric law's cable direction) w_x = w_a / SEPARATION, the load
   w_L = w_x / SEPARATION. The UAV loop is also held within the thrust authority: a position
   error of X_LIN asks at most the thrust left above hover, w_x <= sqrt(dF / (m X_LIN)),
   dF = 4 f_max - (m_i + m_L / n) g.
4. **Gains.** Each translational loop is a PID whose closed loop on a double integrator has
   the poles (s + w_i)(s^2 + 2 zeta w s + w^2), w_i = w / INTEGRAL_RATIO:
   k_d = M (2 zeta w + w_i), k_p = M (w^2 + 2 zeta w w_i), k_i = M w^2 w_i, with M the mass
   the loop moves (m_i, m_L; 1 for the geometric law's per-unit-mass gains). The attitude
   loops are PDs: the paper's quaternion law tau = -K_d (Omega_e + rho q_ev) has
   K_p = K_d rho / 2 (q_ev = sin(theta/2) a), so K_d = 2 zeta J w_a and rho = w_a / zeta;
   its saturated term is off (beta = 0). The SO(3) law has k_R = J w_a^2, k_W = 2 zeta J w_a.
   The hardware set feeds forward what a slow UAV loop would otherwise track late: the UAV's
   own desired acceleration ddx_id = ddx_Ld - L_i ddalpha_id instead of the printed ddx_Ld
   (``gains.uav.feedforward = "uav"``), with the rate error dx_i - dx_id that goes with it
   (``alpha_rate_term = true``), and the rotor drag at the desired velocity
   (``drag_feedforward = true``, with ``controller.uav_drag``, by default the plant's
   ``aero.uav_drag``). On paper-gusty this takes the steady load error from 9.5 cm to 1.6 cm
   in an ideal world and from 10.5 cm to 1.5 cm in a steady 3 m/s wind with drag
   (``benchmarks/error_budget.py``; see the docs page).
   The geometric law has no UAV position loop; its hardware set adds what stands for one on
   each UAV: the rotor drag at the UAV's desired velocity dx_id = dx_Ld - l_i dq_id
   (``gains.geometric.drag_feedforward = true``), and an integral of the UAV's offset from where
   its cable should hold it, e_i = l_i (q_id - q_i), with the force -m_i k_iq int e_i dt and
   k_iq = w_x^2 w_x / INTEGRAL_RATIO (the cable loop's PD at w_x with an integral pole at
   w_x / INTEGRAL_RATIO), which carries a steady force on the UAV, the wind's, with the UAV's
   own thrust rather than through the slow load loop; and the team's external force observed
   from its momentum at w_x (``gains.geometric.observer``), fed forward on every UAV by its
   share of the UAVs' mass. The paper's law has the same observer as an opt-in
   (``gains.uav.observer``, off in both sets).
5. **Saturation.** The rotor mixer gives roll and pitch priority over collective thrust and
   yaw (:mod:`slung.world._actuators`). Every integrator is clamped (anti-windup) so that its
   term never asks more than INTEGRAL_SHARE of the authority of its loop:
   |k_i int e| <= INTEGRAL_SHARE dF for the UAVs, INTEGRAL_SHARE m_L g for the load
   (the geometric law: the same for its load integral, and |m_i k_iq int e_i| <= INTEGRAL_SHARE dF_i
   for its UAV integrals).

:func:`margins` gives the linearised margins of each loop for a design; a test pins them.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

#: Design constants of the hardware gain set (stated, not tuned per scenario).
ZETA = 0.8  # damping ratio of every loop
SEPARATION = 5.0  # bandwidth ratio between a loop and the one inside it
INTEGRAL_RATIO = 5.0  # a PID's integral pole sits this many times below its bandwidth
PM_MIN = 45.0  # deg, least phase margin of the attitude loop
GM_MIN = 2.0  # least gain margin of the attitude loop (6 dB)
THETA_LIN = math.radians(10.0)  # rad: attitude error that still asks no more than the authority
X_LIN = 0.25  # m: UAV position error that still asks no more than the thrust authority
INTEGRAL_SHARE = 0.3  # share of a loop's authority that its integrator may hold
W_MAX = 200.0  # rad/s: the attitude bandwidth is never set higher (ideal actuators)
SETS = ("auto", "printed", "hardware")


class Design(NamedTuple):
    """A hardware gain design for one agent (the first; every agent of a team gets its own gains)."""

    w_att: np.ndarray  # (3,) attitude bandwidths (roll, pitch, yaw), rad/s
    w_uav: float  # UAV position (and cable direction) bandwidth, rad/s
    w_load: float  # load bandwidth, rad/s
    limits: dict  # which constraint set each bandwidth: "margin" | "authority" | "separation"
    tau_max: np.ndarray  # (3,) torque authority about hover, N m
    thrust_room: float  # dF, N
    J: np.ndarray  # (3,) inertia used, kg m^2
    m: float  # UAV mass used, kg
    m_L: float  # load mass used, kg
    tau_m: float  # motor time constant, s
    dt: float  # control period, s
    latency: int  # measurement delay, periods


# ----------------------------------------------------------------------------- linear models


def _zoh(A, B, dt):
    from scipy.linalg import expm

    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * dt)
    return E[:n, :n], E[:n, n:]


def attitude_plant(J: float, tau_m: float, dt: float):
    """Discrete (Ad, Bd) of one attitude axis, state [theta, omega(, motor torque)], input the
    torque command held over dt."""
    if tau_m > 0:
        A = np.array([[0, 1, 0], [0, 0, 1 / J], [0, 0, -1 / tau_m]], float)
        B = np.array([[0], [0], [1 / tau_m]], float)
    else:
        A = np.array([[0, 1], [0, 0]], float)
        B = np.array([[0], [1 / J]], float)
    return _zoh(A, B, dt)


def _freqs(dt, w_lo=1e-2):
    return np.geomspace(w_lo, math.pi / dt * 0.999, 4000)


def _ss_response(A, B, C, z):
    """C (z I - A)^-1 B (single input and output) at every z, batched."""
    z = np.atleast_1d(z)
    n = A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    return (C[None] @ np.linalg.solve(M, np.broadcast_to(B, (z.size, n, 1))))[:, 0, 0]


def attitude_open_loop(J, Kp, Kd, tau_m, dt, latency, w):
    """Open-loop frequency response L(e^{j w dt}) of one attitude axis, broken at the torque
    command: the PD on the measured (delayed) angle and rate times the discrete plant."""
    Ad, Bd = attitude_plant(J, tau_m, dt)
    z = np.exp(1j * w * dt)
    C = np.zeros((1, Ad.shape[0]))
    C[0, 0], C[0, 1] = Kp, Kd
    return _ss_response(Ad, Bd, C, z) * z ** (-latency)


def attitude_closed_loop(J, Kp, Kd, tau_m, dt, latency):
    """Discrete closed loop of one attitude axis from theta_d to theta: (A, B, C), with the
    measurement delay as states."""
    Ad, Bd = attitude_plant(J, tau_m, dt)
    n = Ad.shape[0]
    N = n + 2 * latency  # plant + a delay line of (theta, omega)
    A = np.zeros((N, N))
    A[:n, :n] = Ad
    if latency:
        A[n:n + 2, :2] = np.eye(2)
        for k in range(1, latency):
            A[n + 2 * k:n + 2 * k + 2, n + 2 * k - 2:n + 2 * k] = np.eye(2)
        meas = slice(N - 2, N)
    else:
        meas = slice(0, 2)
    K = np.zeros((1, N))
    K[0, meas] = [Kp, Kd]
    A[:n] -= Bd @ K
    B = np.zeros((N, 1))
    B[:n] = Bd * Kp  # u = -Kp (theta - theta_d) - Kd omega
    C = np.zeros((1, N))
    C[0, 0] = 1.0
    return A, B, C


def translation_open_loop(inner, mass, kp, kd, ki, dt, latency, w):
    """Open loop of a translational PID loop (broken at its force command) whose force is realised
    through the inner closed loop ``inner(z)`` (a complex response, 1 at low frequency) on a mass
    ``mass`` (double integrator, zero-order hold), with the position and velocity measured
    ``latency`` periods late. The velocity is measured (not differenced)."""
    z = np.exp(1j * w * dt)
    G = inner(z) / mass
    # double integrator with ZOH: position x and velocity v from acceleration a
    pos = dt**2 * (z + 1) / (2 * (z - 1) ** 2)
    vel = dt / (z - 1)
    C = kp * pos + kd * vel + ki * dt / (z - 1) * pos
    return C * G * z ** (-latency)


def margins_of(Lw, w):
    """(phase margin deg, gain margin (ratio), crossover rad/s) of an open-loop response Lw at
    the increasing frequencies w: the phase margin at the last gain crossover (|L| = 1), the gain
    margin 1/|L| at the first crossing of the negative real axis above it (inf if none below
    Nyquist). NaN when |L| never crosses 1."""
    mag = np.abs(Lw)
    i = np.flatnonzero((mag[:-1] >= 1) & (mag[1:] < 1))
    if not i.size:
        return float("nan"), float("nan"), float("nan")
    k = int(i[-1])
    wc = float(w[k])
    pm = float((np.degrees(np.angle(Lw[k])) + 360.0) % 360.0 - 180.0)
    im = np.imag(Lw[k:])
    cross = np.flatnonzero((np.sign(im[:-1]) != np.sign(im[1:])) & (np.real(Lw[k + 1:]) < 0))
    gm = float(1.0 / mag[k + 1 + cross[0]]) if cross.size else float("inf")
    return pm, gm, wc


def _tf(A, B, C):
    return lambda z: _ss_response(A, B, C, z)


# ----------------------------------------------------------------------------- the design


def _agent_data(sc):
    from .._config import per_agent

    n = sc.team.n
    um = sc.controller.uav_mass
    m = np.broadcast_to(np.asarray(um if um is not None else sc.team.mass, float), (n,)).copy()
    J = np.asarray(per_agent(sc.team.inertia, n), float).reshape(n, 3)
    m_L = float(sc.controller.load_mass if sc.controller.load_mass is not None else sc.load.mass)
    return n, m, J, m_L


def _pd_margins(J, w, tau_m, dt, latency):
    Kp, Kd = J * w**2, 2 * ZETA * J * w
    f = _freqs(dt, w_lo=w / 100)
    return margins_of(attitude_open_loop(J, Kp, Kd, tau_m, dt, latency, f), f)


@functools.lru_cache(maxsize=256)
def _margin_bandwidth(J, tau_m, dt, latency):
    """The largest attitude bandwidth with PM >= PM_MIN and GM >= GM_MIN (bisection in log w)."""
    ok = lambda w: (lambda pm, gm, _: pm >= PM_MIN and gm >= GM_MIN)(*_pd_margins(J, w, tau_m, dt, latency))
    lo, hi = 0.1, W_MAX
    if ok(hi):
        return hi
    for _ in range(30):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def design(sc, agent: int = 0) -> Design:
    """The hardware design (bandwidths and what limits each) for one agent of a scenario."""
    n, m_all, J_all, m_L = _agent_data(sc)
    a = sc.actuators
    m, J = float(m_all[agent]), J_all[agent]
    g = float(sc.sim.gravity)
    dt, lat = float(sc.sim.control_dt), int(sc.sensors.latency)
    tau_m = float(a.motor_tau) if a.enabled else 0.0
    f_h = (m + m_L / n) * g / 4
    f_max = math.inf if (not a.enabled or a.thrust_max is None) else float(a.thrust_max)
    f_min = float(a.thrust_min) if a.enabled else -math.inf
    delta = min(f_max - f_h, f_h - f_min)
    arm, kappa = float(a.arm_length), float(a.torque_coefficient)
    tau_max = np.array([4 * arm / math.sqrt(2) * delta] * 2 + [4 * kappa * delta])
    w_att, limits = np.zeros(3), {}
    for k in range(3):
        wm = _margin_bandwidth(float(J[k]), tau_m, dt, lat)
        wa = math.sqrt(tau_max[k] / (J[k] * THETA_LIN)) if math.isfinite(tau_max[k]) else math.inf
        w_att[k] = min(wm, wa)
        limits["attitude" + "xyz"[k]] = "margin" if wm <= wa else "authority"
    room = 4 * f_max - (m + m_L / n) * g
    w_sep = float(min(w_att[:2])) / SEPARATION
    w_auth = math.sqrt(room / (m * X_LIN)) if math.isfinite(room) else math.inf
    w_uav = min(w_sep, w_auth)
    limits["uav"] = "separation" if w_sep <= w_auth else "authority"
    w_load = w_uav / SEPARATION
    limits["load"] = "separation"
    return Design(w_att, w_uav, w_load, limits, tau_max, room, J, m, m_L, tau_m, dt, lat)


def pid(w: float, M: float = 1.0):
    """(k_p, k_d, k_i) of a PID with closed-loop poles (s + w/INTEGRAL_RATIO)(s^2 + 2 zeta w s + w^2)
    on a double integrator of mass M."""
    wi = w / INTEGRAL_RATIO
    return M * (w**2 + 2 * ZETA * w * wi), M * (2 * ZETA * w + wi), M * w**2 * wi


def hardware_gains(sc):
    """The hardware gain set of a scenario as a ``gains`` section (:class:`slung._config.GainsConfig`),
    with per-agent gains where the agents differ."""
    from .._config import GainsConfig

    n, m_all, J_all, m_L = _agent_data(sc)
    ds = [design(sc, i) for i in range(n)]
    d0 = ds[0]
    kpL, kdL, kiL = pid(d0.w_load, m_L)
    uav = [pid(d.w_uav, float(m_all[i])) for i, d in enumerate(ds)]
    Kd = [(2 * ZETA * J_all[i] * d.w_att).tolist() for i, d in enumerate(ds)]
    rho = [(d.w_att / ZETA).tolist() for d in ds]
    kR = [(J_all[i] * d.w_att**2).tolist() for i, d in enumerate(ds)]
    kq, kw = d0.w_uav**2, 2 * ZETA * d0.w_uav  # the cable direction loop: a PD at the UAV bandwidth
    kx, kv, ki = pid(d0.w_load)
    one = lambda rows: rows[0] if all(r == rows[0] for r in rows) else rows
    base = sc.gains
    return GainsConfig(
        set="hardware",
        load=base.load.model_copy(update=dict(kp=[kpL] * 3, kd=[kdL] * 3, ki=[kiL] * 3)),
        uav=base.uav.model_copy(update=dict(kp=one([[u[0]] * 3 for u in uav]), kd=one([[u[1]] * 3 for u in uav]),
                                            ki=one([[u[2]] * 3 for u in uav]), alpha_rate_term=True,
                                            feedforward="uav", drag_feedforward=True)),
        attitude=base.attitude.model_copy(update=dict(rho=one(rho), kd=one(Kd), beta=[0.0] * 3, gamma=[1.0] * 3,
                                                      k_R=one(kR), k_W=one(Kd))),
        geometric=base.geometric.model_copy(update=dict(k_x=[kx] * 3, k_v=[kv] * 3, k_i=[ki] * 3, k_q=kq, k_w=kw,
                                                        k_R=one(kR), k_W=one(Kd), k_iq=kq * d0.w_uav / INTEGRAL_RATIO,
                                                        drag_feedforward=True, observer=d0.w_uav)),
    )


def chosen(sc) -> str:
    """The gain set a scenario flies with: ``printed`` or ``hardware`` (``auto`` resolved)."""
    s = sc.gains.set
    if s == "auto":
        return "hardware" if sc.actuators.enabled else "printed"
    return s


def resolve(sc):
    """The scenario with the gains it flies with: itself for the printed set, else a copy whose
    ``gains`` section is :func:`hardware_gains`."""
    if chosen(sc) == "printed":
        return sc
    return sc.model_copy(update={"gains": hardware_gains(sc)})


def integral_limits(sc):
    """Anti-windup bounds of the hierarchical controller's integrators for the hardware set:
    (load (3,) m s, UAVs (n, 3) m s), or None for the printed set (no clamp)."""
    if chosen(sc) == "printed":
        return None
    from .._config import per_agent

    r = resolve(sc)
    n = sc.team.n
    g = float(sc.sim.gravity)
    _, m_all, _, m_L = _agent_data(sc)
    ds = [design(sc, i) for i in range(n)]
    kiL = np.asarray(r.gains.load.ki, float)
    ki = np.asarray(per_agent(r.gains.uav.ki, n), float).reshape(n, 3)
    room = np.array([d.thrust_room if math.isfinite(d.thrust_room) else 4 * m_all[i] * g for i, d in enumerate(ds)])
    lim_u = INTEGRAL_SHARE * room[:, None] / np.maximum(ki, 1e-300)
    lim_L = INTEGRAL_SHARE * m_L * g / np.maximum(kiL, 1e-300)
    return lim_L, lim_u


def geometric_integral_limit(sc):
    """Anti-windup bound (3,) m s of the geometric controller's load integral for the hardware set
    (its k_i is per unit load mass: |m_L k_i int e| <= INTEGRAL_SHARE m_L g), or None."""
    if chosen(sc) == "printed":
        return None
    ki = np.asarray(resolve(sc).gains.geometric.k_i, float)
    return INTEGRAL_SHARE * float(sc.sim.gravity) / np.maximum(ki, 1e-300)


def geometric_uav_integral_limit(sc):
    """Anti-windup bound (n, 3) m s of the geometric controller's UAV integrals for the hardware
    set (k_iq is per unit UAV mass: |m_i k_iq int e_i| <= INTEGRAL_SHARE dF_i, the UAV's thrust
    room), or None when the set has no UAV integral."""
    if chosen(sc) == "printed":
        return None
    k = float(resolve(sc).gains.geometric.k_iq)
    if k <= 0:
        return None
    n = sc.team.n
    g = float(sc.sim.gravity)
    _, m_all, _, _ = _agent_data(sc)
    ds = [design(sc, i) for i in range(n)]
    room = np.array([d.thrust_room if math.isfinite(d.thrust_room) else 4 * m_all[i] * g for i, d in enumerate(ds)])
    return np.repeat((INTEGRAL_SHARE * room / (m_all * k))[:, None], 3, axis=1)


def geometric_observer_limit(sc):
    """Bound (3,) N on the team's external force that the geometric controller's observer feeds
    forward: INTEGRAL_SHARE of the team's thrust room sum_i dF_i (4 m_i g per UAV without rotor
    limits)."""
    n = sc.team.n
    g = float(sc.sim.gravity)
    _, m_all, _, _ = _agent_data(sc)
    ds = [design(sc, i) for i in range(n)]
    room = sum(d.thrust_room if math.isfinite(d.thrust_room) else 4 * m_all[i] * g for i, d in enumerate(ds))
    return np.full(3, INTEGRAL_SHARE * room)


def margins(sc, agent: int = 0) -> dict:
    """Linearised margins of the hardware design's loops for one agent: for "attitude" (roll),
    "yaw", "uav" and "load", a dict with pm (deg), gm (ratio) and wc (rad/s); and "rho", the
    spectral radius of the discrete closed attitude loop (below 1: stable)."""
    d = design(sc, agent)
    out = {}
    for name, k in (("attitude", 0), ("yaw", 2)):
        pm, gm, wc = _pd_margins(d.J[k], d.w_att[k], d.tau_m, d.dt, d.latency)
        out[name] = dict(pm=pm, gm=gm, wc=wc)
    J, w = d.J[0], d.w_att[0]
    A, B, C = attitude_closed_loop(J, J * w**2, 2 * ZETA * J * w, d.tau_m, d.dt, d.latency)
    out["rho"] = float(np.max(np.abs(np.linalg.eigvals(A))))
    att = _tf(A, B, C)
    # the UAV loop: the horizontal force f theta realised through the attitude loop
    kp, kd, ki = pid(d.w_uav, d.m)
    f = _freqs(d.dt, w_lo=d.w_uav / 100)
    pm, gm, wc = margins_of(translation_open_loop(att, d.m, kp, kd, ki, d.dt, d.latency, f), f)
    out["uav"] = dict(pm=pm, gm=gm, wc=wc)
    # the load loop: the load's force realised through the closed UAV loop (cables as rigid links)

    def uav_closed(z):
        Lz = translation_open_loop(att, d.m, kp, kd, ki, d.dt, d.latency, np.angle(z) / d.dt)
        return Lz / (1 + Lz) * z ** d.latency  # the reference path has no measurement delay

    kpL, kdL, kiL = pid(d.w_load, d.m_L)
    f = _freqs(d.dt, w_lo=d.w_load / 100)
    pm, gm, wc = margins_of(translation_open_loop(uav_closed, d.m_L, kpL, kdL, kiL, d.dt, d.latency, f), f)
    out["load"] = dict(pm=pm, gm=gm, wc=wc)
    return out

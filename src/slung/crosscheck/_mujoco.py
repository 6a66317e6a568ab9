"""The team and its load as a MuJoCo model, and slung's runs replayed in it.

The model (:func:`mjcf`) is built from the scenario alone, with none of slung's plant code:

* one free body per UAV: its mass and diagonal inertia (``team.mass``, ``team.inertia``), the
  inertia axes along the body axes, a site at the centre of mass whose z axis is the thrust axis;
* one free body for the load of ``load.mass``. A point mass (``load.kind = "point"``): MuJoCo
  needs a positive inertia, so it gets a tiny isotropic one (:data:`LOAD_INERTIA`, 1e-9 kg m^2),
  and its attachment sites sit at its centre, so the cables exert no torque on it and its
  rotation is decoupled. A rigid body (``"rigid"``): the scenario's inertia tensor (MuJoCo's
  ``fullinertia`` where it has products of inertia, which MuJoCo diagonalises to principal
  moments and axes itself), one site per cable at ``load.attachments`` in its body frame, and
  its initial attitude ``load.quaternion``; a replay starts it from the run's first row, its
  attitude and body rate included;
* one spatial tendon per cable from the UAV's site to the load's, ``limited`` with range
  [0, L_i]: a unilateral constraint that only pulls, active once the cable reaches L_i;
* per UAV four actuators on its site: the thrust f_i along the site's z axis and the body
  torques tau_i about its x, y and z axes (gear in the site frame, so the thrust follows the
  body at every integrator stage);
* gravity -z of ``sim.gravity``; contacts disabled (no body touches another), no air, no damping.

Cable stiffness: MuJoCo's constraints are soft. The tendon limits use ``solreflimit =
(2 h, 5)`` with h the MuJoCo time step: the smallest time constant MuJoCo accepts, and a damping
ratio of 5 (:data:`DAMPRATIO`), so that a taut event rebounds with about 1 % of its impact speed
(e^-2 = 13.5 % at MuJoCo's usual critical damping) where slung's is inelastic; and ``solimplimit =
(0.9999, 0.9999, 0.001, 0.5, 2)``, the largest impedance d MuJoCo allows. At rest the limit then
balances d k r = (1 - d) a0 with k = 1 / (d 2h 5)^2: a cable stretches by
r = (1 - d) d a0 (2h 5)^2, 1.4e-9 m for the paper's load under one UAV at h = 0.1 ms (the default,
``sim.control_dt`` / :data:`STEPS_PER_PERIOD`), a0 being the extension's acceleration without
the cable. A taut event is spread over a few time constants, so events closer together than
that are resolved as one simultaneous impact; refining h (``steps_per_period``) brings MuJoCo
towards slung's exact, time-ordered events.

Two checks run on that model:

* :func:`replay` (open loop): slung's recorded thrusts and torques, held over each control
  period (zero-order hold), drive the MuJoCo team from the run's first row, and the MuJoCo
  state after every period is compared with the run's next row (a rigid-body load's attitude
  too: slung's ``load_qw`` .. ``load_qz`` columns);
* :func:`closed_loop`: slung's own controller (and reference) is evaluated on MuJoCo's state
  every control period and its inputs drive MuJoCo, and the flight is compared with slung's
  run of the same scenario: the stronger check, in which each plant is closed by the same
  feedback. An open-loop replay could drift (the attitude under held torques is not stabilised,
  and an attitude difference turns into a position one through the thrust); on paper-smooth it
  does not measurably (3.7e-4 mm over 20 s, ``docs/crosscheck.md``).

Scenarios with real-world effects (``[world]``: wind, drag, rotor models, noise) or with
another cable model than ``pull-only`` are refused: the MuJoCo model has none of them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._config import Scenario
from ..errors import ConfigError

#: The load's inertia in the MuJoCo model, kg m^2 (isotropic); a point mass has none, MuJoCo needs one.
LOAD_INERTIA = 1e-9
#: MuJoCo time steps per control period.
STEPS_PER_PERIOD = 10
#: ``solimplimit`` of the cables: the largest impedance MuJoCo allows (0.9999), at every extension.
SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
#: ``solreflimit`` damping ratio of the cables. MuJoCo's limit is a spring-damper that can only pull,
#: so a taut event rebounds with the extension rate it has when the force would turn to a push:
#: e^-2 = 13.5 % of the impact speed at critical damping (1), about 1 / (4 dampratio^2) overdamped
#: (1 % at 5). slung's taut event is inelastic (0 %).
DAMPRATIO = 5.0
#: Tensions are not compared this many control periods either side of a taut event.
EVENT_WINDOW = 2


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise ConfigError("mujoco: not installed; the cross-check needs it (pip install 'slung[crosscheck]')") from None
    return mujoco


def _check(sc: Scenario) -> None:
    if not isinstance(sc, Scenario):
        raise ConfigError(f"sc: expected a slung.Scenario, got {type(sc).__name__}")
    from .. import world

    if world.enabled(sc.updated(faults=[])) or any(f.kind != "release" for f in sc.faults):
        raise ConfigError("sc: has real-world effects ([world]), which the MuJoCo model does not have")
    if sc.sim.cables != "pull-only":
        raise ConfigError(f"sim.cables: the MuJoCo model has pull-only cables only (got {sc.sim.cables!r})")


def _f(v) -> str:
    return " ".join(repr(float(x)) for x in np.ravel(v))


def mjcf(sc: Scenario, *, steps_per_period: int = STEPS_PER_PERIOD, timeconst: float | None = None,
         dampratio: float = DAMPRATIO, load_inertia=None, attach=None) -> str:
    """The MJCF text of the team and its load (see the module docstring for what it holds).

    Parameters
    ----------
    sc : Scenario
        The scenario whose masses, inertias, cable lengths, initial positions and gravity are used.
    steps_per_period : int
        MuJoCo time steps per control period: h = ``sim.control_dt`` / ``steps_per_period``.
    timeconst : float, optional
        The cables' ``solreflimit`` time constant, s; default 2 h, the stiffest MuJoCo accepts.
    dampratio : float
        The cables' ``solreflimit`` damping ratio; default :data:`DAMPRATIO`.
    load_inertia : float or array_like, optional
        The load's inertia about its centre of mass in its body frame, kg m^2: one value
        (isotropic), its diagonal (3,) or the full symmetric tensor (3, 3). Default: the scenario's
        ``load.inertia`` for a rigid-body load, :data:`LOAD_INERTIA` (isotropic) for a point mass.
        A tensor with products of inertia is written as MuJoCo's ``fullinertia`` (MuJoCo
        diagonalises it itself when it compiles the model: the principal moments become
        ``body_inertia`` and the principal axes ``body_iquat``); a diagonal one as ``diaginertia``.
    attach : array_like, optional
        (n, 3) cable attachment points on the load in its body frame, m. Default: the scenario's
        ``load.attachments`` for a rigid-body load (its centre where not given), all at the centre
        for a point mass.

    The load body starts at ``load.position`` with the attitude ``load.quaternion`` (level where not
    given); its initial body rate is a state, set by :meth:`MujocoTeam.set_state`.
    """
    _check(sc)
    if not (isinstance(steps_per_period, (int, np.integer)) and steps_per_period >= 1):
        raise ConfigError(f"steps_per_period: must be a positive integer (got {steps_per_period!r})")
    n = sc.team.n
    h = sc.sim.control_dt / steps_per_period
    tc = 2 * h if timeconst is None else float(timeconst)
    rigid = sc.load.kind == "rigid"
    if load_inertia is None:
        load_inertia = np.asarray(sc.load.inertia, float) if rigid else LOAD_INERTIA
    J_L = np.asarray(load_inertia, float)
    if J_L.shape == (3, 3):
        if not np.allclose(J_L, J_L.T, rtol=0, atol=1e-15 * max(1.0, np.abs(J_L).max())):
            raise ConfigError("load_inertia: a 3 x 3 inertia must be symmetric")
        diagonal = not J_L[np.triu_indices(3, 1)].any()
        inertia = (f'diaginertia="{_f(np.diag(J_L))}"' if diagonal else
                   f'fullinertia="{_f([J_L[0, 0], J_L[1, 1], J_L[2, 2], J_L[0, 1], J_L[0, 2], J_L[1, 2]])}"')
    elif J_L.shape in ((), (1,), (3,)):
        inertia = f'diaginertia="{_f(np.broadcast_to(J_L.ravel(), (3,)))}"'
    else:
        raise ConfigError(f"load_inertia: must be one value, a diagonal (3,) or a tensor (3, 3) "
                          f"(got shape {J_L.shape})")
    if attach is None:
        attach = sc.load.attachment_points(n) if rigid else np.zeros((n, 3))
    attach = np.asarray(attach, float).reshape(n, 3)
    quat = [1.0, 0.0, 0.0, 0.0] if sc.load.quaternion is None else np.asarray(sc.load.quaternion, float)
    g = sc.sim.gravity
    m, J, L = np.asarray(sc.team.mass, float), np.asarray(sc.team.inertia, float), np.asarray(sc.team.cable_length, float)
    x0 = np.asarray(sc.team.position, float)
    size = 0.05
    lines = [
        '<mujoco model="slung-team">',
        '  <compiler inertiafromgeom="false" angle="radian"/>',
        f'  <option timestep="{h!r}" integrator="RK4" gravity="0 0 {-g!r}" solver="Newton" iterations="100" '
        'tolerance="1e-12" density="0" viscosity="0">',
        '    <flag contact="disable"/>',
        '  </option>',
        '  <worldbody>',
    ]
    for i in range(n):
        lines += [
            f'    <body name="uav{i + 1}" pos="{_f(x0[i])}">',
            '      <freejoint/>',
            f'      <inertial pos="0 0 0" mass="{float(m[i])!r}" diaginertia="{_f(J[i])}"/>',
            f'      <geom type="box" size="{size} {size} {size / 4}" contype="0" conaffinity="0" mass="0"/>',
            f'      <site name="uav{i + 1}"/>',
            '    </body>',
        ]
    lines += [
        f'    <body name="load" pos="{_f(sc.load.position)}"'
        + ('>' if sc.load.quaternion is None else f' quat="{_f(quat)}">'),
        '      <freejoint/>',
        f'      <inertial pos="0 0 0" mass="{float(sc.load.mass)!r}" {inertia}/>',
        f'      <geom type="sphere" size="{size / 2}" contype="0" conaffinity="0" mass="0"/>',
    ]
    lines += [f'      <site name="load{i + 1}" pos="{_f(attach[i])}"/>' for i in range(n)]
    lines += ['    </body>', '  </worldbody>', '  <tendon>']
    for i in range(n):
        lines += [
            f'    <spatial name="cable{i + 1}" limited="true" range="0 {float(L[i])!r}" '
            f'solreflimit="{tc!r} {float(dampratio)!r}" solimplimit="{_f(SOLIMP)}">',
            f'      <site site="uav{i + 1}"/>',
            f'      <site site="load{i + 1}"/>',
            '    </spatial>',
        ]
    lines += ['  </tendon>', '  <actuator>']
    for i in range(n):
        for j, gear in enumerate(("0 0 1 0 0 0", "0 0 0 1 0 0", "0 0 0 0 1 0", "0 0 0 0 0 1")):
            name = ("thrust", "tau_x", "tau_y", "tau_z")[j]
            lines.append(f'    <general name="uav{i + 1}_{name}" site="uav{i + 1}" gear="{gear}"/>')
    lines += ['  </actuator>', '</mujoco>', '']
    return "\n".join(lines)


class MujocoTeam:
    """A scenario's team as a compiled MuJoCo model, with the state's addresses in it.

    Parameters
    ----------
    sc : Scenario
        The scenario (see :func:`mjcf`).
    steps_per_period : int
        MuJoCo time steps per control period.
    kw : dict
        Further keywords of :func:`mjcf` (``timeconst``, ``dampratio``, ``load_inertia``, ``attach``).

    Attributes
    ----------
    xml : str
        The MJCF text.
    model : mujoco.MjModel
        The compiled model.
    data : mujoco.MjData
        Its state.
    """

    def __init__(self, sc: Scenario, *, steps_per_period: int = STEPS_PER_PERIOD, **kw):
        mj = _mujoco()
        self.mj = mj
        self.scenario = sc
        self.n = sc.team.n
        self.steps_per_period = int(steps_per_period)
        self.xml = mjcf(sc, steps_per_period=steps_per_period, **kw)
        self.model = mj.MjModel.from_xml_string(self.xml)
        self.data = mj.MjData(self.model)
        bid = [mj.mj_name2id(self.model, mj.mjtObj.mjOBJ_BODY, f"uav{i + 1}") for i in range(self.n)]
        bid.append(mj.mj_name2id(self.model, mj.mjtObj.mjOBJ_BODY, "load"))
        jnt = [int(self.model.body_jntadr[b]) for b in bid]
        self._qadr = np.array([self.model.jnt_qposadr[j] for j in jnt])
        self._vadr = np.array([self.model.jnt_dofadr[j] for j in jnt])

    def set_state(self, x, v, q, w, x_L, v_L, w_L=None, q_L=None) -> None:
        """Put slung's state (SI; ``q`` scalar first, body to world; ``w`` in the body frame) into
        the MuJoCo data, the load level and not rotating unless ``q_L``/``w_L`` are given."""
        d, mj = self.data, self.mj
        mj.mj_resetData(self.model, d)
        x, v, q, w = (np.asarray(a, float) for a in (x, v, q, w))
        for i in range(self.n):
            a, b = self._qadr[i], self._vadr[i]
            d.qpos[a:a + 3], d.qpos[a + 3:a + 7] = x[i], q[i] / np.linalg.norm(q[i])
            d.qvel[b:b + 3], d.qvel[b + 3:b + 6] = v[i], w[i]  # free joint: world linear, body angular
        a, b = self._qadr[-1], self._vadr[-1]
        d.qpos[a:a + 3] = x_L
        d.qpos[a + 3:a + 7] = [1.0, 0, 0, 0] if q_L is None else q_L
        d.qvel[b:b + 3] = v_L
        d.qvel[b + 3:b + 6] = 0.0 if w_L is None else w_L
        mj.mj_forward(self.model, d)

    def state(self) -> dict:
        """The MuJoCo state as slung's fields (numpy): ``x, v, q, w, x_L, v_L``, and the load's
        attitude ``q_L`` (scalar first, body to world) and body rate ``w_L``."""
        d = self.data
        qa = np.stack([d.qpos[a:a + 7] for a in self._qadr[:-1]])
        va = np.stack([d.qvel[b:b + 6] for b in self._vadr[:-1]])
        a, b = self._qadr[-1], self._vadr[-1]
        return {"x": qa[:, :3].copy(), "v": va[:, :3].copy(), "q": qa[:, 3:].copy(), "w": va[:, 3:].copy(),
                "x_L": d.qpos[a:a + 3].copy(), "v_L": d.qvel[b:b + 3].copy(),
                "q_L": d.qpos[a + 3:a + 7].copy(), "w_L": d.qvel[b + 3:b + 6].copy()}

    def set_inputs(self, f, tau) -> np.ndarray:
        """Hold the thrusts ``f`` (n,) N and body torques ``tau`` (n, 3) N m from now on; returns the
        cable tensions (n,) N at the current state with these inputs (slung's row tension)."""
        ctrl = np.concatenate([np.asarray(f, float)[:, None], np.asarray(tau, float)], axis=1)
        self.data.ctrl[:] = ctrl.ravel()
        self.mj.mj_forward(self.model, self.data)
        return self.tensions()

    def release(self, i: int) -> None:
        """Let cable i (0-based) go: its tendon's range becomes unreachable (slung gives a released
        cable a length of 1e9 m, :data:`slung.world.RELEASED_LENGTH`), so it never pulls again."""
        from ..world._faults import RELEASED_LENGTH

        self.model.tendon_range[i, 1] = RELEASED_LENGTH

    def advance(self) -> None:
        """Advance one control period with the inputs held."""
        self.mj.mj_step(self.model, self.data, nstep=self.steps_per_period)

    def period(self, f, tau) -> None:
        """Advance one control period with the thrusts ``f`` (n,) N and body torques ``tau``
        (n, 3) N m held."""
        self.set_inputs(f, tau)
        self.advance()

    def tensions(self) -> np.ndarray:
        """(n,) cable tensions of the last evaluation: each tendon limit's constraint force, N (0 if slack)."""
        d = self.data
        T = np.zeros(self.n)
        for k in range(d.nefc):
            if d.efc_type[k] == self.mj.mjtConstraint.mjCNSTR_LIMIT_TENDON:
                T[d.efc_id[k]] += d.efc_force[k]
        return T

    def cable_lengths(self) -> np.ndarray:
        """(n,) distances |x_L - x_i| (the tendons' lengths), m."""
        return self.data.ten_length[: self.n].copy()


def _angle_deg(q1, q2):
    """Rotation angle between unit quaternions (..., 4), degrees."""
    dot = np.abs(np.sum(q1 * q2, axis=-1) / (np.linalg.norm(q1, axis=-1) * np.linalg.norm(q2, axis=-1)))
    return np.degrees(2 * np.arccos(np.clip(dot, -1.0, 1.0)))


def _turn_deg(q1, q2):
    """Rotation angle between unit quaternions (..., 4), degrees, as 2 atan2(|vec(q1* q2)|, |q1 . q2|):
    exact to rounding at every angle, where the arccos of :func:`_angle_deg` cannot resolve less than
    1.7e-6 deg (one rounding unit of the dot product below 1)."""
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    q2 = q2 / np.linalg.norm(q2, axis=-1, keepdims=True)
    w = np.sum(q1 * q2, axis=-1)
    v = q1[..., :1] * q2[..., 1:] - q2[..., :1] * q1[..., 1:] - np.cross(q1[..., 1:], q2[..., 1:])
    return np.degrees(2 * np.arctan2(np.linalg.norm(v, axis=-1), np.abs(w)))


class Deviation(NamedTuple):
    """MuJoCo against slung over a flight, per logged row.

    Attributes
    ----------
    t : numpy.ndarray
        (T,) times, s.
    load : numpy.ndarray
        (T,) |x_L(MuJoCo) - x_L(slung)|, m.
    uav : numpy.ndarray
        (T,) the largest over the UAVs of |x_i(MuJoCo) - x_i(slung)|, m.
    attitude : numpy.ndarray
        (T,) the largest over the UAVs of the rotation angle between the two attitudes, degrees.
    tension : numpy.ndarray
        (T,) the largest over the cables of the tension difference, N, at the row's state and
        inputs (MuJoCo's constraint force, which includes its soft-constraint reaction); 0 within
        :data:`EVENT_WINDOW` control periods of a taut event (see :func:`replay`).
    stretch : numpy.ndarray
        (T,) the largest cable length excess in MuJoCo, max(|p_i - x_i| - L_i, 0), m, with p_i the
        cable's end on the load (its centre for a point mass, x_L + R(q_L) r_i for a rigid body).
    load_attitude : numpy.ndarray or None
        (T,) the rotation angle between the rigid-body load's two attitudes, degrees (slung's
        ``load_qw``, ``load_qx``, ``load_qy``, ``load_qz``), measured by an atan2 that resolves
        angles down to rounding (``attitude``'s arccos bottoms out at 1.7e-6 deg, one rounding unit
        of the quaternions' dot product, and is kept as it is so that point-mass figures do not
        move); None for a point-mass load, which has none.
    """

    t: np.ndarray
    load: np.ndarray
    uav: np.ndarray
    attitude: np.ndarray
    tension: np.ndarray
    stretch: np.ndarray
    load_attitude: np.ndarray | None = None

    def upto(self, t_end: float) -> "Deviation":
        """The rows with t <= ``t_end`` (s)."""
        k = self.t <= t_end + 1e-12
        return Deviation(*(None if a is None else a[k] for a in self))

    def summary(self) -> dict:
        """The largest deviations: ``load_mm``, ``uav_mm``, ``position_mm`` (both), ``attitude_deg``
        (the UAVs'), ``tension_N``, ``stretch_mm``, and ``horizon_s``; for a rigid-body load also
        ``load_attitude_deg``."""
        load, uav = float(self.load.max()) * 1e3, float(self.uav.max()) * 1e3
        out = {"horizon_s": float(self.t[-1]), "load_mm": load, "uav_mm": uav, "position_mm": max(load, uav),
               "attitude_deg": float(self.attitude.max()), "tension_N": float(self.tension.max()),
               "stretch_mm": float(self.stretch.max()) * 1e3}
        if self.load_attitude is not None:
            out["load_attitude_deg"] = float(self.load_attitude.max())
        return out


def _rows(result):
    """The run's rows as arrays: t, x, v, q, w, x_L, v_L, f, tau, T."""
    log = result.log
    if log is None:
        raise ConfigError("result: keeps no rows (run it with keep_rows=True)")
    s = log["state"]
    a = lambda v: np.asarray(v, float)  # noqa: E731
    rows = dict(t=a(log["t"]), x=a(s.x), v=a(s.v), q=a(s.q), w=a(s.w), x_L=a(s.x_L), v_L=a(s.v_L),
                f=a(log["f"]), tau=a(log["tau"]), T=a(log["T"]), impulse=a(log["impulse"]))
    if hasattr(s, "q_L"):  # a rigid-body load: its attitude (the load_q* columns) and body rate (load_w*)
        rows.update(q_L=a(s.q_L), w_L=a(s.w_L))
    return rows


def _deviation(t, got, rows, T_mj, L, N, attach):
    """Rows 1..N of the run against MuJoCo's states after periods 0..N-1. The tensions are compared
    at the same states and inputs (MuJoCo's constraint force at the row's state with the inputs of
    the period it starts, as slung's row tension is), away from taut events: rows within :data:`EVENT_WINDOW` control
    periods of a period with a taut impulse in slung are left out (an impulse is an instant in
    slung and a force over about 2 h in MuJoCo, so their forces cannot be compared there)."""
    x, x_L, q = np.stack([g["x"] for g in got]), np.stack([g["x_L"] for g in got]), np.stack([g["q"] for g in got])
    rigid = "q_L" in rows
    if rigid:
        q_L = np.stack([g["q_L"] for g in got])
        ends = x_L[:, None, :] + np.einsum("tij,nj->tni", _rotmat(q_L), attach)
    else:
        ends = x_L[:, None, :]
    r = np.linalg.norm(ends - x, axis=-1)
    ev = rows["impulse"][: N + 1].max(axis=-1) > 0
    near = np.convolve(ev.astype(float), np.ones(2 * EVENT_WINDOW + 1), mode="same")[1: N + 1] > 0
    dT = np.abs(np.asarray(T_mj) - rows["T"][1: N + 1]).max(axis=-1)
    return Deviation(
        t=np.asarray(t),
        load=np.linalg.norm(x_L - rows["x_L"][1: N + 1], axis=-1),
        uav=np.linalg.norm(x - rows["x"][1: N + 1], axis=-1).max(axis=-1),
        attitude=_angle_deg(q, rows["q"][1: N + 1]).max(axis=-1),
        tension=np.where(near, 0.0, dT),
        stretch=np.maximum(r - L, 0.0).max(axis=-1),
        load_attitude=_turn_deg(q_L, rows["q_L"][1: N + 1]) if rigid else None,
    )


def _rotmat(q):
    """R(q) (..., 3, 3) of quaternions (..., 4), scalar first, body to world."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (q2**2 + q3**2), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)], -1),
        np.stack([2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1**2 + q3**2), 2 * (q2 * q3 - q0 * q1)], -1),
        np.stack([2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1**2 + q2**2)], -1),
    ], -2)


def _periods(rows, horizon, dt) -> int:
    """Control periods to run: the run's rows less the first, or fewer for a ``horizon`` (s)."""
    N = len(rows["t"]) - 1
    if horizon is not None:
        if not (math.isfinite(horizon) and horizon > 0):
            raise ConfigError(f"horizon: must be a positive number of seconds (got {horizon!r})")
        N = min(N, int(round(horizon / dt)))
    if N < 1:
        raise ConfigError("result: has fewer than two rows, nothing to compare")
    return N


def _start(team: MujocoTeam, rows, k=0):
    rigid = "q_L" in rows
    team.set_state(rows["x"][k], rows["v"][k], rows["q"][k], rows["w"][k], rows["x_L"][k], rows["v_L"][k],
                   w_L=rows["w_L"][k] if rigid else None, q_L=rows["q_L"][k] if rigid else None)


def _attach(team: MujocoTeam) -> np.ndarray:
    """The model's attachment points (n, 3) in the load's body frame, m."""
    return team.model.site_pos[-team.n:].copy()


def replay(result, *, horizon: float | None = None, steps_per_period: int = STEPS_PER_PERIOD,
           model: Scenario | None = None, **kw) -> Deviation:
    """Open-loop replay of a slung run in MuJoCo.

    From the run's first row, every control period the row's thrusts and body torques drive the
    MuJoCo team (held over the period), and its state at the period's end is compared with the
    next row. The deviation's rows are rows 1.. of the run (the first is the common start).

    Parameters
    ----------
    result : slung.Result
        A run with its rows (``keep_rows``), of a scenario :func:`mjcf` accepts.
    horizon : float, optional
        Replay only this long, s (default the whole run).
    steps_per_period : int
        MuJoCo time steps per control period.
    model : Scenario, optional
        The scenario the MuJoCo model is built from (default the run's own): another one measures
        what a model error does to the replay.
    kw : dict
        Further keywords of :func:`mjcf`.
    """
    sc = result.scenario
    team = MujocoTeam(sc if model is None else model, steps_per_period=steps_per_period, **kw)
    if sc.sim.log_every != 1:
        raise ConfigError("result: a replay needs every control period's row (sim.log_every = 1)")
    rows = _rows(result)
    N = _periods(rows, horizon, sc.sim.control_dt)
    releases = _releases(sc, rows["t"])
    _start(team, rows)
    for i in releases.get(0, ()):
        team.release(i)
    team.set_inputs(rows["f"][0], rows["tau"][0])
    got, T_mj = [], []
    for k in range(N):
        team.advance()
        got.append(team.state())
        for i in releases.get(k + 1, ()):
            team.release(i)
        T_mj.append(team.set_inputs(rows["f"][k + 1], rows["tau"][k + 1]))
    L = np.tile(np.asarray(sc.team.cable_length, float), (N, 1))  # row k + 1's lengths; a released cable has none
    for k, cables in releases.items():
        L[max(k, 0):, cables] = np.inf
    return _deviation(rows["t"][1:N + 1], got, rows, T_mj, L, N, _attach(team))


def _releases(sc: Scenario, t) -> dict[int, list[int]]:
    """Row k -> the cables (0-based) released from the period that row k starts: slung's rule, the
    first control step with t >= time - 1e-9 s (:mod:`slung.world._faults`)."""
    out: dict[int, list[int]] = {}
    for f in sc.faults:
        k = int(np.argmax(t >= f.time - 1e-9)) if np.any(t >= f.time - 1e-9) else None
        if k is not None:
            out.setdefault(k, []).append(f.agent - 1)
    return out


def closed_loop(result, *, horizon: float | None = None, steps_per_period: int = STEPS_PER_PERIOD,
                **kw) -> Deviation:
    """slung's controller flying the MuJoCo team, against slung's own run of the scenario.

    Every control period the run's reference and controller (the same plug-ins, parameters and
    initial memory that slung's run used, evaluated on MuJoCo's state) give the inputs, held over
    the period in MuJoCo. The deviation compares MuJoCo's state at row k's time with row k, for rows 1..

    Parameters
    ----------
    result : slung.Result
        slung's run of the scenario, with its rows.
    horizon : float, optional
        Fly only this long, s (default the whole run).
    steps_per_period : int
        MuJoCo time steps per control period.
    kw : dict
        Further keywords of :func:`mjcf`.
    """
    import jax
    import jax.numpy as jnp

    from ..dynamics import BodyState, State
    from ..sim._build import build

    sc = result.scenario
    if sc.sim.log_every != 1:
        raise ConfigError("result: the comparison needs every control period's row (sim.log_every = 1)")
    if sc.faults:
        raise ConfigError("sc: has [[faults]]; a released cable is cross-checked open loop (replay), where the "
                          "controller's knowledge of it is in the recorded inputs")
    team = MujocoTeam(sc, steps_per_period=steps_per_period, **kw)
    # the run's own plug-ins (a controller or reference passed to simulate), else the scenario's
    b = result.built if result.built is not None else build(sc)
    rows = _rows(result)
    dt = b.dt

    @jax.jit
    def control(t, s, mem):
        ref = b.reference.derivatives(t, b.ref)
        u, mem2, _ = b.controller(t, s, ref, b.control, mem)
        return u.f, u.tau, mem2

    _start(team, rows)
    mem = b.memory0
    N = _periods(rows, horizon, dt)

    def inputs(k):
        nonlocal mem
        st = team.state()
        if "q_L" in rows:  # a rigid-body load: the controller reads its pose too
            s = BodyState(*(jnp.asarray(st[key]) for key in ("x", "v", "q", "w", "x_L", "v_L", "q_L", "w_L")))
        else:
            s = State(*(jnp.asarray(st[key]) for key in ("x", "v", "q", "w", "x_L", "v_L")))
        f, tau, mem = control(jnp.asarray(k * dt), s, mem)
        return team.set_inputs(np.asarray(f), np.asarray(tau))

    inputs(0)
    got, T_mj = [], []
    for k in range(N):
        team.advance()
        got.append(team.state())
        T_mj.append(inputs(k + 1))
    return _deviation(rows["t"][1:N + 1], got, rows, T_mj, np.asarray(sc.team.cable_length), N, _attach(team))


def first_divergence(dev: Deviation, *, position: float, attitude: float) -> float:
    """The first time (s) at which the position deviation exceeds ``position`` (m) or the attitude one
    ``attitude`` (deg), a UAV's or a rigid-body load's; ``inf`` when it never does.

    Parameters
    ----------
    dev : Deviation
        A comparison.
    position : float
        Position threshold, m.
    attitude : float
        Attitude threshold, degrees.
    """
    att = dev.attitude if dev.load_attitude is None else np.maximum(dev.attitude, dev.load_attitude)
    bad = (np.maximum(dev.load, dev.uav) > position) | (att > attitude)
    return float(dev.t[np.argmax(bad)]) if bad.any() else math.inf

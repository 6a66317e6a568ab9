"""Scenario configuration: validated, SI units, editable as TOML.

A :class:`Scenario` is the whole description of a run. Per-agent fields are lists of length
``team.n``; gains may be given once (a 3-vector, shared by all agents) or per agent. Every
field is checked on construction, and a bad field raises :class:`ConfigError` with a one-line
message that names it.
"""

from __future__ import annotations

import math
import re
import typing
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import (AfterValidator, BaseModel, ConfigDict, Field, ValidationError, field_validator,
                      model_validator)

Vec3 = list[float]

from .world._config import Actuators, Aero, Fault, Sensors, Wind, check_world, tables_apart  # noqa: E402


from .errors import ConfigError  # noqa: E402,F401  (its old home; raised throughout this module)


#: Limits on the work one run may ask for (a larger value is a typo, not a simulation).
MAX_SUBSTEPS = 10_000
MAX_CONTROL_STEPS = 100_000_000
MAX_PLANT_STEPS = 1_000_000_000
#: Sizes that shape a buffer of the compiled program (rows kept, agents, listed events) have
#: fixed upper bounds too; the memory they need together is estimated before compiling
#: (:mod:`slung._memory`). sim.log_every is at most MAX_CONTROL_STEPS (a larger value keeps the
#: first row only, as MAX_CONTROL_STEPS does); sensors.latency is bounded in slung.world.
MAX_AGENTS = 1_000_000
MAX_EVENTS = 10_000  # [[faults]] and [[wind.gusts]] entries each
#: A scenario name is a label: it names runs/<name>, so it is never a path.
NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
#: Relative slack on |x_L - x_i| <= L_i at the start (rounding in the printed positions).
STRETCH_RTOL = 1e-6
#: a cable within this fraction of its length at the start counts as taut (its extension rate is checked)
TAUT_START_RTOL = 1e-6
#: the largest extension rate, m/s, a taut cable may start with (rounding)
TAUT_START_RATE = 1e-9


class _Strict(BaseModel):
    # strict: a number field takes an int or a float, never a bool or a string
    model_config = ConfigDict(extra="forbid", validate_assignment=False, strict=True)


def _finite(name: str, values) -> None:
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite (got NaN or inf)")


def _vec3(v):
    if len(v) != 3:
        raise ValueError(f"must have 3 components, got {len(v)}")
    if not np.all(np.isfinite(np.asarray(v, dtype=float))):
        raise ValueError("must be finite (got NaN or inf)")
    return v


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _gain_shape(v: list) -> list:
    """A shared 3-vector or a list of per-agent 3-vectors, as floats (the count is checked later)."""
    try:
        if all(_is_num(x) for x in v):
            return [float(x) for x in v]
        if v and all(isinstance(x, list) and all(_is_num(y) for y in x) for x in v):
            return [[float(y) for y in x] for x in v]
    except OverflowError:
        raise ValueError("must be finite (a number too large for a float)") from None
    raise ValueError("must be a 3-vector of numbers or a list of 3-vectors (one per agent)")


#: Gains: one 3-vector shared by all agents, or one 3-vector per agent.
GainVec = Annotated[list, AfterValidator(_gain_shape)]


class LoadPose(_Strict):
    """The rigid-body load's attitude reference and gains for ``controller.law = "pose"``."""

    k_R: Vec3 = Field([9.0, 9.0, 9.0], description="attitude gain, 1/s^2 (times the inertia's diagonal)")
    k_W: Vec3 = Field([6.0, 6.0, 6.0], description="body-rate gain, 1/s (times the inertia's diagonal)")
    yaw: float = Field(0.0, description="yaw turn of the desired attitude, deg")
    yaw_start: float = Field(0.0, description="time the yaw turn starts, s")
    yaw_duration: float = Field(1.0, description="length of the yaw turn (a minimum-jerk blend), s")

    @field_validator("k_R", "k_W")
    @classmethod
    def _gain(cls, v):
        _vec3(v)
        if any(x < 0 for x in v):
            raise ValueError("must be non-negative")
        return v

    @field_validator("yaw", "yaw_start")
    @classmethod
    def _fin(cls, v):
        if not math.isfinite(v):
            raise ValueError("must be finite")
        return v

    @field_validator("yaw_duration")
    @classmethod
    def _dur(cls, v):
        if not (math.isfinite(v) and v > 0):
            raise ValueError("must be a positive finite number")
        return v


class Load(_Strict):
    """The payload: a point mass (``kind = "point"``, the default) or a rigid body (``"rigid"``)
    with an inertia tensor and one cable attachment point per UAV, both in its body frame."""

    kind: Literal["point", "rigid"] = Field("point", description="payload model: point mass or rigid body")
    mass: float = Field(0.225, description="load mass m_L, kg")
    position: Vec3 = Field([0.0, 0.0, 0.0], description="initial load position x_L (rigid: its centre of mass), m")
    velocity: Vec3 = Field([0.0, 0.0, 0.0], description="initial load velocity, m/s")
    inertia: list[Vec3] | None = Field(
        None, description="rigid: 3 x 3 inertia tensor about the centre of mass, body frame, kg m^2")
    attachments: list[Vec3] | None = Field(
        None, description="rigid: cable attachment points r_i in the body frame, one per UAV, m (default the centre)")
    quaternion: list[float] | None = Field(
        None, description="rigid: initial attitude [q0,q1,q2,q3], body to world, scalar first (default level)")
    body_rate: Vec3 | None = Field(None, description="rigid: initial body rate, rad/s (default 0)")
    pose: LoadPose | None = Field(None, description="rigid: attitude reference and gains of controller.law = pose")

    @field_validator("mass")
    @classmethod
    def _pos(cls, v):
        if not (math.isfinite(v) and v > 0):
            raise ValueError("must be a positive finite number")
        return v

    _v3 = field_validator("position", "velocity")(lambda cls, v: _vec3(v))

    @field_validator("body_rate")
    @classmethod
    def _rate(cls, v):
        return None if v is None else _vec3(v)

    @field_validator("inertia")
    @classmethod
    def _inertia(cls, v):
        if v is None:
            return v
        J = np.asarray(v, dtype=float)
        if J.shape != (3, 3):
            raise ValueError(f"must be a 3 x 3 tensor (3 rows of 3), got shape {J.shape}")
        if not np.all(np.isfinite(J)):
            raise ValueError("must be finite (got NaN or inf)")
        if np.max(np.abs(J - J.T)) > 1e-9 * max(1e-300, np.max(np.abs(J))):
            raise ValueError("must be symmetric")
        ev = np.linalg.eigvalsh(J)
        if ev[0] <= 0:
            raise ValueError(f"must be positive definite (smallest principal moment {ev[0]:.3g} kg m^2)")
        if ev[2] > (ev[0] + ev[1]) * (1 + 1e-9):
            raise ValueError(f"principal moments {ev[0]:.3g}, {ev[1]:.3g}, {ev[2]:.3g} kg m^2 break the triangle "
                             f"inequality (no rigid body has them)")
        return v

    @field_validator("attachments")
    @classmethod
    def _att(cls, v):
        if v is None:
            return v
        for i, r in enumerate(v):
            if len(r) != 3 or not np.all(np.isfinite(np.asarray(r, dtype=float))):
                raise ValueError(f"entry {i}: must be a finite 3-vector")
        return v

    @field_validator("quaternion")
    @classmethod
    def _quat(cls, v):
        if v is None:
            return v
        q = np.asarray(v, dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)) or abs(np.linalg.norm(q) - 1) > 1e-6:
            raise ValueError("must be a finite unit quaternion [q0, q1, q2, q3] (norm 1 within 1e-6)")
        return v

    @model_validator(mode="after")
    def _kind(self):
        if self.kind == "point":
            for name in ("inertia", "attachments", "quaternion", "body_rate", "pose"):
                if getattr(self, name) is not None:
                    raise ValueError(f"load.{name}: only applies to load.kind = \"rigid\"")
        elif self.inertia is None:
            raise ValueError("load.inertia: required when load.kind = \"rigid\" (3 x 3, kg m^2)")
        return self

    def pose_gains(self) -> LoadPose:
        """``load.pose``, or its defaults."""
        return LoadPose() if self.pose is None else self.pose

    def attachment_points(self, n: int) -> np.ndarray:
        """The attachment points r_i (n, 3), m, body frame (the centre where not given)."""
        return np.zeros((n, 3)) if self.attachments is None else np.asarray(self.attachments, dtype=float)

    def rotation(self) -> np.ndarray:
        """R(q_L) at the start, (3, 3); the identity for a point mass."""
        if self.quaternion is None:
            return np.eye(3)
        q0, q1, q2, q3 = np.asarray(self.quaternion, float) / np.linalg.norm(self.quaternion)
        return np.array([
            [1 - 2 * (q2**2 + q3**2), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
            [2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1**2 + q3**2), 2 * (q2 * q3 - q0 * q1)],
            [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1**2 + q2**2)],
        ])


class TeamConfig(_Strict):
    """The quadrotors and their cables. Every list has one entry per agent."""

    n: int = Field(3, description="number of UAVs")
    preset: Literal["crazyflie-2.1", "hummingbird", "paper"] | None = Field(
        None, description="vehicle preset (slung.presets): fills mass, inertia and [actuators] figures left out")
    mass: list[float] = Field(description="UAV masses m_i, kg")
    inertia: list[Vec3] = Field(description="diagonal of each inertia J_i, kg m^2")
    cable_length: list[float] = Field(description="cable lengths L_i, m")
    position: list[Vec3] = Field(description="initial UAV positions x_i, m")
    velocity: list[Vec3] | None = Field(None, description="initial UAV velocities, m/s (default 0)")
    quaternion: list[list[float]] | None = Field(
        None, description="initial unit quaternions [q0,q1,q2,q3], scalar first (default level)"
    )
    body_rate: list[Vec3] | None = Field(None, description="initial body rates, rad/s (default 0)")

    @field_validator("n")
    @classmethod
    def _n(cls, v):
        if not 1 <= v <= MAX_AGENTS:
            raise ValueError(f"must be an integer from 1 to {MAX_AGENTS:.0e} (got {v})")
        return v

    @model_validator(mode="after")
    def _lengths(self):
        n = self.n
        for name in ("mass", "inertia", "cable_length", "position", "velocity", "quaternion", "body_rate"):
            val = getattr(self, name)
            if val is None:
                continue
            if len(val) != n:
                raise ValueError(f"team.{name}: has {len(val)} entries but team.n = {n}")
            _finite(f"team.{name}", val)
        for name in ("mass", "cable_length"):
            if any(not (x > 0) for x in getattr(self, name)):
                raise ValueError(f"team.{name}: every entry must be positive")
        for i, J in enumerate(self.inertia):
            if len(J) != 3 or any(not (x > 0) for x in J):
                raise ValueError(f"team.inertia[{i}]: must be 3 positive numbers (diagonal, kg m^2)")
        for name in ("position", "velocity", "body_rate"):
            val = getattr(self, name)
            if val is not None:
                for i, v in enumerate(val):
                    if len(v) != 3:
                        raise ValueError(f"team.{name}[{i}]: must have 3 components")
        if self.quaternion is not None:
            for i, q in enumerate(self.quaternion):
                if len(q) != 4:
                    raise ValueError(f"team.quaternion[{i}]: must have 4 components")
                nq = float(np.linalg.norm(q))
                if abs(nq - 1.0) > 1e-6:
                    raise ValueError(f"team.quaternion[{i}]: must be a unit quaternion (norm {nq:.6g})")
        return self


class PID(_Strict):
    """Per-axis PID gains. Each is a 3-vector shared by all agents, or one 3-vector per agent."""

    kp: GainVec = Field(description="proportional gains k_p, N/m")
    kd: GainVec = Field(description="derivative gains k_d, N s/m")
    ki: GainVec = Field(description="integral gains k_i, N/(m s)")


class Attitude(_Strict):
    """Quaternion sliding-surface attitude control (`control:attitude`), diagonal gains."""

    rho: GainVec = Field([62.5] * 3, description="rho_i diagonal, 1/s")
    kd: GainVec = Field([16.0] * 3, description="K_di diagonal, N m s/rad")
    beta: GainVec = Field([0.0] * 3, description="beta_i diagonal, N m")
    gamma: GainVec = Field([1.0] * 3, description="gamma_i diagonal, s/rad")
    rate_error: Literal["paper", "frame-consistent"] = Field(
        "paper", description="Omega_e = Omega - Omega_d (paper) or Omega - R_e' Omega_d"
    )
    law: str = Field("quaternion", description="attitude law: quaternion (control:attitude) or a registered name")
    k_R: GainVec = Field([500.0] * 3, description="SO(3) law (law = so3): k_R diagonal, N m/rad")
    k_W: GainVec = Field([16.0] * 3, description="SO(3) law (law = so3): k_W diagonal, N m s/rad")

    @field_validator("law")
    @classmethod
    def _law(cls, v):
        from ._registry import ATTITUDE_LAWS

        return ATTITUDE_LAWS.check(v)


class UavPID(PID):
    """The UAV position PID (`control:ui`), with the printed derivative term as an option."""

    alpha_rate_term: bool = Field(
        True, description="keep the printed -k_d L_i dalpha_id term of nu_i (true, as printed) or drop it"
    )
    feedforward: Literal["load", "uav"] = Field(
        "load", description="acceleration feed-forward of u_i: load (m_i ddx_Ld, as printed) or uav (m_i ddx_id)"
    )
    drag_feedforward: bool = Field(
        False, description="add the rotor drag at the desired velocity, R_i D_i R_i' dx_id (controller.uav_drag)"
    )
    observer: float = Field(
        0.0, description="bandwidth of the team's external-force observer, rad/s (0: off; opt-in)"
    )


class GeometricConfig(_Strict):
    """Gains of the geometric controller (``controller.law = "geometric"``, Lee et al.).

    Load gains are per unit load mass and cable gains per unit m_i l_i, so they are rates
    that suit any team size; the attitude gains are those of the SO(3) law on every UAV.
    """

    k_x: list[float] = Field([16.0] * 3, description="load position gain k_x, 1/s^2 (times m_L)")
    k_v: list[float] = Field([8.0] * 3, description="load velocity gain k_v, 1/s (times m_L)")
    k_i: list[float] = Field([0.0] * 3, description="load integral gain k_i, 1/s^3 (times m_L)")
    k_q: float = Field(100.0, description="cable direction gain k_q, 1/s^2 (times m_i l_i)")
    k_w: float = Field(20.0, description="cable angular-rate gain k_w, 1/s (times m_i l_i)")
    k_R: GainVec = Field([500.0] * 3, description="attitude gain k_R diagonal, N m/rad")
    k_W: GainVec = Field([6.0] * 3, description="attitude rate gain k_W diagonal, N m s/rad")
    feedforward: Literal["rate", "full", "none"] = Field(
        "rate", description="attitude feed-forward: rate (W_d), full (W_d and dW_d) or none"
    )
    k_iq: float = Field(
        0.0, description="UAV integral gain k_iq, 1/s^3 (times m_i): of each UAV's offset from x_L - l_i q_id"
    )
    drag_feedforward: bool = Field(
        False, description="add the rotor drag at the UAV's desired velocity, R_i D_i R_i' dx_id (controller.uav_drag)"
    )
    observer: float = Field(
        0.0, description="bandwidth of the team's external-force observer, rad/s (0: off)"
    )


class GeometricRigidConfig(_Strict):
    """Gains of the geometric controller for a rigid-body load (``controller.law = "geometric-rigid"``,
    Lee 2018). All are closed-loop rates: load gains per unit load mass (position) or per unit of the
    inertia's diagonal (attitude), cable gains per unit m_i l_i. Defaults: the load's position and
    attitude loops critically damped at 4 rad/s, the cable loop at 10 rad/s (2.5 x faster), the
    UAVs' attitude those of the point-mass geometric controller (about 150 rad/s)."""

    k_x: list[float] = Field([16.0] * 3, description="load position gain k_x, 1/s^2 (times m_L)")
    k_v: list[float] = Field([8.0] * 3, description="load velocity gain k_v, 1/s (times m_L)")
    k_i: list[float] = Field([0.0] * 3, description="load integral gain k_i, 1/s^3 (times m_L)")
    k_R: list[float] = Field([16.0] * 3, description="load attitude gain k_R, 1/s^2 (times the inertia's diagonal)")
    k_W: list[float] = Field([8.0] * 3, description="load body-rate gain k_W, 1/s (times the inertia's diagonal)")
    k_q: float = Field(100.0, description="cable direction gain k_q, 1/s^2 (times m_i l_i)")
    k_w: float = Field(20.0, description="cable angular-rate gain k_w, 1/s (times m_i l_i)")
    uav_k_R: GainVec = Field([500.0] * 3, description="UAV attitude gain k_R diagonal, N m/rad")
    uav_k_W: GainVec = Field([6.0] * 3, description="UAV attitude rate gain k_W diagonal, N m s/rad")
    feedforward: Literal["rate", "full", "none"] = Field(
        "rate", description="UAV attitude feed-forward: rate (W_d), full (W_d and dW_d) or none"
    )
    spread: Literal["allocation", "min-norm"] = Field(
        "allocation", description="cable-force spread: allocation (the point-mass split plus the grasp matrix's "
                                  "least correction) or min-norm (the paper's)"
    )


class GainsConfig(_Strict):
    """The controllers' gains, and which named set a run flies with (``set``): ``printed`` (these
    values as they are; the paper's Table by default), ``hardware`` (derived from the actuators,
    sensing and control period, ``slung.control._gains``, see the Gains that fit the hardware page; these values are then not used) or
    ``auto`` (``hardware`` when ``[actuators]`` is on, else ``printed``)."""

    set: Literal["auto", "printed", "hardware"] = Field(
        "auto", description="gain set: auto (hardware with [actuators], else printed) | printed | hardware")
    load: PID = PID(kp=[9.0] * 3, kd=[3.5] * 3, ki=[0.2] * 3)
    uav: UavPID = UavPID(kp=[40.0, 40.0, 60.0], kd=[10.0, 10.0, 12.0], ki=[2.0, 2.0, 4.0])
    attitude: Attitude = Attitude()
    geometric: GeometricConfig = GeometricConfig()
    geometric_rigid: GeometricRigidConfig = GeometricRigidConfig()


class ReferenceConfig(_Strict):
    """Desired load trajectory x_Ld(t).

    ``spiral`` is the paper's `eq:traj`: centre + [r(1 - cos wt), r sin wt, c t] with
    w = 2 pi / period.  ``circle`` is the same with c = 0; ``hover`` holds ``center``.
    ``warp`` > 0 time-warps the reference, t -> s(t), so it starts at rest and joins the
    printed trajectory with unit speed after ``warp`` seconds (s is C^3).
    """

    kind: Literal["spiral", "circle", "hover"] = Field("spiral", description="spiral | circle | hover")
    center: Vec3 = Field([0.0, 0.0, 0.0], description="offset added to the trajectory, m")
    radius: float = Field(1.0, description="m")
    period: float = Field(5.0, description="s")
    climb_rate: float = Field(0.1, description="m/s")
    warp: float = Field(0.0, description="length of the smooth start, s (0 = as printed)")

    @field_validator("radius", "climb_rate", "warp")
    @classmethod
    def _nonneg(cls, v):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError("must be a non-negative finite number")
        return v

    @field_validator("period")
    @classmethod
    def _period(cls, v):
        if not (math.isfinite(v) and v > 0):
            raise ValueError("must be a positive finite number")
        return v

    _c = field_validator("center")(lambda cls, v: _vec3(v))


class AllocationConfig(_Strict):
    """How the load's virtual control is split into desired cable forces T_id alpha_id.

    ``paper``: agents 1..n-1 hold the fixed force -(m_L g / n) a_i along their nominal
    direction a_i, agent n takes the remainder (`eq:t1`..`eq:t3`).
    ``min-norm``: minimise sum_i |P_i^perp t_i|^2 w + (a_i . t_i)^2 subject to sum t_i = -u_L;
    with ``weight`` = 1 this is the minimum-norm (equal) split, which sends every UAV to the
    same point above the load; larger weights keep each cable nearer its nominal direction a_i.
    Nominal directions default to the initial cable directions (UAV towards load).
    """

    method: str = Field("paper", description="paper | min-norm | a registered allocation")
    weight: float = Field(10.0, description="min-norm off-direction penalty w >= 1")
    directions: list[Vec3] | None = Field(None, description="nominal unit directions a_i, UAV to load")
    # Constraints of the qp and min-thrust allocations (slung.allocation_qp).
    tension_min: float = Field(0.1, description="qp/min-thrust: lower bound of a_i . t_i (taut margin), N")
    tension_max: float = Field(20.0, description="qp/min-thrust: upper bound of a_i . t_i, N")
    cone_deg: float = Field(45.0, description="qp/min-thrust: max angle of a cable from the vertical, deg")
    thrust_max: float = Field(12.0, description="qp/min-thrust: limit of the feed-forward thrust, N")
    thrust_tilt_deg: float = Field(40.0, description="qp/min-thrust: half-angle of the thrust cylinder, deg")
    separation: float = Field(0.5, description="qp/min-thrust: min distance of desired UAV positions, m")
    separation_reach: float | None = Field(
        None, description="qp/min-thrust: pairs closer than this at t = 0 get a separation row, m "
        "(default: all pairs for n <= 20, else 4 x separation)")

    @field_validator("weight")
    @classmethod
    def _w(cls, v):
        if not (math.isfinite(v) and v >= 1):
            raise ValueError("must be a finite number >= 1")
        return v

    @field_validator("tension_min", "tension_max", "thrust_max", "separation_reach")
    @classmethod
    def _positive(cls, v):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError("must be a positive finite number")
        return v

    @field_validator("separation")
    @classmethod
    def _nonneg(cls, v):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError("must be a finite number >= 0")
        return v

    @field_validator("cone_deg", "thrust_tilt_deg")
    @classmethod
    def _angle(cls, v):
        if not (math.isfinite(v) and 0 < v < 90):
            raise ValueError("must be an angle in (0, 90) degrees")
        return v

    @model_validator(mode="after")
    def _tension_order(self):
        if self.tension_max <= self.tension_min:
            raise ValueError("allocation.tension_max: must exceed allocation.tension_min")
        return self

    @field_validator("method")
    @classmethod
    def _method(cls, v):
        from ._registry import ALLOCATIONS

        return ALLOCATIONS.check(v)


class ControllerConfig(_Strict):
    """Which controller flies the team, and the sign of its load law."""

    law: str = Field("paper", description="paper (the hierarchical controller) or a registered controller")
    load_sign: Literal["consistent", "printed"] = Field(
        "consistent", description="u_L sign: consistent (erratum 1) or printed (the load falls)"
    )
    # model error: the controller's masses may differ from the plant's (which always uses the true ones)
    load_mass: float | None = Field(None, description="load mass the controller assumes, kg (default the true one)")
    uav_mass: float | list[float] | None = Field(
        None, description="UAV masses the controller assumes, kg, shared or per agent (default the true ones)"
    )
    uav_drag: Vec3 | list[Vec3] | None = Field(
        None, description="body-frame rotor drag diagonal the controller assumes, N s/m, shared or per agent "
                          "(default aero.uav_drag)"
    )

    @field_validator("load_mass")
    @classmethod
    def _model_mass(cls, v):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError("must be a positive finite number")
        return v

    @field_validator("uav_drag")
    @classmethod
    def _model_drag(cls, v):
        return v if v is None else Aero._D(v)

    @field_validator("uav_mass")
    @classmethod
    def _model_masses(cls, v):
        vals = [v] if isinstance(v, (int, float)) else (v or [])
        if any(not (math.isfinite(x) and x > 0) for x in vals):
            raise ValueError("every mass must be a positive finite number")
        return v

    @field_validator("law")
    @classmethod
    def _law(cls, v):
        from ._registry import CONTROLLERS

        return CONTROLLERS.check(v)


class Sim(_Strict):
    """How the run is simulated and recorded: its length, rates, cable model, limits and what it logs."""

    duration: float = Field(20.0, description="s")
    control_dt: float = Field(0.001, description="control period (zero-order hold), s")
    substeps: int = Field(1, description="RK4 plant steps per control period")
    log_every: int = Field(
        1, description="write every k-th control step to the trajectory; metrics use every step"
    )
    log_signals: bool = Field(
        True, description="keep the controller's own signals (desired attitudes and rates, the error state "
        "chi, ...) in the rows; false halves a row and makes the step faster, and a run's certification "
        "check needs them"
    )
    gravity: float = Field(9.81, description="m/s^2")
    settle_time: float = Field(5.0, description="metrics split transient / steady at this time, s")
    divergence_bound: float = Field(1e3, description="a state component beyond this (SI) means diverged")
    cables: str = Field(
        "pull-only", description="pull-only (physical) | rigid (bilateral rods, may push) | a registered model"
    )
    on_failure: Literal["stop", "record"] = Field(
        "stop", description="stop at the first failure, or record it and go on (a divergence always stops)"
    )
    seed: int = Field(0, description="seed of the random numbers (turbulence, sensor noise)")

    @field_validator("cables")
    @classmethod
    def _cables(cls, v):
        from ._registry import CABLE_MODELS

        return CABLE_MODELS.check(v)

    @field_validator("duration", "control_dt", "gravity", "divergence_bound")
    @classmethod
    def _pos(cls, v):
        if not (math.isfinite(v) and v > 0):
            raise ValueError("must be a positive finite number")
        return v

    @field_validator("settle_time")
    @classmethod
    def _nn(cls, v):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError("must be a non-negative finite number")
        return v

    @field_validator("substeps")
    @classmethod
    def _sub(cls, v):
        if not 1 <= v <= MAX_SUBSTEPS:
            raise ValueError(f"must be an integer from 1 to {MAX_SUBSTEPS}")
        return v

    @field_validator("log_every")
    @classmethod
    def _log_every(cls, v):
        if not 1 <= v <= MAX_CONTROL_STEPS:
            raise ValueError(f"must be an integer from 1 to {MAX_CONTROL_STEPS:.0e} control steps (got {v})")
        return v


class Scenario(_Strict):
    """A complete, runnable description of one simulation."""

    name: str = Field("custom", description="scenario name (default output directory)")
    description: str = Field("", description="free text")
    load: Load = Load()
    team: TeamConfig
    gains: GainsConfig = GainsConfig()
    reference: ReferenceConfig = ReferenceConfig()
    allocation: AllocationConfig = AllocationConfig()
    controller: ControllerConfig = ControllerConfig()
    sim: Sim = Sim()
    # real-world effects (slung.world), all off by default
    wind: Wind = Wind()
    aero: Aero = Aero()
    actuators: Actuators = Actuators()
    sensors: Sensors = Sensors()
    faults: list[Fault] = Field([], description="agent failures")

    @model_validator(mode="before")
    @classmethod
    def _preset(cls, data):  # team.preset fills what the scenario leaves out (slung.presets)
        from .presets import fill

        return fill(data)

    @model_validator(mode="after")
    def _world(self):
        check_world(self)
        um = self.controller.uav_mass
        if isinstance(um, list) and len(um) != self.team.n:
            raise ValueError(f"controller.uav_mass: has {len(um)} entries but team.n = {self.team.n}")
        ud = self.controller.uav_drag
        if ud is not None and np.asarray(ud, float).ndim == 2 and len(ud) != self.team.n:
            raise ValueError(f"controller.uav_drag: has {len(ud)} entries but team.n = {self.team.n}")
        return self

    @field_validator("name")
    @classmethod
    def _label(cls, v):
        # the name becomes runs/<name>: a label only, never a path (no '/', '..', '', absolute)
        if not NAME_RE.fullmatch(v):
            raise ValueError(f"must be 1 to 64 letters, digits, '-', '_' or '.', not starting with '.' "
                             f"(got {v[:80]!r})")
        return v

    @model_validator(mode="after")
    def _steps(self):
        s = self.sim
        steps = s.duration / s.control_dt
        if not math.isfinite(steps) or round(steps) > MAX_CONTROL_STEPS:
            raise ValueError(f"sim.control_dt: sim.duration / sim.control_dt = {steps:.3g} control steps, "
                             f"more than the {MAX_CONTROL_STEPS:.0e} a run may take")
        for name, items in (("faults", self.faults), ("wind.gusts", self.wind.gusts)):
            if len(items) > MAX_EVENTS:
                raise ValueError(f"{name}: {len(items)} entries, more than the {MAX_EVENTS} a run may list")
        if round(steps) * s.substeps > MAX_PLANT_STEPS:
            raise ValueError(f"sim.substeps: {round(steps)} control steps x {s.substeps} substeps is more than the "
                             f"{MAX_PLANT_STEPS:.0e} plant steps a run may take")
        return self

    @model_validator(mode="after")
    def _geometry(self):
        """Every cable within its length at the start; no two bodies at one point; no UAV below the load."""
        x = np.asarray(self.team.position, float)
        xL = np.asarray(self.load.position, float)
        if self.load.kind == "rigid":
            att = self.load.attachments
            if att is not None and len(att) != self.team.n:
                raise ValueError(f"load.attachments: has {len(att)} entries but team.n = {self.team.n}")
            # each cable's far end is its attachment point x_L + R_L r_i
            xL = xL + self.load.attachment_points(self.team.n) @ self.load.rotation().T
        L = np.asarray(self.team.cable_length, float)
        r = np.linalg.norm(x - xL, axis=1)
        over = np.flatnonzero(r - L > STRETCH_RTOL * L)
        if over.size:
            i = int(over[np.argmax((r - L)[over])])  # name the worst cable
            more = f"; {over.size - 1} more cable(s) too" if over.size > 1 else ""
            raise ValueError(f"team.cable_length[{i}]: cable {i + 1} starts {r[i] - L[i]:.3g} m longer than its "
                             f"length {L[i]:g} m (|x_L - x_{i + 1}| = {r[i]:.6g} m){more}")
        if self.load.kind == "rigid":
            self._taut_start(x, xL, r, L)
            if self.controller.law == "pose" and self.allocation.method == "min-thrust":
                raise ValueError('allocation.method: the pose controller splits its wrench by "qp" or min-norm '
                                 '("paper", "min-norm"), not "min-thrust"')
        for i in range(self.team.n):
            if r[i] < 1e-6:
                raise ValueError(f"team.position[{i}]: UAV {i + 1} is at the load's position (cable direction "
                                 f"undefined)")
            zL = xL[2] if xL.ndim == 1 else xL[i, 2]
            if x[i, 2] < zL:
                raise ValueError(f"team.position[{i}]: UAV {i + 1} starts {zL - x[i, 2]:.3g} m below the load "
                                 f"(a cable cannot hold the load up from below)")
        # pairs closer than 1 um, O(n log n): sort along x, compare neighbours within 1 um in x
        order = np.argsort(x[:, 0], kind="stable")
        xs = x[order]
        for k in range(1, self.team.n):
            near = xs[k:, 0] - xs[:-k, 0] < 1e-6
            if not near.any():
                break
            hit = np.flatnonzero(near & (np.linalg.norm(xs[k:] - xs[:-k], axis=1) < 1e-6))
            if hit.size:
                i, j = sorted((int(order[hit[0]]), int(order[hit[0] + k])))
                raise ValueError(f"team.position[{j}]: UAVs {i + 1} and {j + 1} start at the same point")
        return self

    def _taut_start(self, x, P, r, L):
        """A cable at its length at the start must not be extending: an inextensible cable allows
        no relative velocity away from its UAV, and a start that has one is an impulse the plant
        cannot begin with (the load's body rate with the UAVs at rest, typically)."""
        R = self.load.rotation()
        w = np.zeros(3) if self.load.body_rate is None else np.asarray(self.load.body_rate, float)
        rho = self.load.attachment_points(self.team.n) @ R.T
        vP = np.asarray(self.load.velocity, float) + np.cross(R @ w, rho)
        v = np.zeros_like(x) if self.team.velocity is None else np.asarray(self.team.velocity, float)
        rdot = np.sum((P - x) * (vP - v), axis=1) / np.maximum(r, 1e-300)
        bad = np.flatnonzero((r >= L * (1.0 - TAUT_START_RTOL)) & (rdot > TAUT_START_RATE))
        if bad.size:
            i = int(bad[np.argmax(rdot[bad])])
            field = "load.body_rate" if np.any(w != 0) else "load.velocity"
            raise ValueError(f"{field}: cable {i + 1} is taut at the start and would extend at {rdot[i]:.3g} m/s "
                             f"(an inextensible cable cannot; give the UAVs the attachment points' velocity in "
                             f"team.velocity, or a rate that keeps the taut cables at length)")

    @model_validator(mode="after")
    def _per_agent(self):
        n = self.team.n
        for group, obj in (("gains.load", self.gains.load),):
            for k in ("kp", "kd", "ki"):
                v = getattr(obj, k)
                if len(v) != 3 or any(isinstance(x, list) for x in v):
                    raise ValueError(f"{group}.{k}: must be a 3-vector")
                _check_gain(f"{group}.{k}", v)
        for group, obj, keys in (
            ("gains.uav", self.gains.uav, ("kp", "kd", "ki")),
            ("gains.attitude", self.gains.attitude, ("rho", "kd", "beta", "gamma", "k_R", "k_W")),
            ("gains.geometric", self.gains.geometric, ("k_R", "k_W")),
            ("gains.geometric_rigid", self.gains.geometric_rigid, ("uav_k_R", "uav_k_W")),
        ):
            for k in keys:
                _per_agent_vec(f"{group}.{k}", getattr(obj, k), n)
        geo = self.gains.geometric
        for k in ("k_x", "k_v", "k_i"):
            if len(getattr(geo, k)) != 3:
                raise ValueError(f"gains.geometric.{k}: must be a 3-vector")
            _check_gain(f"gains.geometric.{k}", getattr(geo, k))
        for k in ("k_q", "k_w", "k_iq", "observer"):
            _check_gain(f"gains.geometric.{k}", [getattr(geo, k)])
        _check_gain("gains.uav.observer", [self.gains.uav.observer])
        if self.gains.uav.observer * self.sim.control_dt >= 1.0:
            raise ValueError(f"gains.uav.observer: {self.gains.uav.observer:g} rad/s must be below 1 / sim.control_dt "
                             f"= {1 / self.sim.control_dt:g} rad/s")
        if geo.observer * self.sim.control_dt >= 1.0:  # the discrete observer's pole 1 - w_o dt stays in (0, 1)
            raise ValueError(f"gains.geometric.observer: {geo.observer:g} rad/s must be below 1 / sim.control_dt "
                             f"= {1 / self.sim.control_dt:g} rad/s")
        geo = self.gains.geometric_rigid
        for k in ("k_x", "k_v", "k_i", "k_R", "k_W"):
            if len(getattr(geo, k)) != 3:
                raise ValueError(f"gains.geometric_rigid.{k}: must be a 3-vector")
            _check_gain(f"gains.geometric_rigid.{k}", getattr(geo, k))
        for k in ("k_q", "k_w"):
            _check_gain(f"gains.geometric_rigid.{k}", [getattr(geo, k)])
        if self.allocation.directions is not None:
            d = self.allocation.directions
            if len(d) != n:
                raise ValueError(f"allocation.directions: has {len(d)} entries but team.n = {n}")
            # one array check for the whole team (a row at a time cost 40 us, 40 s at n = 10^6)
            bad = [i for i, a in enumerate(d) if len(a) != 3]
            if not bad:
                arr = np.asarray(d, float)
                norm = np.sqrt(np.sum(arr * arr, 1))
                bad = np.flatnonzero(~(np.isfinite(arr).all(1) & (norm >= 1e-9) & (norm < np.inf))).tolist()
            if bad:
                raise ValueError(f"allocation.directions[{bad[0]}]: must be a non-zero finite 3-vector")
        if self.sim.control_dt > self.sim.duration:
            raise ValueError("sim.control_dt: longer than sim.duration")
        return self

    # ------------------------------------------------------------------ I/O
    def to_toml(self) -> str:
        """The scenario as TOML text (round-trips through :func:`load_scenario`)."""
        import tomli_w

        data, tables = tables_apart(self.model_dump(exclude_none=True))  # [[faults]], [[wind.gusts]]
        text = tomli_w.dumps(data)
        return _annotate(_collapse_arrays(text + tables), type(self))

    def updated(self, **changes) -> "Scenario":
        """A validated copy with dotted-path changes, e.g. ``updated(**{"sim.duration": 5})``.

        A path names a field (``sim.duration``) or a whole table (``load``); it never indexes
        into a number or a list (``team.mass.0`` is refused: set ``team.mass`` whole). Raises
        :class:`ConfigError` naming the path.
        """
        return updated_dump(self.model_dump(exclude_none=True), changes)


def updated_dump(data: dict, changes: dict) -> "Scenario":
    """:meth:`Scenario.updated` of a scenario's ``model_dump(exclude_none=True)``.

    ``data`` is left as it is: only the tables on a changed path are copied, so one dump serves
    many updates (a sweep's trials share their base's)."""
    data = dict(data)
    for path, value in changes.items():
        node = data
        keys = str(path).split(".")
        if not all(k.strip() for k in keys):
            raise ConfigError(f"{path or '(empty key)'}: not a field name (use a dotted path such as sim.duration)")
        for depth, k in enumerate(keys[:-1]):
            child = node.get(k, {})
            if not isinstance(child, dict):
                head = ".".join(keys[: depth + 1])
                raise ConfigError(f"{path}: {head} is a value, not a table (set {head} as a whole)")
            node[k] = node = dict(child)
        node[keys[-1]] = _plain(value, str(path), len(keys))
    # model_dump gives plain lists and numbers already: only the changed values need _plain
    return _validate_plain(data)


def _collapse_arrays(text: str, width: int = 100) -> str:
    """Put short arrays of scalars (and arrays of those) on one line."""
    import re

    inner = re.compile(r"\[\n(?:[ ]*[^\[\]\n]+,\n)+[ ]*\]")
    while True:
        def one_line(mt):
            items = [x.strip().rstrip(",") for x in mt.group(0)[1:-1].strip().splitlines()]
            flat = "[" + ", ".join(items) + "]"
            return flat if len(flat) <= width else mt.group(0).replace("\n", "\0")
        new = inner.sub(one_line, text)
        if new == text:
            return new.replace("\0", "\n")
        text = new


def _annotate(text: str, model) -> str:
    """Append each field's description (with its units) as a TOML comment."""
    section = model
    out = []
    for line in text.splitlines():
        head = line.strip()
        if head.startswith("[") and head.endswith("]") and "=" not in head:
            section = model
            for part in head.strip("[]").split("."):
                f = section.model_fields.get(part) if section is not None else None
                ann = getattr(f, "annotation", None) if f else None
                if typing.get_origin(ann) is list:  # [[faults]], [[wind.gusts]]: arrays of tables
                    ann = typing.get_args(ann)[0]
                section = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
        elif "=" in line and section is not None and not line.startswith(" "):
            key = line.split("=", 1)[0].strip()
            f = section.model_fields.get(key)
            if f is not None and f.description:
                line = f"{line}  # {f.description}"
        out.append(line)
    return "\n".join(out) + "\n"


def _check_gain(name, v):
    # v: a 3-vector or a list of 3-vectors of numbers (shapes checked before); plain Python, not
    # numpy: a scenario has about 19 gains, and numpy's per-call overhead dominates on 3 numbers
    flat = [y for x in v for y in (x if isinstance(x, list) else (x,))]
    if not all(math.isfinite(y) for y in flat):
        raise ValueError(f"{name}: must be finite (got NaN or inf)")
    if any(y < 0 for y in flat):
        raise ValueError(f"{name}: gains must be non-negative")


def _per_agent_vec(name, v, n):
    if len(v) == 3 and not any(isinstance(x, list) for x in v):
        _check_gain(name, v)
        return
    if len(v) != n or any((not isinstance(x, list)) or len(x) != 3 for x in v):
        raise ValueError(f"{name}: must be a 3-vector or {n} 3-vectors (one per agent)")
    _check_gain(name, v)


def per_agent(v, n) -> np.ndarray:
    """Broadcast a shared 3-vector or a list of per-agent 3-vectors to shape (n, 3)."""
    arr = np.asarray(v, dtype=float)
    return np.broadcast_to(arr, (n, 3)).copy() if arr.ndim == 1 else arr


_TYPE_MSG = {
    "float_type": "must be a number", "int_type": "must be an integer", "int_from_float": "must be an integer",
    "bool_type": "must be true or false", "string_type": "must be a string", "list_type": "must be a list",
    "model_type": "must be a table", "dict_type": "must be a table", "model_attributes_type": "must be a table",
    "missing": "is required", "extra_forbidden": "unknown key", "finite_number": "must be finite",
    "float_parsing": "must be a number",
}


def _show(x) -> str:
    """A short TOML-like rendering of a bad input value."""
    if isinstance(x, bool):
        return "true" if x else "false"
    text = repr(x)
    return text if len(text) <= 40 else text[:37] + "..."


def _format_error(err: ValidationError) -> str:
    e = err.errors()[0]
    loc = ""
    for p in e.get("loc", ()):
        if isinstance(p, int):
            loc += f"[{p}]"
        elif p != "__root__" and "[" not in str(p):  # skip union/validator branch tags
            loc += f".{p}" if loc else str(p)
    kind = e.get("type", "")
    msg = e.get("msg", "invalid").removeprefix("Value error, ")
    if kind in _TYPE_MSG:
        msg = _TYPE_MSG[kind]
        if kind == "float_type" and isinstance(e.get("input"), int) and not isinstance(e.get("input"), bool):
            msg = "must be finite (an integer too large for a float)"
        if kind not in ("missing", "extra_forbidden"):
            msg += f" (got {_show(e.get('input'))})"
    if kind == "literal_error":
        msg = f"must be {e.get('ctx', {}).get('expected', 'one of the listed values')} (got {_show(e.get('input'))})"
    msg = " ".join(msg.split())  # one line
    if msg.split(":")[0].count(".") and (not loc or msg.startswith(loc.split(".")[0])):
        return msg  # the message already names the dotted field
    return f"{loc}: {msg}" if loc else msg


def _plain(x, path: str = "", depth: int = 0):
    """numpy arrays and scalars, and tuples, as the lists and Python numbers a TOML file gives."""
    if depth > 16:
        raise ConfigError(f"{path or 'scenario'}: nested more than 16 levels deep")
    if isinstance(x, dict):
        return {k: _plain(v, f"{path}.{k}" if path else str(k), depth + 1) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v, path, depth + 1) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist(), path, depth)
    if isinstance(x, np.generic):
        return x.item()
    return x


def validate_scenario(data: dict) -> Scenario:
    """Build a :class:`Scenario` from a plain dict, raising :class:`ConfigError` on bad input.

    Types are strict: a number field takes an int or a float, never a bool or a string
    (``load.mass = true`` is refused, not read as 1 kg). numpy arrays and scalars are accepted
    as the lists and numbers they hold.

    Parameters
    ----------
    data : dict
        The scenario as nested tables, as a TOML file reads (``{"load": {"mass": 0.225}, ...}``).
    """
    if not isinstance(data, dict):
        raise ConfigError(f"scenario: must be a table of fields (got {type(data).__name__})")
    return _validate_plain(_plain(data))  # _plain stops at 16 levels with a ConfigError


def _validate_plain(data: dict) -> Scenario:
    """:func:`validate_scenario` of a dict already made of plain lists and numbers."""
    try:
        with np.errstate(all="ignore"):  # overflow in a norm of huge inputs: the checks see inf and say so
            return Scenario.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_error(err)) from None
    except (OverflowError, RecursionError) as err:  # an integer too large for a float, deep nesting
        raise ConfigError(f"scenario: a value cannot be used ({type(err).__name__}: {err})") from None


#: A scenario file larger than this is not a scenario (and reading it whole would be unwise).
MAX_FILE_BYTES = 16 * 2**20


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario TOML file (UTF-8). Raises :class:`ConfigError` naming the field or the file.

    Parameters
    ----------
    path : str or Path
        The TOML file, with the keys of the configuration reference.
    """
    import tomllib

    p = Path(path)
    try:
        if p.is_dir():
            raise ConfigError(f"scenario file: {p} is a directory, not a TOML file")
        if not p.exists():
            raise ConfigError(f"scenario file: {p} does not exist")
        if not p.is_file():
            raise ConfigError(f"scenario file: {p} is not a regular file")
        with p.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as err:
        raise ConfigError(f"scenario file: cannot read {p} ({err.strerror or err})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError(f"scenario file: {p} is larger than {MAX_FILE_BYTES // 2**20} MiB")
    try:
        text = raw.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as err:
        raise ConfigError(f"scenario file: {p} is not UTF-8 text (byte 0x{raw[err.start]:02x} at offset "
                          f"{err.start}; save it as UTF-8)") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"scenario file: {p} is not valid TOML ({' '.join(str(err).split())})") from None
    except RecursionError:
        raise ConfigError(f"scenario file: {p} nests arrays or tables too deeply") from None
    return validate_scenario(data)

"""Scenario configuration: validated, SI units, editable as TOML.

A :class:`Scenario` is the whole description of a run. Per-agent fields are lists of length
``team.n``; gains may be given once (a 3-vector, shared by all agents) or per agent. Every
field is checked on construction, and a bad field raises :class:`ConfigError` with a one-line
message that names it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

Vec3 = list[float]


class ConfigError(ValueError):
    """A configuration that cannot be run. The message is one line and names the field."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=False)


def _finite(name: str, values) -> None:
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (got NaN or inf)")


def _vec3(v):
    if len(v) != 3:
        raise ValueError(f"must have 3 components, got {len(v)}")
    _finite("value", v)
    return v


class Load(_Strict):
    """The point-mass payload."""

    mass: float = Field(0.225, description="load mass m_L, kg")
    position: Vec3 = Field([0.0, 0.0, 0.0], description="initial load position x_L, m")
    velocity: Vec3 = Field([0.0, 0.0, 0.0], description="initial load velocity, m/s")

    @field_validator("mass")
    @classmethod
    def _pos(cls, v):
        if not (math.isfinite(v) and v > 0):
            raise ValueError("must be a positive finite number")
        return v

    _v3 = field_validator("position", "velocity")(lambda cls, v: _vec3(v))


class Team(_Strict):
    """The quadrotors and their cables. Every list has one entry per agent."""

    n: int = Field(3, description="number of UAVs")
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
        if v < 1:
            raise ValueError("must be at least 1")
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

    kp: list[float] | list[Vec3] = Field(description="proportional gains k_p, N/m")
    kd: list[float] | list[Vec3] = Field(description="derivative gains k_d, N s/m")
    ki: list[float] | list[Vec3] = Field(description="integral gains k_i, N/(m s)")


class Attitude(_Strict):
    """Quaternion sliding-surface attitude control (`control:attitude`), diagonal gains."""

    rho: list[float] | list[Vec3] = Field([62.5] * 3, description="rho_i diagonal, 1/s")
    kd: list[float] | list[Vec3] = Field([16.0] * 3, description="K_di diagonal, N m s/rad")
    beta: list[float] | list[Vec3] = Field([0.0] * 3, description="beta_i diagonal, N m")
    gamma: list[float] | list[Vec3] = Field([1.0] * 3, description="gamma_i diagonal, s/rad")
    rate_error: Literal["paper", "frame-consistent"] = Field(
        "paper", description="Omega_e = Omega - Omega_d (paper) or Omega - R_e' Omega_d"
    )


class Gains(_Strict):
    load: PID = PID(kp=[9.0] * 3, kd=[3.5] * 3, ki=[0.2] * 3)
    uav: PID = PID(kp=[40.0, 40.0, 60.0], kd=[10.0, 10.0, 12.0], ki=[2.0, 2.0, 4.0])
    attitude: Attitude = Attitude()


class Reference(_Strict):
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


class Allocation(_Strict):
    """How the load's virtual control is split into desired cable forces T_id alpha_id.

    ``paper``: agents 1..n-1 hold the fixed force -(m_L g / n) a_i along their nominal
    direction a_i, agent n takes the remainder (`eq:t1`..`eq:t3`).
    ``min-norm``: minimise sum_i |P_i^perp t_i|^2 w + (a_i . t_i)^2 subject to sum t_i = -u_L;
    with ``weight`` = 1 this is the minimum-norm (equal) split, which sends every UAV to the
    same point above the load; larger weights keep each cable nearer its nominal direction a_i.
    Nominal directions default to the initial cable directions (UAV towards load).
    """

    method: Literal["paper", "min-norm"] = Field("paper", description="paper | min-norm")
    weight: float = Field(10.0, description="min-norm off-direction penalty w >= 1")
    directions: list[Vec3] | None = Field(None, description="nominal unit directions a_i, UAV to load")

    @field_validator("weight")
    @classmethod
    def _w(cls, v):
        if not (math.isfinite(v) and v >= 1):
            raise ValueError("must be a finite number >= 1")
        return v


class Sim(_Strict):
    duration: float = Field(20.0, description="s")
    control_dt: float = Field(0.001, description="control period (zero-order hold), s")
    substeps: int = Field(1, description="RK4 plant steps per control period")
    gravity: float = Field(9.81, description="m/s^2")
    settle_time: float = Field(5.0, description="metrics split transient / steady at this time, s")
    divergence_bound: float = Field(1e3, description="a state component beyond this (SI) means diverged")
    cables: Literal["pull-only", "rigid"] = Field(
        "pull-only", description="pull-only (physical) | rigid (bilateral rods, may push)"
    )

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
        if v < 1:
            raise ValueError("must be at least 1")
        return v


class Scenario(_Strict):
    """A complete, runnable description of one simulation."""

    name: str = Field("custom", description="scenario name (default output directory)")
    description: str = Field("", description="free text")
    load: Load = Load()
    team: Team
    gains: Gains = Gains()
    reference: Reference = Reference()
    allocation: Allocation = Allocation()
    sim: Sim = Sim()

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
            ("gains.attitude", self.gains.attitude, ("rho", "kd", "beta", "gamma")),
        ):
            for k in keys:
                _per_agent_vec(f"{group}.{k}", getattr(obj, k), n)
        if self.allocation.directions is not None:
            d = self.allocation.directions
            if len(d) != n:
                raise ValueError(f"allocation.directions: has {len(d)} entries but team.n = {n}")
            for i, a in enumerate(d):
                if len(a) != 3 or not np.isfinite(a).all() or np.linalg.norm(a) < 1e-9:
                    raise ValueError(f"allocation.directions[{i}]: must be a non-zero finite 3-vector")
        if self.sim.control_dt > self.sim.duration:
            raise ValueError("sim.control_dt: longer than sim.duration")
        return self

    # ------------------------------------------------------------------ I/O
    def to_toml(self) -> str:
        """The scenario as TOML text (round-trips through :func:`load_scenario`)."""
        import tomli_w

        text = tomli_w.dumps(self.model_dump(exclude_none=True))
        return _annotate(_collapse_arrays(text), type(self))

    def updated(self, **changes) -> "Scenario":
        """A validated copy with dotted-path changes, e.g. ``updated(**{"sim.duration": 5})``."""
        data = self.model_dump(exclude_none=True)
        for path, value in changes.items():
            node = data
            keys = path.split(".")
            for k in keys[:-1]:
                node = node.setdefault(k, {})
            node[keys[-1]] = value
        return validate_scenario(data)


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
                section = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
        elif "=" in line and section is not None and not line.startswith(" "):
            key = line.split("=", 1)[0].strip()
            f = section.model_fields.get(key)
            if f is not None and f.description:
                line = f"{line}  # {f.description}"
        out.append(line)
    return "\n".join(out) + "\n"


def _check_gain(name, v):
    arr = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite (got NaN or inf)")
    if np.any(arr < 0):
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


def _format_error(err: ValidationError) -> str:
    e = err.errors()[0]
    loc = ".".join(str(p) for p in e.get("loc", ()) if p != "__root__")
    msg = e.get("msg", "invalid")
    msg = msg.removeprefix("Value error, ")
    if e.get("type") == "extra_forbidden":
        msg = "unknown key"
    if msg.split(":")[0].count(".") and (not loc or msg.startswith(loc.split(".")[0])):
        return msg  # the message already names the dotted field
    return f"{loc}: {msg}" if loc else msg


def validate_scenario(data: dict) -> Scenario:
    """Build a :class:`Scenario` from a plain dict, raising :class:`ConfigError` on bad input."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_error(err)) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario TOML file. Raises :class:`ConfigError` naming the field or the file."""
    import tomllib

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"scenario file: {p} does not exist")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"scenario file: {p} is not valid TOML ({err})") from None
    return validate_scenario(data)

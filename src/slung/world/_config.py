"""Configuration sections of the real-world models: ``[wind]``, ``[aero]``, ``[actuators]``,
``[sensors]`` and ``[[faults]]``. Every section is off by default (all zeros, ``enabled = false``
or an empty list), so a scenario without them runs exactly as before.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Vec3 = list[float]


class _Strict(BaseModel):
    # strict, as the scenario schema: a number field takes an int or a float, never a bool or a string
    model_config = ConfigDict(extra="forbid", validate_assignment=False, strict=True)


def _vec3(v, *, nonneg: bool = False):
    if len(v) != 3:
        raise ValueError(f"must have 3 components, got {len(v)}")
    if not np.all(np.isfinite(np.asarray(v, float))):
        raise ValueError("must be finite (got NaN or inf)")
    if nonneg and any(x < 0 for x in v):
        raise ValueError("every component must be non-negative")
    return v


def _nonneg(v):
    if not (math.isfinite(v) and v >= 0):
        raise ValueError("must be a non-negative finite number")
    return v


def _positive(v):
    if not (math.isfinite(v) and v > 0):
        raise ValueError("must be a positive finite number")
    return v


class Gust(_Strict):
    """One discrete 1-cosine gust: w(t) = peak/2 (1 - cos(2 pi (t - start)/duration)) on
    [start, start + duration], zero elsewhere."""

    start: float = Field(description="gust onset, s")
    duration: float = Field(description="gust length, s")
    peak: Vec3 = Field(description="peak gust velocity (world), m/s")

    _s = field_validator("start")(lambda cls, v: _nonneg(v))
    _d = field_validator("duration")(lambda cls, v: _positive(v))
    _p = field_validator("peak")(lambda cls, v: _vec3(v))


class Wind(_Strict):
    """Air velocity, uniform over the team: mean + Dryden turbulence + discrete gusts.

    ``turbulence`` is ``none``; ``mean-wind``, MIL-F-8785C's low-altitude model with its wind at
    20 ft W20 taken from the mean wind through the standard's logarithmic profile (z0 = 0.15 ft),
    so that the intensity fits the mean wind; a preset with a fixed W20 (``light``, ``moderate``,
    ``severe``: 15, 30, 45 kt); or ``custom`` with explicit ``sigma`` and ``scale_length``. With a
    named intensity, ``sigma`` or ``scale_length`` given replaces the derived one. The model is
    evaluated at ``altitude``, by default the team's height (the mean initial UAV height above
    z = 0) clamped to the model's floor of 10 ft (and its ceiling of 1000 ft). The filters
    convert the spatial spectrum to time with the airspeed V (Taylor's frozen turbulence):
    ``airspeed``, or by default max(|mean|, 1 m/s), the speed at which a hovering team sees the
    field go by. What the filters cannot discretise for the control period is refused (see
    :mod:`slung.world._wind`).
    """

    mean: Vec3 = Field([0.0, 0.0, 0.0], description="mean wind velocity (world), m/s")
    turbulence: Literal["none", "mean-wind", "light", "moderate", "severe", "custom"] = Field(
        "none", description="none | mean-wind | light | moderate | severe (MIL-F-8785C) | custom"
    )
    sigma: Vec3 | None = Field(None, description="intensities sigma_u, sigma_v, sigma_w (replace the derived), m/s")
    scale_length: Vec3 | None = Field(None, description="scale lengths L_u, L_v, L_w (replace the derived), m")
    altitude: float | None = Field(
        None, description="altitude of the low-altitude model, m (default the team's height, at least 10 ft)")
    airspeed: float | None = Field(None, description="airspeed V in the Dryden filters, m/s (default max(|mean|, 1))")
    gusts: list[Gust] = Field([], description="discrete 1-cosine gusts")

    _m = field_validator("mean")(lambda cls, v: _vec3(v))
    _sg = field_validator("sigma")(lambda cls, v: None if v is None else _vec3(v, nonneg=True))

    @field_validator("scale_length")
    @classmethod
    def _L(cls, v):
        if v is None:
            return v
        _vec3(v)
        if any(not (x > 0) for x in v):
            raise ValueError("every scale length must be positive")
        return v

    @field_validator("altitude")
    @classmethod
    def _alt(cls, v):
        # MIL-F-8785C's low-altitude model holds from 10 ft to 1000 ft
        if v is not None and not (math.isfinite(v) and 3.048 <= v <= 304.8):
            raise ValueError("must be between 3.048 m (10 ft) and 304.8 m (1000 ft), the low-altitude model's range")
        return v

    _V = field_validator("airspeed")(lambda cls, v: None if v is None else _positive(v))

    @model_validator(mode="after")
    def _custom(self):
        if self.turbulence == "custom" and (self.sigma is None or self.scale_length is None):
            raise ValueError("wind.turbulence: 'custom' needs wind.sigma and wind.scale_length")
        if self.turbulence == "none" and (self.sigma is not None or self.scale_length is not None):
            raise ValueError("wind.sigma: explicit sigma and scale_length need a wind.turbulence other than 'none'")
        return self

    @property
    def enabled(self) -> bool:
        return any(self.mean) or self.turbulence != "none" or bool(self.gusts)


class Aero(_Strict):
    """Drag on the air-relative velocity v - w.

    Each UAV: F_i = -R_i D_i R_i' (v_i - w), D_i = diag(``uav_drag``) in the body frame (linear
    rotor drag). The load: F_L = -1/2 rho C_d A |v_L - w| (v_L - w).
    """

    uav_drag: Vec3 | list[Vec3] = Field([0.0, 0.0, 0.0],
                                        description="body-frame linear drag diagonal d_x, d_y, d_z (shared or per agent), N s/m")
    load_cd: float = Field(0.0, description="load drag coefficient C_d, 1")
    load_area: float = Field(0.0, description="load reference area A, m^2")
    air_density: float = Field(1.225, description="air density rho, kg/m^3")

    _cd = field_validator("load_cd", "load_area")(lambda cls, v: _nonneg(v))
    _rho = field_validator("air_density")(lambda cls, v: _positive(v))

    @field_validator("uav_drag")
    @classmethod
    def _D(cls, v):
        arr = np.asarray(v, float) if len(v) else np.zeros(0)
        if arr.ndim == 1:
            _vec3(v, nonneg=True)
        elif arr.ndim != 2 or arr.shape[1] != 3 or not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ValueError("must be a 3-vector or one non-negative finite 3-vector per agent")
        return v

    @property
    def enabled(self) -> bool:
        return bool(np.any(np.asarray(self.uav_drag, float) != 0)) or self.load_cd * self.load_area != 0


class Actuators(_Strict):
    """Four rotors per UAV in an X layout, rotor limits and first-order motor lag.

    Rotor j (1..4) sits at arm_length (cos, sin)(45 deg + 90 deg (j - 1)) in the body x-y plane
    and spins in direction s_j = (+1, -1, +1, -1) (RotorPy's layout), giving yaw torque
    kappa s_j f_j.
    """

    enabled: bool = Field(False, description="rotor-level actuators on")
    arm_length: float = Field(0.17, description="rotor distance from the centre l, m")
    torque_coefficient: float = Field(0.0244, description="yaw torque per unit rotor thrust kappa, m")
    thrust_min: float = Field(0.0, description="least rotor thrust, N")
    thrust_max: float | None = Field(None, description="greatest rotor thrust, N (default unlimited)")
    motor_tau: float = Field(0.0, description="motor time constant tau_m (0 = no lag), s")

    _l = field_validator("arm_length", "torque_coefficient")(lambda cls, v: _positive(v))
    _f = field_validator("thrust_min", "motor_tau")(lambda cls, v: _nonneg(v))
    _fm = field_validator("thrust_max")(lambda cls, v: None if v is None else _positive(v))

    @model_validator(mode="after")
    def _order(self):
        if self.thrust_max is not None and self.thrust_max <= self.thrust_min:
            raise ValueError("actuators.thrust_max: must be greater than actuators.thrust_min")
        return self


#: Longest sensor delay, control periods (100 s at the default 1 kHz).
MAX_LATENCY = 100_000


class Sensors(_Strict):
    """What the controller reads: the true state plus Gaussian noise, ``latency`` periods old.

    Noise is drawn afresh every control period, per component (attitude as a small rotation
    q (x) exp(dtheta/2), dtheta ~ N(0, sigma^2 I) in the body frame).
    """

    position_noise: float = Field(0.0, description="UAV and load position noise sigma, m")
    velocity_noise: float = Field(0.0, description="UAV and load velocity noise sigma, m/s")
    attitude_noise: float = Field(0.0, description="attitude noise sigma per body axis, rad")
    rate_noise: float = Field(0.0, description="body-rate noise sigma, rad/s")
    latency: int = Field(0, description="measurement delay, control periods")

    _n = field_validator("position_noise", "velocity_noise", "attitude_noise", "rate_noise")(
        lambda cls, v: _nonneg(v))

    @field_validator("latency")
    @classmethod
    def _lat(cls, v):
        # the controller reads from a ring buffer of `latency` plant states (its memory is part
        # of the run's estimate, slung._memory); a longer delay is a typo, not a sensor
        if not 0 <= v <= MAX_LATENCY:
            raise ValueError(f"must be a whole number of control periods from 0 to {MAX_LATENCY} (got {v})")
        return v

    @property
    def noisy(self) -> bool:
        return any((self.position_noise, self.velocity_noise, self.attitude_noise, self.rate_noise))

    @property
    def enabled(self) -> bool:
        return self.noisy or self.latency > 0


class Fault(_Strict):
    """One agent failure.

    ``release``: the agent's cable detaches at ``time`` (tension zero from then on).
    ``thrust-loss``: its thrust and torques are scaled by ``fraction`` (0 = a dead UAV).
    After ``detect_delay`` the controller knows and the allocation hands the agent's share to the
    others over ``handover`` seconds along a smooth step (default 3 s, see ``docs/faults.md``; 0 moves
    it in one step); without ``detect_delay`` (the default) the controller never learns.
    ``jettison`` (needs ``detect_delay``): once the controller knows, it releases the agent's cable
    (a release hook on the team). A dead UAV (``thrust-loss``) left on its cable falls past the load
    and snatches it; released at detection it leaves the team as a released cable does (see
    ``docs/faults.md``).
    """

    agent: int = Field(description="agent number, 1..n")
    time: float = Field(description="time of the failure, s")
    kind: Literal["release", "thrust-loss"] = Field(description="release | thrust-loss")
    fraction: float = Field(0.0, description="thrust-loss: remaining fraction of thrust, in [0, 1]")
    detect_delay: float | None = Field(None, description="delay before the controller knows, s (default never)")
    handover: float = Field(3.0, description="time to hand the agent's share to the others once known, along a "
                            "smooth step, s (0 = at once)")
    jettison: bool = Field(False, description="release the agent's cable once the controller knows (needs "
                           "detect_delay)")

    _t = field_validator("time")(lambda cls, v: _nonneg(v))
    _dd = field_validator("detect_delay")(lambda cls, v: None if v is None else _nonneg(v))
    _ho = field_validator("handover")(lambda cls, v: _nonneg(v))

    @field_validator("fraction")
    @classmethod
    def _frac(cls, v):
        if not (math.isfinite(v) and 0.0 <= v <= 1.0):
            raise ValueError("must be in [0, 1]")
        return v

    @field_validator("agent")
    @classmethod
    def _agent(cls, v):
        if v < 1:
            raise ValueError("agents are numbered from 1")
        return v

    @field_validator("jettison")
    @classmethod
    def _jettison(cls, v, info):
        if v and info.data.get("detect_delay") is None:
            raise ValueError("the cable is released when the controller knows, so it needs detect_delay")
        return v


def check_world(sc) -> None:
    """Cross-section checks that need the team (raise ValueError with the dotted field)."""
    from . import _wind

    _wind.check(sc.wind, sc.sim.control_dt, _wind.team_height(sc))
    n = sc.team.n
    D = np.asarray(sc.aero.uav_drag, float)
    if D.ndim == 2 and D.shape[0] != n:
        raise ValueError(f"aero.uav_drag: has {D.shape[0]} entries but team.n = {n}")
    for k, f in enumerate(sc.faults):
        if f.agent > n:
            raise ValueError(f"faults[{k}].agent: is {f.agent} but the team has {n} agents")
        if f.kind == "release" and sc.sim.cables == "rigid":
            raise ValueError(f"faults[{k}].kind: a rigid rod cannot be released (use sim.cables = 'pull-only')")
        if f.jettison and sc.sim.cables == "rigid":
            raise ValueError(f"faults[{k}].jettison: a rigid rod cannot be released (use sim.cables = 'pull-only')")


def tables_apart(data: dict) -> tuple[dict, str]:
    """Take the non-empty ``faults`` and ``wind.gusts`` lists out of a scenario dict and render them
    as TOML arrays of tables (``[[faults]]``, ``[[wind.gusts]]``, one key per line, so each can carry
    its units), to append after the rest. Returns (the dict without them, the TOML text)."""
    import tomli_w

    data = dict(data)
    parts = []
    wind = data.get("wind")
    if isinstance(wind, dict) and wind.get("gusts"):
        data["wind"] = {k: v for k, v in wind.items() if k != "gusts"}
        parts += [("wind.gusts", g) for g in wind["gusts"]]
    if data.get("faults"):
        parts += [("faults", f) for f in data.pop("faults")]
    text = "".join(f"\n[[{name}]]\n{tomli_w.dumps(item)}" for name, item in parts)
    return data, text

"""Vehicle presets: the mass, inertia, arm length, rotor limits and motor constants of published
quadrotors, each figure with its source.

In a scenario, ``team.preset = "crazyflie-2.1"`` (or ``"hummingbird"``, ``"paper"``) fills what
the scenario leaves out: ``team.mass`` and ``team.inertia`` (one entry per agent) and the rotor
figures of ``[actuators]`` (``arm_length``, ``torque_coefficient``, ``thrust_min``,
``thrust_max``, ``motor_tau``). Values the scenario states win over the preset's, so a file can
take a preset and change one figure. A preset does not switch the rotor model on
(``actuators.enabled`` stays as written: the rotor figures only act when it is true), does not
touch the load, the cables or the gains, and a preset named on a scenario that already has masses
(``Scenario.updated(**{"team.preset": ...})``) changes nothing but the label: use
:func:`apply_preset` to replace the figures. The ``paper`` preset has no rotor figures (the paper
models thrust and torque directly).

Figures and sources (SI units):

``crazyflie-2.1`` (Bitcraze Crazyflie 2.x, as modelled in RotorS/CrazyS,
``rotors_description/urdf/crazyflie2.xacro`` of ethz-asl/rotors_simulator, Silano et al. 2018,
whose body inertia is J. Förster's identification, ETH Zurich 2015):
mass 0.027 kg (0.025 kg body + 4 x 0.0005 kg rotors; Bitcraze's datasheet gives 27 g);
inertia (1.657171e-5, 1.657171e-5, 2.9261652e-5) kg m^2; arm 0.046 m; yaw torque per thrust
5.964552e-3 m (moment constant); rotor thrust at most k_f w_max^2 = 1.28192e-8 N/(rad/s)^2 x
(2618 rad/s)^2 = 0.08786 N; motor time constant 0.0125 s (spin-up).

``hummingbird`` (AscTec Hummingbird, RotorS ``rotors_description/urdf/hummingbird.xacro``, from
Wang et al., "Novel dynamic inversion architecture design for quadrocopter control"):
mass 0.716 kg (0.68 kg body + 4 x 0.009 kg rotors); inertia (0.007, 0.007, 0.012) kg m^2; arm
0.17 m; yaw torque per thrust 0.016 m; rotor thrust at most 8.54858e-6 x 838^2 = 6.003 N; motor
time constant 0.0125 s (spin-up).

``paper`` (the paper's Table): mass 0.5 kg; inertia (0.0232, 0.0232, 0.04) kg m^2; no rotor figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["PRESETS", "Preset", "apply_preset", "fill"]


@dataclass(frozen=True)
class Preset:
    """One vehicle's published figures (SI units) and where each comes from."""

    mass: float  # kg
    inertia: tuple[float, float, float]  # kg m^2, diagonal
    actuators: dict = field(default_factory=dict)  # [actuators] keys: arm_length, torque_coefficient, ...
    sources: dict = field(default_factory=dict)  # figure -> source


_ROTORS_CF = "RotorS rotors_description/urdf/crazyflie2.xacro (CrazyS, Silano et al. 2018)"
_ROTORS_HB = "RotorS rotors_description/urdf/hummingbird.xacro (Wang et al.)"

PRESETS: dict[str, Preset] = {
    "crazyflie-2.1": Preset(
        mass=0.027,
        inertia=(1.657171e-5, 1.657171e-5, 2.9261652e-5),
        actuators={"arm_length": 0.046, "torque_coefficient": 5.964552e-3, "thrust_min": 0.0,
                   "thrust_max": 1.28192e-8 * 2618.0**2, "motor_tau": 0.0125},
        sources={"mass": f"{_ROTORS_CF}: 0.025 kg body + 4 x 0.0005 kg rotors; Bitcraze datasheet 27 g",
                 "inertia": f"{_ROTORS_CF} body_inertia (Förster, ETH Zurich 2015)",
                 "arm_length": f"{_ROTORS_CF} arm_length",
                 "torque_coefficient": f"{_ROTORS_CF} moment_constant",
                 "thrust_max": f"{_ROTORS_CF} motor_constant x max_rot_velocity^2",
                 "motor_tau": f"{_ROTORS_CF} time_constant_up"},
    ),
    "hummingbird": Preset(
        mass=0.716,
        inertia=(0.007, 0.007, 0.012),
        actuators={"arm_length": 0.17, "torque_coefficient": 0.016, "thrust_min": 0.0,
                   "thrust_max": 8.54858e-6 * 838.0**2, "motor_tau": 0.0125},
        sources={"mass": f"{_ROTORS_HB}: 0.68 kg body + 4 x 0.009 kg rotors",
                 "inertia": f"{_ROTORS_HB} body_inertia",
                 "arm_length": f"{_ROTORS_HB} arm_length",
                 "torque_coefficient": f"{_ROTORS_HB} moment_constant",
                 "thrust_max": f"{_ROTORS_HB} motor_constant x max_rot_velocity^2",
                 "motor_tau": f"{_ROTORS_HB} time_constant_up"},
    ),
    "paper": Preset(
        mass=0.5,
        inertia=(0.0232, 0.0232, 0.04),
        sources={"mass": "the paper's Table", "inertia": "the paper's Table"},
    ),
}


def _check(name) -> Preset:
    if name not in PRESETS:
        from .errors import ConfigError

        raise ConfigError(f"team.preset: unknown preset {name!r} (choose from {', '.join(PRESETS)})")
    return PRESETS[name]


def fill(data):
    """A scenario's plain data with what ``team.preset`` supplies filled in (stated values win).

    Used by :class:`slung.Scenario` before it validates; anything but a dict with a named preset
    comes back as it is."""
    if not isinstance(data, dict) or not isinstance(data.get("team"), dict) or data["team"].get("preset") is None:
        return data
    team = dict(data["team"])
    p = PRESETS.get(team["preset"])
    if p is None:  # the Team field's own check names the choices
        return data
    n = team.get("n", 3)
    if isinstance(n, int) and not isinstance(n, bool) and 1 <= n:
        team.setdefault("mass", [p.mass] * n)
        team.setdefault("inertia", [list(p.inertia)] * n)
    out = {**data, "team": team}
    if p.actuators:
        act = data.get("actuators")
        if act is None or isinstance(act, dict):
            out["actuators"] = {**p.actuators, **(act or {})}
    return out


def apply_preset(sc, name: str):
    """``sc`` with the preset's mass, inertia and rotor figures replacing its own (every agent)."""
    p = _check(name)
    n = sc.team.n
    changes = {"team.preset": name, "team.mass": [p.mass] * n, "team.inertia": [list(p.inertia)] * n}
    changes.update({f"actuators.{k}": v for k, v in p.actuators.items()})
    return sc.updated(**changes)



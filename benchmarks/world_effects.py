"""The real-world effects one at a time on paper-smooth, then all together (paper-gusty), and
ring-failure with and without reconfiguration.

    python benchmarks/world_effects.py [--out benchmarks/results/world_effects.json]

Prints one table row per case with the ``slung run`` command that reproduces it, and writes JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import slung
from slung.cli._main import _parse_set

GUSTY = "paper-gusty"
CASES = [
    ("none (paper-smooth)", "paper-smooth", []),
    ("drag only, still air", "paper-smooth", ["aero.uav_drag=[0.223,0.223,0.436]", "aero.load_cd=0.47",
                                               "aero.load_area=0.007854"]),
    ("wind + drag", "paper-smooth", ["wind.mean=[3.0,0.0,0.0]", 'wind.turbulence="moderate"',
                                     "aero.uav_drag=[0.223,0.223,0.436]", "aero.load_cd=0.47",
                                     "aero.load_area=0.007854"]),
    ("rotor limits + 20 ms lag", "paper-smooth", ["actuators.enabled=true", "actuators.thrust_max=3.065625",
                                                  "actuators.motor_tau=0.02"]),
    ("sensor noise", "paper-smooth", ["sensors.position_noise=0.001", "sensors.velocity_noise=0.001",
                                      "sensors.attitude_noise=0.008727", "sensors.rate_noise=0.0055"]),
    ("1 period latency", "paper-smooth", ["sensors.latency=1"]),
    ("all (paper-gusty)", GUSTY, []),
    # the same effects under the min-norm allocation, and the actuator effects apart
    ("drag only, min-norm allocation", "paper-smooth", ['allocation.method="min-norm"',
                                                        "aero.uav_drag=[0.223,0.223,0.436]", "aero.load_cd=0.47",
                                                        "aero.load_area=0.007854"]),
    ("all (paper-gusty), min-norm allocation", GUSTY, ['allocation.method="min-norm"']),
    ("rotor limits only (no lag)", "paper-smooth", ["actuators.enabled=true", "actuators.thrust_max=3.065625"]),
    ("20 ms lag only (no limits)", "paper-smooth", ["actuators.enabled=true", "actuators.motor_tau=0.02"]),
]
FAILURE = [
    ("ring-failure, reconfigured after 0.1 s over the default 3 s handover", "ring-failure", []),
    ("ring-failure, never reconfigured", "ring-failure",
     ['faults=[{agent=1, time=8.0, kind="release"}]']),
    ("ring-failure, reconfigured after 0.1 s over a 0.5 s handover", "ring-failure",
     ['faults=[{agent=1, time=8.0, kind="release", detect_delay=0.1, handover=0.5}]']),
    ("ring-failure, reconfigured after 0.1 s over a 2 s handover", "ring-failure",
     ['faults=[{agent=1, time=8.0, kind="release", detect_delay=0.1, handover=2.0}]']),
]


def _command(name, sets):
    return " ".join(["slung run", name] + [f"--set '{s}'" for s in sets])


def _run(name, sets):
    sc = slung.scenarios.get(name)
    if sets:
        sc = sc.updated(**dict(_parse_set(s) for s in sets))
    return slung.simulate(sc)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "world_effects.json"))
    ap.add_argument("--cases", default="", help="run only the cases whose label contains one of these "
                                                "comma-separated strings")
    args = ap.parse_args()
    pick = [x for x in args.cases.split(",") if x]
    keep = lambda label: not pick or any(p in label for p in pick)
    out = {"effects": [], "failure": []}
    print("| effect | status | load error RMS / max (mm) | time slack (s) | rotor saturation (s) | peak tilt (deg) "
          "| real-time factor | command |")
    for label, name, sets in [c for c in CASES if keep(c[0])]:
        r = _run(name, sets)
        m = r.metrics
        sat = m.get("world", {}).get("rotor_saturation", {}).get("any_time", 0.0)
        row = {"case": label, "command": _command(name, sets), "status": m["status"], "t_fail": m["t_fail"],
               "load_error_rms": m["load_error"]["all"]["rms"], "load_error_max": m["load_error"]["all"]["max"],
               "slack_time": m["slack"]["total_time"], "rotor_saturation_time": sat,
               "peak_tilt_deg": m["tilt_deg"]["peak"], "real_time_factor": m["real_time_factor"]}
        out["effects"].append(row)
        status = row["status"] if row["t_fail"] is None else f"{row['status']} at {row['t_fail']:.2f} s"
        print(f"| {label} | {status} | {row['load_error_rms'] * 1e3:.2f} / {row['load_error_max'] * 1e3:.2f} "
              f"| {row['slack_time']:.3f} | {sat:.3f} | {row['peak_tilt_deg']:.1f} | {row['real_time_factor']:.0f} "
              f"| `{row['command']}` |")
    print("\n| case | status | peak load error after the fault (mm) | recovery time to < 5 cm (s) | command |")
    for label, name, sets in [c for c in FAILURE if keep(c[0])]:
        r = _run(name, sets)
        f = r.metrics["world"]["faults"][0]
        row = {"case": label, "command": _command(name, sets), "status": r.status, **f,
               "load_error_max_before": None}
        out["failure"].append(row)
        rec = "never" if f["recovery_time"] is None else f"{f['recovery_time']:.2f}"
        peak = "n/a" if f["peak_error"] is None else f"{f['peak_error'] * 1e3:.1f}"
        print(f"| {label} | {r.status} | {peak} | {rec} | `{row['command']}` |")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()

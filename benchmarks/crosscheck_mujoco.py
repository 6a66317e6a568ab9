"""slung's pull-only plant against MuJoCo: how far the two flights part.

    python benchmarks/crosscheck_mujoco.py [--duration 5] [--event-horizon 0.3] [--rigid-horizon 3]
        [--out benchmarks/results/crosscheck_mujoco.json]

Needs ``pip install 'slung[crosscheck]'`` (MuJoCo). For each case it prints the largest load and UAV
position deviation (mm) and attitude deviation (deg) between slung's rows and the MuJoCo model of
:mod:`slung.crosscheck`, and writes them to the JSON file. The cases:

* ``paper-smooth`` (every cable taut throughout) over ``--duration``: the open-loop replay of the
  run's inputs, and the closed loop under slung's controller evaluated on MuJoCo's state;
* ``drop``: ``paper-smooth`` with the load 5 cm higher, so that every cable starts slack and the
  load falls onto them (taut events at 0.058 s, 0.251 s, and two cables 6 us apart at 0.267 s);
* ``paper``: the printed case, whose reference starts at full speed (cables go slack and taut
  from the start);
* ``plank`` (a rigid-body load, every cable taut) over ``--rigid-horizon``, open and closed loop, as
  built in and with its 45 deg yaw turn brought forward to 0.5-2.5 s (``plank-turn``), so that the
  load turns within the horizon; the load's attitude is compared too (``load_attitude_deg``);

the last two over ``--event-horizon`` and with MuJoCo's time step refined (its cables stiffen with
it: their time constant is two steps). Beside each case, slung against itself with ten plant sub-steps per control period
(``sim.substeps = 10``) over the same span: how far the flight moves when only slung's own step
changes, the yardstick for what a second simulator can agree to.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

import slung
from slung import crosscheck as cc
from slung.crosscheck._mujoco import _angle_deg, _turn_deg

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _machine import machine  # noqa: E402


def plank_turn():
    """plank with its 45 deg yaw turn at 0.5-2.5 s instead of 6-10 s."""
    return slung.scenarios.get("plank").updated(**{"load.pose.yaw_start": 0.5, "load.pose.yaw_duration": 2.0})


def drop():
    """paper-smooth with the load 5 cm above its place: every cable slack at the start."""
    return slung.scenarios.get("paper-smooth").updated(**{"load.position": [0.0, 0.0, 0.05]})


def self_deviation(sc, result, horizon):
    """slung at substeps = 1 against substeps = 10, over the first ``horizon`` seconds."""
    fine = slung.simulate(sc.updated(**{"sim.substeps": 10}))
    a, b = result.log["state"], fine.log["state"]
    k = min(len(result.log["t"]), len(fine.log["t"]), int(round(horizon / sc.sim.control_dt)) + 1)
    d = lambda u, v: np.linalg.norm(np.asarray(u)[:k] - np.asarray(v)[:k], axis=-1)  # noqa: E731
    out = {"load_mm": float(d(a.x_L, b.x_L).max()) * 1e3, "uav_mm": float(d(a.x, b.x).max()) * 1e3,
           "attitude_deg": float(_angle_deg(np.asarray(a.q)[:k], np.asarray(b.q)[:k]).max())}
    if hasattr(a, "q_L"):  # a rigid-body load
        out["load_attitude_deg"] = float(_turn_deg(np.asarray(a.q_L)[:k], np.asarray(b.q_L)[:k]).max())
    return {**out, "fine_status": fine.status}


def case(name, sc, horizon, modes, spps):
    result = slung.simulate(sc)
    imp = np.asarray(result.log["impulse"])[: int(round(horizon / sc.sim.control_dt))]
    yard = self_deviation(sc, result, horizon)
    print(f"\n{name}: {horizon:g} s, status {result.status}, {int((imp.max(1) > 1e-6).sum())} control periods with "
          f"taut impulses over 1e-6 N s; slung substeps 1 vs 10: load {yard['load_mm']:.3g} mm, UAV {yard['uav_mm']:.3g} mm, "
          f"attitude {yard['attitude_deg']:.3g} deg")
    rows = []
    for mode in modes:
        for spp in spps:
            t0 = time.perf_counter()
            fn = cc.replay if mode == "open-loop" else cc.closed_loop
            dev = fn(result, horizon=horizon, steps_per_period=spp)
            wall = time.perf_counter() - t0
            s = dev.summary()
            # the first time the positions part by more than 1 mm (None: never within the horizon)
            apart = cc.first_divergence(dev, position=1e-3, attitude=180.0)
            s["apart_1mm_at_s"] = None if apart == float("inf") else apart
            h = sc.sim.control_dt / spp
            row = {"case": name, "mode": mode, "horizon_s": horizon, "steps_per_period": spp, "timestep_s": h,
                   "timeconst_s": 2 * h, "dampratio": cc.DAMPRATIO, "wall_s": round(wall, 2), **s,
                   "slung_substeps_1_vs_10": yard}
            rows.append(row)
            print(f"  {mode:11s} h = {h * 1e6:6.1f} us: load {s['load_mm']:9.3g} mm  UAV {s['uav_mm']:9.3g} mm  "
                  f"attitude {s['attitude_deg']:9.3g} deg  tension {s['tension_N']:9.3g} N  "
                  f"stretch {s['stretch_mm']:9.3g} mm"
                  + (f"  load attitude {s['load_attitude_deg']:9.3g} deg" if "load_attitude_deg" in s else "")
                  + (f"  (1 mm apart at {apart:.3f} s)" if s["apart_1mm_at_s"] else "")
                  + f"  ({wall:.1f} s)", flush=True)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=5.0, help="paper-smooth's length, s")
    ap.add_argument("--event-horizon", type=float, default=0.3, help="the cases with taut events, s")
    ap.add_argument("--rigid-horizon", type=float, default=3.0, help="the rigid-body (plank) cases, s")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "crosscheck_mujoco.json"))
    args = ap.parse_args()
    import mujoco

    smooth = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": args.duration})
    H = args.event_horizon
    rows = case("paper-smooth", smooth, args.duration, ("open-loop", "closed-loop"), (10,))
    rows += case("drop", drop().updated(**{"sim.duration": H}), H, ("open-loop",), (10, 100, 400, 1000))
    rows += case("drop", drop().updated(**{"sim.duration": H}), H, ("closed-loop",), (100,))
    rows += case("paper", slung.scenarios.get("paper").updated(**{"sim.duration": H}), H, ("open-loop",),
                 (10, 100, 400))
    R = args.rigid_horizon
    rows += case("plank", slung.scenarios.get("plank").updated(**{"sim.duration": R}), R,
                 ("open-loop", "closed-loop"), (10,))
    rows += case("plank-turn", plank_turn().updated(**{"sim.duration": R}), R, ("open-loop", "closed-loop"), (10,))
    out = {"command": "python benchmarks/crosscheck_mujoco.py" + (f" --duration {args.duration:g}" if args.duration != 5 else "")
           + (f" --event-horizon {H:g}" if H != 0.3 else "") + (f" --rigid-horizon {R:g}" if R != 3 else ""),
           "mujoco": mujoco.__version__, "slung": slung.__version__, "machine": machine(), "rows": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()

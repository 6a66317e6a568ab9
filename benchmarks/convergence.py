"""Convergence of the closed loop in the control period (zero-order hold, one RK4 step each).

    python benchmarks/convergence.py [--duration 4] [--out benchmarks/results/convergence.json]

Runs paper-smooth at 4, 2, 1, 0.5 and 0.25 ms and prints the largest difference in the load
path between each period and the next finer one, sampled every 4 ms.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import slung

PERIODS = (0.004, 0.002, 0.001, 0.0005, 0.00025)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "convergence.json"))
    args = ap.parse_args()
    base = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": args.duration})
    runs = {}
    for dt in PERIODS:
        r = slung.simulate(base.updated(**{"sim.control_dt": dt}))
        runs[dt] = {"status": r.status, "t_fail": r.t_fail,
                    "x_L": np.asarray(r.log["state"].x_L)[:: int(round(PERIODS[0] / dt))]}
    rows = []
    for a, b in zip(PERIODS, PERIODS[1:] + (None,)):
        row = {"control_dt_s": a, "status": runs[a]["status"], "t_fail": runs[a]["t_fail"], "change_m": None}
        if b is not None and runs[a]["status"] == "ok" and runs[b]["status"] == "ok":
            row["change_m"] = float(np.abs(runs[a]["x_L"] - runs[b]["x_L"]).max())
        rows.append(row)
        fail = f" at t = {row['t_fail']:.3f} s" if row["t_fail"] else ""
        change = "—" if row["change_m"] is None else f"{row['change_m'] * 1e6:.1f} um"
        print(f"{a * 1e3:6.2f} ms  {row['status']}{fail:18s}  change from next finer period: {change}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"duration_s": args.duration, "rows": rows}, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

"""Which control period the large rings need: a short run of ``ring --n N`` per team size and period.

    python benchmarks/ring_control_rate.py [--sizes 1000,1400,1450,1500,2000,3000] [--dts 0.001,0.0005]
                                           [--duration 0.3] [--out benchmarks/results/ring_control_rate.json]

Each run keeps every row and reports its status, the smallest cable tension, and the largest
second difference of the minimum tension over the last 20 steps: a period-two oscillation of the
sampled control loop shows there first (about 1e-7 N when there is none). Writes a JSON file.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def one(n: int, dt: float, duration: float) -> dict:
    import slung

    sc = slung.scenarios.get("ring", n).updated(**{"sim.duration": duration, "sim.control_dt": dt,
                                                    "sim.log_every": 1})
    r = slung.simulate(sc)
    T = np.asarray(r.log.T).min(axis=1)
    osc = float(np.abs(np.diff(T, 2))[-20:].max()) if len(T) > 22 else None
    return {"n": n, "control_dt": dt, "duration": duration, "status": r.status, "t_fail": r.t_fail,
            "tension_min": float(T.min()), "last_20_second_difference": osc}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,1400,1450,1500,2000,3000")
    ap.add_argument("--dts", default="0.001,0.0005", help="control periods, s")
    ap.add_argument("--duration", type=float, default=0.3, help="simulated time per run, s")
    ap.add_argument("--out", default=str(Path(__file__).with_name("results") / "ring_control_rate.json"))
    a = ap.parse_args(argv)
    rows = []
    for dt in (float(x) for x in a.dts.split(",")):
        for n in (int(x) for x in a.sizes.split(",")):
            row = one(n, dt, a.duration)
            rows.append(row)
            osc = row["last_20_second_difference"]
            print(f"n = {n:5d}, {dt * 1e3:g} ms: {row['status']:12s} t_fail {row['t_fail']}, "
                  f"min tension {row['tension_min']:.3f} N, last-20-step 2nd difference "
                  f"{'-' if osc is None else f'{osc:.2e}'} N", flush=True)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps({"runs": rows}, indent=2) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()

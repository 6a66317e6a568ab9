"""Which control period the large rings need: a short run of ``ring --n N`` per team size and period.

    python benchmarks/ring_control_rate.py [--sizes 1000,1400,1450,1500,2000,3000] [--dts 0.001,0.0005]
                                           [--duration 0.3] [--out benchmarks/results/ring_control_rate.json]

Each run keeps every row and reports its status, the smallest cable tension, and the largest
second difference of the minimum tension over the last 20 steps: a period-two oscillation of the
sampled control loop shows there first (about 1e-7 N when there is none). Writes a JSON file.

    python benchmarks/ring_control_rate.py --timing 10000:0.1,30000:0.05 [--repeats 2]

``--timing`` measures instead what a control step costs at the ring's own control period and rows
(``n`` or ``n:duration``, one fresh process per size without a compilation cache, as
``bench_sim.py --large``): wall and process CPU time per UAV and control step, compile time and
peak RSS; writes ``benchmarks/results/ring_control_rate_timing.json``.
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


def timing(a) -> None:
    """``--timing``: bench_sim.py's child per size (its figures, the ring's own period and rows)."""
    import os
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from _machine import machine
    from bench_sim import _spawn

    out = Path(a.out).with_name("ring_control_rate_timing.json") if a.out == ap_default_out() else Path(a.out)
    res = {"command": "python benchmarks/ring_control_rate.py " + " ".join(sys.argv[1:]), "machine": machine(),
           "repeats": a.repeats, "note": "wall times on a shared machine; CPU times are the process's own",
           "sizes": {}}
    print(f"{'n':>6s} {'period ms':>9s} {'steps':>6s} {'compile s':>9s} {'us/UAV-step wall':>16s} "
          f"{'CPU':>6s} {'peak RSS GB':>11s} {'status':>7s}")
    for item in (x for x in a.timing.split(",") if x):
        size, _, dur = item.partition(":")
        n = int(size)
        os.environ["BENCH_DURATION"] = dur or "0.1"
        r = _spawn(f"ring{n}", True, a.repeats)
        r["control_dt"] = r["simulated_s"] / r["steps"]
        res["sizes"][str(n)] = r
        print(f"{n:6d} {r['control_dt'] * 1e3:9.3g} {r['steps_done']:6d} {r['compile_s']:9.1f} "
              f"{r['us_per_uav_step']:16.3f} {r['us_per_uav_step_cpu']:6.3f} {r['peak_rss_bytes'] / 1e9:11.2f} "
              f"{r['status']:>7s}", flush=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out}")


def ap_default_out() -> str:
    return str(Path(__file__).with_name("results") / "ring_control_rate.json")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,1400,1450,1500,2000,3000")
    ap.add_argument("--dts", default="0.001,0.0005", help="control periods, s")
    ap.add_argument("--duration", type=float, default=0.3, help="simulated time per run, s")
    ap.add_argument("--out", default=ap_default_out())
    ap.add_argument("--timing", default=None, metavar="SIZES",
                    help="n or n:duration, comma-separated: the cost per UAV and control step instead")
    ap.add_argument("--repeats", type=int, default=2, help="timed runs after a warm one (--timing)")
    a = ap.parse_args(argv)
    if a.timing:
        return timing(a)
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

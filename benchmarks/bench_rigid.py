"""Cost of a rigid-body payload: a step of ``plank`` against a step of the same 4-UAV team carrying a
point mass.

    python benchmarks/bench_rigid.py [--repeats 5] [--out FILE.json]

Target: a step of ``plank`` (rigid plant, pose controller) costs at most 2x a step of the 4-UAV
point-mass team (the plank's UAVs, their cables hung from the load's centre, the paper's
controller). A third row times ``plank`` flown by the rigid-body geometric controller
(``controller.law = "geometric-rigid"``), whose law nests forward-mode derivatives. Both programs are compiled once and timed over complete runs with no rows kept,
alternating the two so that machine load affects both alike; the figure is the best of
``--repeats`` (wall time over control steps), with the median beside it.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics

import numpy as np

from slung import scenarios
from slung.sim import Runner


def point_team():
    """The plank's team with a point mass: each UAV at the same offset from the load's centre as
    from its corner in ``plank``, flown by the paper's controller."""
    pl = scenarios.get("plank")
    d = np.asarray(pl.team.position) - np.asarray(pl.load.attachments)
    return pl.updated(**{"name": "plank-point", "load.kind": "point", "load.inertia": None, "load.attachments": None,
                         "load.pose": None, "team.position": d.tolist(), "controller.law": "paper"})


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    cases = {"point-4": point_team(), "plank": scenarios.get("plank"),
             "plank-geometric-rigid": scenarios.get("plank").updated(**{"controller.law": "geometric-rigid"})}
    runners = {k: Runner(sc) for k, sc in cases.items()}
    per_step = {k: [] for k in cases}
    status = {}
    for _ in range(args.repeats):
        for k, r in runners.items():
            res = r.run(keep_rows=False)
            status[k] = res.status
            per_step[k].append(res.wall_time / res.metrics["steps"])
    out = {"host": platform.processor() or platform.machine(), "repeats": args.repeats, "status": status}
    for k, ts in per_step.items():
        out[k] = {"best_us": 1e6 * min(ts), "median_us": 1e6 * statistics.median(ts)}
    out["ratio_best"] = out["plank"]["best_us"] / out["point-4"]["best_us"]
    out["ratio_geometric_rigid_best"] = out["plank-geometric-rigid"]["best_us"] / out["point-4"]["best_us"]
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()

"""The geometric law's hardware set in wind: the steady load error on ``paper-gusty``.

    python benchmarks/geometric_wind.py [--duration 20] [--cases gusty,steady,still] [--out FILE]

Each case flies ``paper-gusty`` with ``controller.law = "geometric"`` and its hardware gain set
(the scenario's default ``gains.set = "auto"`` with rotor limits on) and reports the run's status
and its steady load error (``load_error.steady``, the window from ``sim.settle_time`` on):

* ``gusty``: paper-gusty itself (3 m/s mean wind with the turbulence that fits it);
* ``steady``: the same 3 m/s mean wind without turbulence;
* ``still``: still air (no mean wind, no turbulence), with the rotor drag of the moving team.
"""

from __future__ import annotations

import argparse
import json
import time

import slung

CASES = {
    "gusty": {},
    "steady": {"wind.turbulence": "none"},
    "still": {"wind.turbulence": "none", "wind.mean": [0.0, 0.0, 0.0]},
}


def fly(case: str, duration: float, seed: int = 0) -> dict:
    """Status and steady load error (m) of one case."""
    sc = slung.scenarios.get("paper-gusty").updated(
        **{"controller.law": "geometric", "sim.duration": duration, "sim.seed": seed, **CASES[case]})
    t0 = time.time()
    r = slung.simulate(sc)
    m = r.metrics["load_error"]
    return {"case": case, "seed": seed, "status": r.status, "steady_max": m["steady"]["max"],
            "steady_rms": m["steady"]["rms"], "wall_s": time.time() - t0}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--cases", default="gusty,steady,still")
    ap.add_argument("--out")
    a = ap.parse_args(argv)
    rows = []
    for c in a.cases.split(","):
        rows.append(fly(c, a.duration))
        print(json.dumps(rows[-1]), flush=True)
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()

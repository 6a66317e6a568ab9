"""The fault hand-over table of ``docs/faults.md``: ``ring-failure`` over the fault kind, the agent
that fails and the team size, with the default hand-over.

    python benchmarks/fault_handover.py [--n 4 6 12] [--handover S] [--world ideal|rotors] [--out FILE.json]

Every case is ``ring(n)`` (min-norm allocation) with one fault at 8 s, detected 0.1 s later, and
run to 8 s + detection + hand-over + 4 s. Kinds: the cable released, and the thrust lost down to
fraction 0 (a dead UAV, still on its cable) or 0.5, and the dead UAV whose cable is released at
detection (``jettison = true``). The failing agent is the first (1), the middle
(n // 2 + 1) and the last (n). For each case: the status (and t_fail), the peak load error
|x_L - x_Ld| from the fault on, the time from the fault until it is back under 5 cm for good
(``recovery_time`` of ``metrics.json``; 0 when it never leaves 5 cm, "never" when it is above at
the end), the peak thrust of any UAV over the run and the smallest UAV separation. Prints a
Markdown table (with the ``slung run`` line of one case) and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import slung

KINDS = [("release", {"kind": "release"}), ("thrust-loss 0", {"kind": "thrust-loss", "fraction": 0.0}),
         ("thrust-loss 0.5", {"kind": "thrust-loss", "fraction": 0.5}),
         ("thrust-loss 0, jettison", {"kind": "thrust-loss", "fraction": 0.0, "jettison": True})]


#: ``--world rotors``: rotor limits of 2.5 m g per UAV (a quarter per rotor, m = 0.5 kg), no motor lag,
#: so that ``gains.set = "auto"`` flies the hardware gain set (slung.control._gains) instead of the
#: printed one.
ROTORS = {"actuators.enabled": True, "actuators.thrust_max": 2.5 * 0.5 * 9.81 / 4}


def case(n: int, agent: int, fault: dict, handover: float | None, world: dict | None = None):
    f = dict(agent=agent, time=8.0, detect_delay=0.1, **fault)
    if handover is not None:
        f["handover"] = handover
    base = slung.scenarios.get("ring-failure", n=n)
    sc = base.updated(**{"faults": [f], **(world or {})})
    sc = sc.updated(**{"sim.duration": 8.0 + 0.1 + sc.faults[0].handover + 4.0})
    r = slung.simulate(sc, keep_rows=False)
    m = r.metrics
    fm = m["world"]["faults"][0]
    sep = m.get("separation", {}).get("min") if isinstance(m.get("separation"), dict) else None
    return {"n": n, "agent": agent, "kind": fault["kind"], "fraction": fault.get("fraction"),
            "jettison": bool(fault.get("jettison", False)),
            "handover": sc.faults[0].handover, "status": m["status"], "t_fail": m.get("t_fail"),
            "peak_error": fm["peak_error"], "recovery_time": fm["recovery_time"],
            "peak_thrust": m["thrust"]["peak"], "min_separation": sep}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[4, 6, 12])
    ap.add_argument("--handover", type=float, default=None, help="hand-over time, s (default: the product's)")
    ap.add_argument("--world", choices=["ideal", "rotors"], default="ideal",
                    help="ideal (ring-failure as it is) or rotors (rotor limits, hence the hardware gains)")
    ap.add_argument("--out", type=Path, default=None,
                    help="JSON (default benchmarks/results/fault_handover.json, fault_handover_rotors.json)")
    args = ap.parse_args()
    if args.out is None:
        args.out = Path("benchmarks/results/fault_handover" + ("" if args.world == "ideal" else "_rotors") + ".json")
    world = ROTORS if args.world == "rotors" else None
    rows = []
    t0 = time.time()
    for n in args.n:
        for label, fault in KINDS:
            for agent in (1, n // 2 + 1, n):
                row = case(n, agent, fault, args.handover, world)
                row["case"] = label
                rows.append(row)
                print(json.dumps(row), flush=True)
    print(f"\n{len(rows)} cases in {time.time() - t0:.0f} s\n")
    print("| n | fault | agent | status | peak load error (mm) | back under 5 cm after (s) | peak thrust (N) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        st = r["status"] + (f" at {r['t_fail']:.2f} s" if r["t_fail"] else "")
        pe = "-" if r["peak_error"] is None else f"{1e3 * r['peak_error']:.1f}"
        rec = "never" if r["recovery_time"] is None else f"{r['recovery_time']:.2f}"
        print(f"| {r['n']} | {r['case']} | {r['agent']} | {st} | {pe} | {rec} | {r['peak_thrust']:.1f} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"handover": rows[0]["handover"] if rows else None, "world": args.world,
                                    "rows": rows}, indent=1) + "\n")
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()

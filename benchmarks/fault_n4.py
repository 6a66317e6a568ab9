"""Why a ring of 4 loses the load after one agent fails, whatever the hand-over (``docs/faults.md``).

    python benchmarks/fault_n4.py

Agent 1's cable of ``ring-failure --n N`` is released at 8 s, and the run goes to 8.5 s. Cases:
the default (known after 0.1 s, 3 s hand-over), never known, known at once with the 3 s hand-over,
known at once and handed over in one step, and (``rotors``) the default with rotor limits of
2.5 m g per UAV, which fly the hardware gain set. For each: the status, the lowest tension of the
cable opposite the lost one over 8.0-8.06 s, the first time any survivor's thrust passes twice its
hover value (the blow-up), the peak load error and the peak thrust. Prints one JSON line a case.
"""

from __future__ import annotations

import json

import numpy as np

import slung

ROTORS = {"actuators.enabled": True, "actuators.thrust_max": 2.5 * 0.5 * 9.81 / 4}


def case(n, label, fault, world=None, duration=8.5):
    sc = slung.scenarios.get("ring-failure", n=n)
    f = dict(agent=1, time=8.0, kind="release", **fault)
    r = slung.simulate(sc.updated(**{"faults": [f], "sim.duration": duration, **(world or {})}))
    c = r.columns()
    t = np.asarray(r.t)
    opp = n // 2 + 1
    early = (t >= 8.0) & (t < 8.06)
    surv = np.stack([np.asarray(c[f"uav{i}_thrust"]) for i in range(2, n + 1)], 1)
    hover = 0.5 * 9.81 + 0.075 * n * 9.81 / (n - 1)
    over = np.where((t >= 8.0) & np.any(surv > 2 * hover, axis=1))[0]
    fm = r.metrics["world"]["faults"][0]
    return {"n": n, "case": label, "status": r.status, "t_fail": r.metrics.get("t_fail"),
            f"min_tension_cable{opp}_8.0-8.06": float(np.min(np.asarray(c[f"cable{opp}_tension"])[early])),
            "thrust_over_2x_hover_at": float(t[over[0]]) if over.size else None,
            "peak_error": fm["peak_error"], "peak_thrust": r.metrics["thrust"]["peak"]}


def main():
    cases = [("default (0.1 s, 3 s)", {"detect_delay": 0.1}), ("never known", {}),
             ("known at once, 3 s", {"detect_delay": 0.0}),
             ("known at once, one step", {"detect_delay": 0.0, "handover": 0.0})]
    for n in (4, 6):
        for label, fault in cases:
            print(json.dumps(case(n, label, fault)), flush=True)
    print(json.dumps(case(4, "rotors, default (0.1 s, 3 s)", {"detect_delay": 0.1}, ROTORS, duration=15.1)),
          flush=True)


if __name__ == "__main__":
    main()

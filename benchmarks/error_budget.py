"""Where the hardware-fitted stack's load error comes from on ``paper-gusty``: an error budget.

    python benchmarks/error_budget.py [--seeds 4] [--out benchmarks/results/error_budget.json]

Every case flies the gains that ``paper-gusty`` flies (its hardware set, pinned: the same values
whatever the case removes, with the hardware set's anti-windup clamps), for 20 s, and reports the
steady load error (the window from 10 s on: ``load_error.steady``). The world's effects are added
one at a time to an ideal world (no wind, drag, noise or latency, a 0.1 ms motor, no rotor
limits) until the case is ``paper-gusty`` itself. Each turbulent case is flown with ``--seeds``
turbulence seeds (``sim.seed``), and the table gives the largest and the median of their figures.

Two further groups isolate the turbulence:

* **hover**: the same world with the reference held still (a spiral of radius 1e-9 m and no
  climb), at mean winds 0, 3 and 6 m/s;
* **stiffer UAV loop**: hover at 3 m/s with the UAV position loop at 4 rad/s instead of the
  hardware set's 2.52 rad/s (the same PID structure, ``slung.control._gains.pid``), which the
  design's 5x separation from the attitude loop does not allow.

The column ``spiral band`` is the share of the steady error's power (all three axes) between
1.0 and 1.5 rad/s, around the spiral's 1.257 rad/s.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import slung
from slung.control import _gains as G

IDEAL = {"wind.mean": [0.0, 0.0, 0.0], "wind.turbulence": "none", "aero.uav_drag": [0.0, 0.0, 0.0],
         "aero.load_cd": 0.0, "sensors.position_noise": 0.0, "sensors.velocity_noise": 0.0,
         "sensors.attitude_noise": 0.0, "sensors.rate_noise": 0.0, "sensors.latency": 0,
         "actuators.motor_tau": 1e-4, "actuators.thrust_min": 0.0, "actuators.thrust_max": 1e3}
BASE = slung.scenarios.get("paper-gusty")


def _back(*keys):
    """The paper-gusty values of the given keys (what a step of the budget puts back)."""
    return {k: BASE.model_dump()[k.split(".")[0]][k.split(".")[1]] for k in keys}


STEPS = [
    ("ideal world", {}),
    ("+ 20 ms motor, 1 period latency", _back("actuators.motor_tau", "sensors.latency")),
    ("+ rotor limits (0 to 3.07 N per rotor)", _back("actuators.thrust_max")),
    ("+ sensor noise", _back("sensors.position_noise", "sensors.velocity_noise", "sensors.attitude_noise",
                             "sensors.rate_noise")),
    ("+ drag, still air", _back("aero.uav_drag", "aero.load_cd")),
    ("+ 3 m/s mean wind", _back("wind.mean")),
    ("+ turbulence (= paper-gusty)", _back("wind.turbulence")),
]
HOVER = {"reference.radius": 1e-9, "reference.climb_rate": 0.0}


#: The UAV layer's feed-forward: the hardware set's (the UAV's own desired acceleration and the
#: rotor drag at its desired velocity), and the printed one (the load's acceleration, no drag).
FEEDFORWARD = {"hardware": dict(feedforward="uav", drag_feedforward=True, alpha_rate_term=True),
               "printed": dict(feedforward="load", drag_feedforward=False, alpha_rate_term=False)}


def pinned_gains(w_uav: float | None = None, feedforward: str = "hardware") -> dict:
    """paper-gusty's hardware gains as a ``gains`` section; ``w_uav`` replaces the UAV loop's
    bandwidth (rad/s), ``feedforward`` names an entry of :data:`FEEDFORWARD`. The set stays
    ``hardware`` for its clamps, so the values are passed through ``slung.control._gains``
    (see :func:`_patched`)."""
    g = G.hardware_gains(BASE)
    up = dict(FEEDFORWARD[feedforward])
    if w_uav is not None:
        kp, kd, ki = G.pid(w_uav, float(BASE.team.mass[0] if isinstance(BASE.team.mass, list) else BASE.team.mass))
        up.update(kp=[kp] * 3, kd=[kd] * 3, ki=[ki] * 3)
    return g.model_copy(update={"uav": g.uav.model_copy(update=up)}).model_dump()


def _patched(gains: dict):
    """Pin the hardware set's values: every case resolves to these gains, whatever it removes."""
    from slung._config import GainsConfig

    fixed = GainsConfig(**gains)
    limits = G.integral_limits(BASE)
    G.resolve = lambda sc: sc if G.chosen(sc) == "printed" else sc.model_copy(update={"gains": fixed})
    G.integral_limits = lambda sc: None if G.chosen(sc) == "printed" else limits


def _band_share(rows, lo=1.0, hi=1.5, t0=10.0):
    t = rows["t"].to_numpy()
    w = t >= t0
    e = (rows[["load_x", "load_y", "load_z"]].to_numpy() - rows[["load_ref_x", "load_ref_y", "load_ref_z"]].to_numpy())[w]
    P = (np.abs(np.fft.rfft(e - e.mean(0), axis=0)) ** 2).sum(1)
    f = np.fft.rfftfreq(len(e), t[1] - t[0]) * 2 * np.pi
    return float(P[(f >= lo) & (f < hi)].sum() / P.sum())


def _fly(changes: dict, seed: int):
    sc = BASE.updated(**{**changes, "sim.seed": seed})
    r = slung.simulate(sc)
    m = r.metrics["load_error"]["steady"]
    return {"status": r.status, "t_fail": r.metrics.get("t_fail"), "steady_max": m["max"], "steady_rms": m["rms"],
            "spiral_band": _band_share(r.to_pandas()) if r.status == "ok" else None}


def _case(label, changes, seeds, turbulent):
    runs = [_fly(changes, s) for s in (range(seeds) if turbulent else [0])]
    ok = [r for r in runs if r["status"] == "ok"]
    row = {"case": label, "runs": runs, "ok": len(ok), "n": len(runs)}
    for k in ("steady_max", "steady_rms", "spiral_band"):
        v = [r[k] for r in ok]
        row[k + "_worst"] = max(v) if v else None
        row[k + "_median"] = float(np.median(v)) if v else None
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--out", default="benchmarks/results/error_budget.json")
    a = ap.parse_args(argv)
    t0 = time.time()
    rows = []
    for ff in ("printed", "hardware"):
        _patched(pinned_gains(feedforward=ff))
        changes = dict(IDEAL)
        for label, back in STEPS:
            changes.update(back)
            rows.append(_case(f"{ff} feed-forward: {label}", dict(changes), a.seeds,
                              changes["wind.turbulence"] != "none"))
            _print(rows[-1])
    for v in (0.0, 3.0, 6.0):
        rows.append(_case(f"hover, {v:g} m/s mean wind", {**HOVER, "wind.mean": [v, 0.0, 0.0]}, a.seeds, v > 0))
        _print(rows[-1])
    _patched(pinned_gains(w_uav=4.0))
    rows.append(_case("hover, 3 m/s, UAV loop at 4 rad/s", {**HOVER}, a.seeds, True))
    _print(rows[-1])
    out = {"seeds": a.seeds, "duration_s": 20.0, "steady_from_s": 10.0, "rows": rows, "wall_s": time.time() - t0}
    try:
        from _machine import machine

        out["machine"] = machine()
    except ImportError:
        pass
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {a.out} ({out['wall_s']:.0f} s)")


def _print(r):
    f = lambda v, s=100.0, u="cm": "-" if v is None else f"{v * s:.1f} {u}"
    print(f"| {r['case']} | {r['ok']}/{r['n']} | {f(r['steady_max_median'])} | {f(r['steady_max_worst'])} | "
          f"{f(r['steady_rms_median'])} | {f(r['spiral_band_median'], 100, '%')} |", flush=True)


if __name__ == "__main__":
    main()

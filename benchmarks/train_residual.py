"""The full-size residual training on paper-gusty, its learning curve, and the trained policy
against the hardware-fitted controller alone on fresh worlds.

    python benchmarks/train_residual.py [--timesteps 6000000] [--envs 64] [--rollout 64]
        [--episode 1000] [--bank 256] [--eval-every 262144] [--worlds 1000] [--seed 0]
        [--out benchmarks/results/train_residual.json] [--figure docs/assets/train_residual.png]

Training is ``examples/train_residual.py``'s (rejax's PPO on slung's gymnax adapter, the residual
level; see there). The curve is the mean return of the policy's mean action on 16 fixed training
worlds, every ``--eval-every`` environment steps. Then both the trained policy (its mean action)
and the zero residual (paper-gusty's hardware-fitted controller alone) fly ``--worlds`` fresh worlds,
drawn with another seed than the training bank (each its own turbulence and sensor-noise seed and
payload mass +-20 %), one episode of ``--episode`` control periods each: the success rate (status
ok and the episode's largest load error under 5 cm, the robustness table's target) with its 95 %
Wilson interval, and the p50 and p95 of the episode's largest load error (infinite on a failed
status).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "..", "examples"))

#: m: the robustness table's load-error target.
TARGET = 0.05


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=6_000_000)
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--rollout", type=int, default=64)
    ap.add_argument("--episode", type=int, default=1000)
    ap.add_argument("--bank", type=int, default=256)
    ap.add_argument("--eval-every", type=int, default=262144)
    ap.add_argument("--worlds", type=int, default=1000)
    ap.add_argument("--scale", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    ap.add_argument("--figure", default=None)
    a = ap.parse_args(argv)

    import numpy as np

    import slung  # noqa: F401  (float64 on before the task is built)
    from slung.sweep import wilson
    from _machine import machine
    import train_residual as tr

    t0 = time.perf_counter()
    r = tr.train(a.timesteps, a.envs, a.rollout, a.episode, a.bank, a.seed, eval_every=a.eval_every,
                 scale=a.scale)
    print(f"trained in {r['train_s']:.0f} s; curve {np.round(r['curve'], 4).tolist()}", flush=True)
    task = r["task"]
    curve_zero = r["curve_zero"]
    t1 = time.perf_counter()
    fresh = task.draw(a.worlds, a.seed + 1000)
    draw_s = time.perf_counter() - t1
    rows = {}
    for name, act in (("controller", None), ("residual", tr.mean_action(r["algo"], r["ts"]))):
        t1 = time.perf_counter()
        ev = tr.evaluate(task, fresh, act)
        ok = (ev["status"] == 0) & (ev["max_error"] < TARGET)
        p, lo, hi = wilson(int(ok.sum()), a.worlds)
        rows[name] = {"worlds": a.worlds, "success": int(ok.sum()), "success_rate": p, "wilson95": [lo, hi],
                      "max_error_p50": float(np.percentile(ev["max_error"], 50)),
                      "max_error_p95": float(np.percentile(ev["max_error"], 95)),
                      "failed": int((ev["status"] != 0).sum()), "return_mean": float(np.mean(ev["return"])),
                      "eval_s": time.perf_counter() - t1}
        print(name, rows[name], flush=True)
    out = {"scenario": "paper-gusty", "action": "residual", "library": "rejax PPO",
           "settings": vars(a), "steps": r["steps"].tolist(), "curve": r["curve"].tolist(), "curve_zero": curve_zero,
           "train_s": r["train_s"], "draw_s": draw_s, "total_s": time.perf_counter() - t0,
           "target_m": TARGET, "fresh": rows, "machine": machine()}
    print(json.dumps({k: v for k, v in out.items() if k != "machine"}, indent=1))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)
    if a.figure:
        figure(out, a.figure)
    return out


def figure(out: dict, path: str) -> None:
    """The learning curve of a run's JSON (``out``) against the controller alone, written to ``path``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = out["settings"]
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=120)
    ax.plot(out["steps"], out["curve"], "o-", ms=3, label="PPO residual (mean action)")
    ax.axhline(out["curve_zero"], color="k", ls="--", lw=1, label="controller alone (zero residual)")
    ax.set_xlabel("environment steps (1 ms control periods)")
    ax.set_ylabel("episode return, 16 training worlds")
    ax.set_title(f"paper-gusty, residual level, rejax PPO ({s['episode']} ms episodes, {s['envs']} envs)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path)


if __name__ == "__main__":
    main()

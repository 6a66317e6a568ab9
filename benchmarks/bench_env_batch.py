"""Where slung.env's per-lane time goes as the batch grows: the step with and without its auto-reset,
and the bytes of state each lane carries.

    python benchmarks/bench_env_batch.py [--scenario paper-smooth] [--batch 64 1024] [--steps 200]
                                         [--repeats 3] [--out benchmarks/results/env_batch.json]

For each batch B (lane-last, ``make(lanes=True)``), the same jitted ``lax.scan`` of ``--steps`` steps
of a zero residual as ``bench_env.py``, once with ``env.step`` (auto-reset: a select between the
stepped and a fresh state each period) and once with ``env.step_raw`` (no reset); the observation is
not used in either (XLA drops what is not used). ``state_bytes_per_lane`` is the size of the carried
:class:`slung.env.EnvState` over B. If the per-lane cost grows with B in both variants alike, the
auto-reset is not the cause.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

os.environ.setdefault("SLUNG_NO_CACHE", "1")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-smooth")
    ap.add_argument("--batch", type=int, nargs="+", default=[64, 1024])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np

    import slung.env
    from _machine import machine

    env = slung.env.make(a.scenario)
    rows = []
    for B in a.batch:
        params = jax.tree_util.tree_map(lambda x: np.broadcast_to(np.asarray(x), (B,) + np.shape(x)).copy(),
                                        env.default_params)
        keys = jax.random.split(jax.random.PRNGKey(0), B)
        state, _ = jax.jit(jax.vmap(env.reset))(keys, params)
        nbytes = sum(np.asarray(x).nbytes for x in jax.tree_util.tree_leaves(state))
        zero = jnp.zeros((B,) + env.action_shape)
        for variant in ("step", "step_raw"):
            if variant == "step":
                vstep = jax.vmap(env.step)

                def one(s, keys, i, params):
                    s, _, rew, done, _ = vstep(jax.vmap(jax.random.fold_in, (0, None))(keys, i), s, zero, params)
                    return s, rew
            else:
                vraw = jax.vmap(env.step_raw)

                def one(s, keys, i, params):
                    s, _, rew, done, _ = vraw(s, zero, params)
                    return s, rew

            def collect(state, keys, params, one=one):
                def body(c, i):
                    s, r = c
                    s, rew = one(s, keys, i, params)
                    return (s, r + rew), None
                (state, ret), _ = jax.lax.scan(body, (state, jnp.zeros(B)), jnp.arange(a.steps))
                return state, ret

            t0 = time.perf_counter()
            prog = jax.jit(collect).lower(state, keys, params).compile()
            compile_s = time.perf_counter() - t0
            walls = []
            for _ in range(a.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(prog(state, keys, params))
                walls.append(time.perf_counter() - t0)
            med = statistics.median(walls)
            row = {"batch": B, "variant": variant, "compile_s": compile_s, "run_s": med,
                   "us_per_lane_step": 1e6 * med / (B * a.steps), "env_steps_per_s": B * a.steps / med,
                   "state_bytes_per_lane": nbytes / B}
            rows.append(row)
            print(f"batch {B:5d} {variant:8s}: {row['env_steps_per_s']:10.0f} env-steps/s, "
                  f"{row['us_per_lane_step']:.2f} us a lane-step, state {nbytes / B:.0f} B a lane", flush=True)
    out = {"scenario": a.scenario, "steps": a.steps, "repeats": a.repeats, "rows": rows, "machine": machine()}
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()

"""Environment steps per second of slung.env at a few batch sizes, compile time apart.

    python benchmarks/bench_env.py [--scenario paper-smooth] [--batch 1 64 1024 4096] [--steps 200] [--repeats 3]
                                   [--action residual] [--lanes both] [--out benchmarks/results/env.json]

For each batch size B: ``--steps`` calls of ``env.step`` (auto-reset included, a zero action)
inside one jitted ``lax.scan`` of a ``vmap`` over B lanes, the way a JAX learner collects a
rollout; compiled once (``compile_s``), run ``--repeats`` times (median wall seconds, min, max).
``env_steps_per_s`` = B x steps / wall; ``agent_steps_per_s`` multiplies by the team size.
The episode is the scenario's own length (its ``sim.duration``), so resets happen when
``--steps`` exceeds it. Each batch size runs with the lane-last batched plant and controller
(``make(lanes=True)``, the default) and with the plain ``vmap`` of the unbatched step. The
persistent compile caches are off.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

os.environ.setdefault("SLUNG_NO_CACHE", "1")  # every compile a first compile
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-smooth")
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 64, 1024, 4096])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--action", default="residual")
    ap.add_argument("--lanes", default="both", choices=["both", "on", "off"],
                    help="lane-last batched plant and controller (make(lanes=True)), the plain vmap, or both")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np

    import slung
    import slung.env
    from _machine import machine

    envs = {lanes: slung.env.make(a.scenario, action=a.action, lanes=lanes)
            for lanes in {"both": (True, False), "on": (True,), "off": (False,)}[a.lanes]}
    env = next(iter(envs.values()))
    out = {"scenario": a.scenario, "action": a.action, "agents": env.n, "steps": a.steps, "repeats": a.repeats,
           "episode_length": int(env.default_params.sim.n_steps), "machine": machine(), "rows": []}
    for lanes, B in ((lanes, B) for B in a.batch for lanes in envs):
        env = envs[lanes]
        params = jax.tree_util.tree_map(lambda x: np.broadcast_to(np.asarray(x), (B,) + np.shape(x)).copy(),
                                        env.default_params)
        keys = jax.random.split(jax.random.PRNGKey(0), B)
        state, _ = jax.jit(jax.vmap(env.reset))(keys, params)
        zero = jnp.zeros((B,) + env.action_shape)
        vstep = jax.vmap(env.step)

        def collect(state, keys, params):
            def body(c, i):
                s, r = c
                s, _, rew, done, _ = vstep(jax.vmap(jax.random.fold_in, (0, None))(keys, i), s, zero, params)
                return (s, r + rew), done
            (state, ret), dones = jax.lax.scan(body, (state, jnp.zeros(B)), jnp.arange(a.steps))
            return state, ret, jnp.sum(dones)

        t0 = time.perf_counter()
        prog = jax.jit(collect).lower(state, keys, params).compile()
        compile_s = time.perf_counter() - t0
        walls = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            _, ret, resets = jax.block_until_ready(prog(state, keys, params))
            walls.append(time.perf_counter() - t0)
        med = statistics.median(walls)
        row = {"batch": B, "lanes": lanes, "compile_s": compile_s, "run_s": {"median": med, "min": min(walls), "max": max(walls)},
               "env_steps_per_s": B * a.steps / med, "agent_steps_per_s": B * a.steps * env.n / med,
               "resets": int(resets), "return_finite": bool(np.all(np.isfinite(np.asarray(ret))))}
        out["rows"].append(row)
        print(f"batch {B:5d}, lanes {'on ' if lanes else 'off'}: compile {compile_s:6.2f} s, {row['env_steps_per_s']:12.0f} env-steps/s, "
              f"{row['agent_steps_per_s']:12.0f} agent-steps/s (median of {a.repeats}, {a.steps} steps)", flush=True)
    print(json.dumps(out, indent=1))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()

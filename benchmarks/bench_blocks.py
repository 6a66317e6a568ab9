"""Large teams in cache-sized blocks: what stepping a team in blocks of agents could gain.

    python benchmarks/bench_blocks.py [--n 3000] [--block 300] [--steps 200] [--no-compile-options]
                                      [--out benchmarks/results/blocks.json]

A measured bound, not a feature. The bare loop of a run (the reference, the hierarchical
controller and the plant step, ``lax.scan`` over control periods; no rows, metrics or flags) is
compiled three ways: one ``ring`` team of n agents; n / block independent teams of ``block``
agents, stepped one after the other inside each control period (``lax.map``); and one team of
``block`` agents. The independent teams are not the same physics as one big team (there the
load and the cable solve couple every agent), so the middle figure is what a step computed in
blocks of agents could approach, with the coupling passes still to add. Best of 3 calls each.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def loop(b, blocks: int, steps: int):
    import jax
    import jax.numpy as jnp

    from slung.dynamics import step
    from slung.reference import reference_derivatives

    def team_step(s, mem, t):
        ref = reference_derivatives(b.reference, t, b.ref)
        u, mem2, _ = b.controller(t, s, ref, b.control, mem)
        s2, _ = step(s, u, b.plant, b.dt)
        return s2, mem2

    def body(c, k):
        t = k * b.dt
        if blocks == 1:
            return team_step(*c, t), None
        return jax.lax.map(lambda sm: team_step(sm[0], sm[1], t), c), None

    return jax.jit(lambda S, M: jax.lax.scan(body, (S, M), jnp.arange(steps))[0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--block", type=int, default=300)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--out", default=str(HERE / "results" / "blocks.json"))
    ap.add_argument("--no-compile-options", action="store_true",
                    help="compile without slung's compile options (slung._jaxsetup.COMPILER_OPTIONS)")
    a = ap.parse_args(argv)
    import jax
    import numpy as np

    import slung
    from _machine import machine  # benchmarks/ is this script's own directory
    from slung._jaxsetup import compile_lowered, compiler_options
    from slung.sim import build

    rows = []
    for n, blocks in ((a.n, 1), (a.block, a.n // a.block), (a.block, 1)):
        b = build(slung.scenarios.get("ring", n=n))
        S, M = b.state0, b.memory0
        if blocks > 1:
            S, M = jax.tree_util.tree_map(lambda x: np.stack([x] * blocks), (S, M))
        t0 = time.perf_counter()
        # compiled as slung compiles its own programs (with its compile options, unless
        # --no-compile-options), so that the figures are those of a run's step
        lowered = loop(b, blocks, a.steps).lower(S, M)
        f = lowered.compile() if a.no_compile_options else compile_lowered(lowered)
        jax.block_until_ready(f(S, M))
        first = time.perf_counter() - t0
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            jax.block_until_ready(f(S, M))
            best = min(best, time.perf_counter() - t0)
        us = best / a.steps * 1e6
        rows.append({"agents_per_team": n, "teams": blocks, "us_per_step": us, "us_per_uav_step": us / (n * blocks),
                     "compile_and_first_call_s": first})
        print(f"{blocks:3d} team(s) of {n:5d}: {us:8.1f} us per control step, {us / (n * blocks):.3f} us per UAV "
              f"(compile and first call {first:.1f} s)", flush=True)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps({"machine": machine(), "steps": a.steps,
                                          "compiler_options": {} if a.no_compile_options else compiler_options(),
                                          "rows": rows}, indent=2) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()

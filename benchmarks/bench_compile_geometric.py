"""How long the geometric controller's control step takes to trace (lower) and compile, per
allocation: the controller call alone, jit-ed on paper-smooth's built data.

    python benchmarks/bench_compile_geometric.py min-norm          # lower only: time, HLO size
    python benchmarks/bench_compile_geometric.py qp --compile      # and XLA's compile (slow for qp)

Prints the lowering wall time, the StableHLO text's line count and its while/case counts, and
with --compile the compile's wall and process CPU time (CPU time is the figure to compare on a
shared machine). Run the allocations in turn, not at once.
"""

import re
import sys
import time

import jax
import jax.numpy as jnp

jax.config.update("jax_enable_x64", True)

from slung._api import resolve  # noqa: E402
from slung.sim import build  # noqa: E402


def main(method: str, compile_too: bool) -> None:
    sc = resolve("paper-smooth", duration=0.2).updated(**{"controller.law": "geometric", "allocation.method": method})
    b = build(sc)
    ref = jnp.zeros((5, 3))
    f = lambda s, p, m: b.controller(jnp.asarray(0.0), s, ref, p, m)  # noqa: E731
    t0 = time.perf_counter()
    low = jax.jit(f).lower(b.state0, b.control, b.memory0)
    txt = low.as_text()
    print(f"{method}: lower {time.perf_counter() - t0:.1f} s, {txt.count(chr(10))} lines, "
          f"{len(re.findall('stablehlo.while', txt))} while, {len(re.findall('stablehlo.case', txt))} case", flush=True)
    if compile_too:
        t0, c0 = time.perf_counter(), time.process_time()
        low.compile()
        print(f"{method}: compile {time.perf_counter() - t0:.1f} s wall, {time.process_time() - c0:.1f} s CPU", flush=True)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "qp", "--compile" in sys.argv)

"""How long the geometric controller's control step takes to trace (lower) and compile, per
allocation: the controller call alone, jit-ed on paper-smooth's built data.

    python benchmarks/bench_compile_geometric.py min-norm          # lower only: time, HLO size
    python benchmarks/bench_compile_geometric.py qp --compile      # and XLA's compile (slow for qp)
    python benchmarks/bench_compile_geometric.py qp --run          # the whole 0.2 s run's program

Prints the lowering wall time, the StableHLO text's line count and its while/case counts, and
with --compile the compile's wall and process CPU time (CPU time is the figure to compare on a
shared machine). With --run, the whole 0.2 s paper-smooth run's program instead (build and compile
by ``slung.sim.Runner`` with no compilation cache, slung's XLA options as ``slung run`` has them):
its compile wall time and the process CPU time of building and compiling it. Each call adds its
figures to ``benchmarks/results/compile_geometric.json`` (key: allocation and mode, with the
machine). Run the allocations in turn, not at once.
"""

import json
import os
import re
import sys
import time
from pathlib import Path

os.environ["SLUNG_NO_CACHE"] = "1"  # every figure is a fresh compile, never jax's or slung's cache

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

jax.config.update("jax_enable_x64", True)

from slung._api import resolve  # noqa: E402
from slung.sim import build  # noqa: E402


def run_program(sc, method: str) -> None:
    """The whole run's program: Runner(sc) with no compilation cache."""
    from slung.sim import Runner

    t0, c0 = time.perf_counter(), time.process_time()
    runner = Runner(sc)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"{method}: run program compile {runner.compile_time:.1f} s wall; build and compile "
          f"{wall:.1f} s wall, {cpu:.1f} s CPU", flush=True)
    r = runner.run()
    record(f"{method} run", {"compile_s": runner.compile_time, "build_and_compile_s": wall,
                             "build_and_compile_cpu_s": cpu, "status": r.status})


def record(key: str, figures: dict) -> None:
    """Add one measurement to benchmarks/results/compile_geometric.json."""
    sys.path.insert(0, str(Path(__file__).parent))
    from _machine import machine

    out = Path(__file__).parent / "results" / "compile_geometric.json"
    res = json.loads(out.read_text()) if out.exists() else {}
    res[key] = {**figures, "command": "python benchmarks/bench_compile_geometric.py " + " ".join(sys.argv[1:]),
                "machine": machine()}
    out.write_text(json.dumps(res, indent=2, sort_keys=True) + "\n")


def main(method: str, compile_too: bool) -> None:
    sc = resolve("paper-smooth", duration=0.2).updated(**{"controller.law": "geometric", "allocation.method": method})
    if "--run" in sys.argv:
        return run_program(sc, method)
    b = build(sc)
    ref = jnp.zeros((5, 3))
    f = lambda s, p, m: b.controller(jnp.asarray(0.0), s, ref, p, m)  # noqa: E731
    t0 = time.perf_counter()
    low = jax.jit(f).lower(b.state0, b.control, b.memory0)
    txt = low.as_text()
    fig = {"lower_s": time.perf_counter() - t0, "stablehlo_lines": txt.count(chr(10)),
           "while": len(re.findall("stablehlo.while", txt)), "case": len(re.findall("stablehlo.case", txt))}
    print(f"{method}: lower {fig['lower_s']:.1f} s, {fig['stablehlo_lines']} lines, "
          f"{fig['while']} while, {fig['case']} case", flush=True)
    if compile_too:
        t0, c0 = time.perf_counter(), time.process_time()
        low.compile()
        fig.update(compile_s=time.perf_counter() - t0, compile_cpu_s=time.process_time() - c0)
        print(f"{method}: compile {fig['compile_s']:.1f} s wall, {fig['compile_cpu_s']:.1f} s CPU", flush=True)
    record(f"{method} controller", fig)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "qp", "--compile" in sys.argv)

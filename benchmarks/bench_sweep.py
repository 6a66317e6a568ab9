"""Sweep throughput: system-steps per second against the batch size, and Dask's overhead.

    python benchmarks/bench_sweep.py                 # B = 1, 16, 64, 256, 1024 (and 4096 with --big)
    python benchmarks/bench_sweep.py --dask 10000    # only: 10^4 short trials, local against 2 workers
    python benchmarks/bench_sweep.py --program 0,8,32,64   # only: the compiled program, no host work
    python benchmarks/bench_sweep.py --plant 32,64         # only: the plant step, vmap against lane-last
    python benchmarks/bench_sweep.py --end-to-end 1024 --duration 0.5   # only: run_parts, sampling included
    python benchmarks/bench_sweep.py --duration 20 --tile 64 --vmap-max 64   # paper-smooth's own 20 s trials
    python benchmarks/bench_sweep.py --compare-tiles 32,64 --sizes 1024 --duration 5   # only: tile widths, in turn
    python benchmarks/bench_sweep.py --compare-shared --sizes 1024 --duration 5   # only: shared reference or not
    python benchmarks/bench_sweep.py --program 0,64 --compare-shared   # only: the programs, shared reference too
    python benchmarks/bench_sweep.py --compare-compile-options 3,30,300 --duration 0.5   # only: ring teams, one tile

System-steps per second = control steps x trials / wall time of the batched run after
compilation; compilation is timed apart. The trials are paper-smooth (n = 3) with +-10 % UAV
masses, no rows kept (metrics only). The single-run rate is ``Runner.run`` of one trial without
rows. "vmap" rows are one B-wide ``Runner.run_batch``; "tiled" rows are what a sweep runs: B
trials in ``--tile``-wide programs, ``--threads`` calls at a time, the reference shared by the
tile (no ``reference.*`` key varies). Writes benchmarks/results/sweep.json.
``--dask N`` measures only a sweep of N short trials in this process against a LocalCluster
of ``--workers`` processes, and writes benchmarks/results/sweep_dask.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path


def _trials(n: int, duration: float, seed: int = 0, base="paper-smooth"):
    from slung.sweep import load_spec, trial

    spec = load_spec({"base": base, "trials": n, "seed": seed, "set": {"sim.duration": duration},
                      "random": {"team.mass": {"dist": "uniform", "low": 0.9, "high": 1.1, "relative": True}}})
    return [trial(spec, k).scenario for k in range(n)]


def compile_option_rates(teams, lanes: int, duration: float, repeats: int) -> list:
    """One ``lanes``-wide tile of ``ring`` trials (+-10 % UAV masses, shared reference, no rows) per
    team size, compiled with and without slung's compile options (``slung._jaxsetup.COMPILER_OPTIONS``),
    called in turn: microseconds per lane and control step, median of ``repeats`` calls each."""
    import slung
    from slung import _jaxsetup
    from slung.sim import Runner

    saved = dict(_jaxsetup.COMPILER_OPTIONS)
    out = []
    for n in teams:
        scs = _trials(lanes, duration, base=slung.scenarios.get("ring", n))
        steps = int(round(duration / scs[0].sim.control_dt))
        us, compile_s = {"on": [], "off": []}, {}
        for k in range(repeats + 1):
            for key in ("on", "off") if k % 2 == 0 else ("off", "on"):
                _jaxsetup.COMPILER_OPTIONS.clear()
                _jaxsetup.COMPILER_OPTIONS.update(saved if key == "on" else {})
                runner = Runner(scs[0])  # a runner keeps its batched program; slung's cache keys it by the options
                t0 = time.perf_counter()
                res = runner.run_batch(scs, shared_reference=True)
                wall = time.perf_counter() - t0
                assert all(r.status == "ok" for r in res), {r.status for r in res}
                if k == 0:
                    compile_s[key] = wall  # the first call compiles
                else:
                    us[key].append(wall / (steps * lanes) * 1e6)
        _jaxsetup.COMPILER_OPTIONS.update(saved)
        row = {"n": n, "lanes": lanes, "steps": steps, "first_call_s": compile_s,
               "us_per_lane_step": {k: statistics.median(v) for k, v in us.items()}, "each": us,
               "ratio_on_over_off": statistics.median(a / b for a, b in zip(us["on"], us["off"]))}
        out.append(row)
        print(f"ring n = {n:4d}, {lanes} lanes: {row['us_per_lane_step']['on']:.2f} us per lane-step with the "
              f"compile options, {row['us_per_lane_step']['off']:.2f} without ({row['ratio_on_over_off']:.2f}x); "
              f"first call {compile_s['on']:.1f} / {compile_s['off']:.1f} s", flush=True)
    return out


def batch_rates(sizes, duration: float, repeats: int, tile: int, threads: int, vmap_max: int | None = None) -> dict:
    from slung.sweep._execute import _run_many, _runner, program_key

    scs = _trials(max(sizes), duration)
    steps = int(round(duration / scs[0].sim.control_dt))
    runner = _runner(program_key(scs[0]), scs[0])
    out = {"duration_s": duration, "steps": steps, "rows": [], "tiled": []}

    runner.run(scenario=scs[0], keep_rows=False)  # warm-up: the first call pays one-off costs
    single = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = runner.run(scenario=scs[0], keep_rows=False)
        single.append(time.perf_counter() - t0)
        assert res.status == "ok", res.status
    s_rate = steps / statistics.median(single)
    out["single"] = {"wall_s": statistics.median(single), "system_steps_per_s": s_rate,
                     "compile_s": runner.compile_time}
    print(f"single run: {statistics.median(single) * 1e3:.1f} ms for {steps} steps = {s_rate:.3g} steps/s "
          f"(compile {runner.compile_time:.2f} s)", flush=True)

    def measure(label, fn, B):
        t0 = time.perf_counter()
        first = fn()  # compiles the program for this width
        t_first = time.perf_counter() - t0
        walls = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = fn()
            walls.append(time.perf_counter() - t0)
        assert all(r.status == "ok" for r in res), {r.status for r in res}
        assert [r.metrics["load_error"]["all"]["max"] for r in res] == \
            [r.metrics["load_error"]["all"]["max"] for r in first]
        wall = statistics.median(walls)
        row = {"B": B, "wall_s": wall, "compile_s": max(0.0, t_first - wall),
               "system_steps_per_s": steps * B / wall, "ratio_to_single": steps * B / wall / s_rate}
        print(f"{label} B = {B:5d}: {wall:8.3f} s, {row['system_steps_per_s']:.3g} system-steps/s "
              f"({row['ratio_to_single']:.2f}x single), compile {row['compile_s']:.2f} s", flush=True)
        return row

    for B in [b for b in sizes if vmap_max is None or b <= vmap_max]:  # one B-wide vmap-ed program (Runner.run_batch)
        out["rows"].append(measure("vmap", lambda: runner.run_batch(scs[:B], keep_rows=False), B))
    for B in sizes:  # what a sweep runs: tile-wide programs, ``threads`` at a time
        if B >= tile:
            out["tiled"].append(measure(f"tile {tile} x {threads} threads",
                                        lambda: _run_many(runner, scs[:B], list(range(B)), tile, False, threads,
                                                          shared_reference=True), B))
    return out


def tile_rates(variants, B: int, duration: float, repeats: int, threads: int) -> dict:
    """B trials as a sweep runs them, in tiles of each (width, shared reference) variant, the
    variants measured in turn in one process (so that a drifting machine falls on each alike):
    system-steps per second per round. The trials share one reference, as a sweep's do when no
    ``reference.*`` key varies."""
    from slung.sweep._execute import _run_many, _runner, program_key

    scs = _trials(B, duration)
    steps = int(round(duration / scs[0].sim.control_dt))
    runner = _runner(program_key(scs[0]), scs[0])
    for w, sh in variants:  # compiles each variant
        _run_many(runner, scs[:2 * w], list(range(2 * w)), w, False, threads, shared_reference=sh)
    rates: dict = {v: [] for v in variants}
    for _ in range(repeats):
        for w, sh in variants:
            t0 = time.perf_counter()
            res = _run_many(runner, scs, list(range(B)), w, False, threads, shared_reference=sh)
            wall = time.perf_counter() - t0
            assert all(r.status == "ok" for r in res), {r.status for r in res}
            rates[(w, sh)].append(steps * B / wall)
            print(f"{time.strftime('%H:%M:%S')} B = {B}, tile {w:3d}{', shared reference' if sh else ''}: "
                  f"{wall:.2f} s, {steps * B / wall:.3g} system-steps/s", flush=True)
    return {"B": B, "duration_s": duration, "steps": steps, "threads": threads,
            "rows": [{"tile": w, "shared_reference": sh, "system_steps_per_s": rates[(w, sh)],
                      "median": statistics.median(rates[(w, sh)])} for w, sh in variants]}


def program_rates(widths, duration: float, repeats: int, shared: bool = False) -> dict:
    """The compiled chunk program alone, no host work: microseconds per lane and step.

    Width 0 is the unbatched program; width B the B-wide vmap-ed one, every lane the same
    trial, its reference per lane; with ``shared`` also the program that takes the reference
    unbatched (what a sweep runs when no ``reference.*`` key varies), as width "B shared".
    Best of ``repeats`` calls of one chunk, the programs called in turn (so that a drifting
    machine falls on every width alike).
    """
    import jax
    import numpy as np

    from bench_sim import _cost  # benchmarks/ is this script's own directory
    from slung.sim import carry0 as _carry0
    from slung.sim._program import _compiled
    from slung.sweep._execute import _runner, program_key

    sc = _trials(1, duration)[0]
    runner = _runner(program_key(sc), sc)
    b = runner.built
    progs = {}
    variants = [(B, False) for B in widths] + ([(B, True) for B in widths if B] if shared else [])
    for B, sh in variants:
        (prog, pc, pt), ct = _compiled(b, runner.chunk, False, None if B == 0 else B, shared_ref=sh)
        if B:
            c, t = pc.pack_many([_carry0(b)] * B), pt.pack_many([b.trial()] * B)
        else:
            c, t = pc.pack(_carry0(b)), pt.pack(b.trial())
        c, t = jax.device_put(c), jax.device_put(t)
        jax.block_until_ready(prog(c, t, np.asarray(0)))
        progs[(B, sh)] = (prog, c, t, ct)
    best = {v: float("inf") for v in variants}
    for _ in range(repeats):
        for (B, sh), (prog, c, t, _) in progs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(prog(c, t, np.asarray(0)))
            best[(B, sh)] = min(best[(B, sh)], (time.perf_counter() - t0) / runner.chunk / max(B, 1) * 1e6)
    out = {"chunk": runner.chunk, "rows": []}
    for B, sh in variants:
        # XLA's static count of the chunk program, each loop body once: about one step, all lanes
        flops, nbytes = (_cost(progs[(B, sh)][0], k) for k in ("flops", "bytes accessed"))
        flops, nbytes = (None, None) if None in (flops, nbytes) else (flops / max(B, 1), nbytes / max(B, 1))
        out["rows"].append({"B": B, "shared_reference": sh, "us_per_lane_step": best[(B, sh)],
                            "compile_s": progs[(B, sh)][3], "xla_flops_per_lane": flops, "xla_bytes_per_lane": nbytes})
        cost = "" if flops is None else f"; XLA counts {flops:.3g} flops and {nbytes:.3g} bytes per lane and step"
        name = "unbatched" if B == 0 else f"B = {B:4d}" + (", shared reference" if sh else "")
        print(f"program alone, {name}: {best[(B, sh)]:.2f} us per lane and step "
              f"(compile {progs[(B, sh)][3]:.1f} s{cost})", flush=True)
    return out


def plant_rates(widths, repeats: int, steps: int = 200) -> dict:
    """The plant step alone at each width: ``jax.vmap(slung.dynamics.step)`` (lanes first) against
    the lane-last step that batched programs run (``slung.dynamics._lanes``), in ns per lane and
    step. Every lane starts from paper-smooth's initial state with the controller's first inputs
    held (``steps`` steps, all cables taut), lane masses +-1 %; best of ``repeats`` calls, the two
    programs called in turn."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import slung
    from slung.dynamics import Params, _lanes, step
    from slung.reference import reference_derivatives

    sc = slung.scenarios.get("paper-smooth")
    b = slung.build(sc)
    tr = b.trial()
    u, _, _ = b.controller(0.0, b.state0, reference_derivatives(b.reference, 0.0, tr.ref), tr.control, b.memory0)
    h = b.dt
    out = {"steps": steps, "rows": []}
    for B in widths:
        bc = lambda x: np.broadcast_to(np.asarray(x), (B,) + np.shape(x)).copy()  # noqa: E731
        S, U = jax.tree_util.tree_map(bc, b.state0), jax.tree_util.tree_map(bc, u)
        p = b.plant
        m = np.asarray(p.m)[None] * (1 + 0.01 * np.random.default_rng(0).uniform(-1, 1, (B, p.m.shape[0])))
        P = Params(m, bc(p.J), bc(p.L), bc(p.m_L), bc(p.g), p.cable)
        first = jax.jit(lambda s, u_, pp: jax.lax.fori_loop(
            0, steps, lambda i, s_: jax.vmap(lambda a, c, d: step(a, c, d, h)[0])(s_, u_, pp), s))
        last = jax.jit(lambda s, u_, pp: jax.lax.fori_loop(0, steps, lambda i, s_: _lanes.step(s_, u_, pp, h)[0], s))
        progs = {}
        for name, f, args in (("vmap", first, (S, U, P)), ("lane_last", last, _lanes.to_lanes((S, U, P)))):
            t0 = time.perf_counter()
            c = f.lower(*args).compile()
            progs[name] = (c, args, time.perf_counter() - t0)
            jax.block_until_ready(c(*args))
        best = {k: float("inf") for k in progs}
        for _ in range(repeats):
            for k, (c, args, _) in progs.items():
                t0 = time.perf_counter()
                jax.block_until_ready(c(*args))
                best[k] = min(best[k], (time.perf_counter() - t0) / steps / B * 1e9)
        a, z = progs["vmap"][0](*progs["vmap"][1]), _lanes.from_lanes(progs["lane_last"][0](*progs["lane_last"][1]))
        diff = max(float(jnp.max(jnp.abs(x - y))) for x, y in zip(jax.tree_util.tree_leaves(a),
                                                                  jax.tree_util.tree_leaves(z)))
        row = {"B": B, "vmap_ns": best["vmap"], "lane_last_ns": best["lane_last"],
               "compile_s": {k: v[2] for k, v in progs.items()}, "max_abs_difference": diff}
        out["rows"].append(row)
        print(f"plant step, B = {B:4d}: vmap {best['vmap']:.0f} ns, lane-last {best['lane_last']:.0f} ns per lane "
              f"and step ({best['lane_last'] / best['vmap']:.2f}x; states agree to {diff:.1e})", flush=True)
    return out


def end_to_end(n: int, duration: float, repeats: int, threads: int) -> dict:
    """A sweep's own work for ``n`` trials in one part, sampling to trial table (``run_parts``),
    warm (the program compiled by a first call): system-steps per second, and the host work
    per trial outside the program (sampling and validating, grouping and building)."""
    from slung.sweep import load_spec
    from slung.sweep._execute import _groups, run_parts
    from slung.sweep._sampling import trial

    spec = load_spec({"base": "paper-smooth", "trials": n, "seed": 0, "part_size": n, "set": {"sim.duration": duration},
                      "random": {"team.mass": {"dist": "uniform", "low": 0.9, "high": 1.1, "relative": True}}})
    steps = int(round(duration / spec.base.sim.control_dt))
    run_parts(spec, [0], threads=threads)  # compiles
    walls, sample, group = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_parts(spec, [0], threads=threads)
        walls.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        points, base = spec.points, spec.base.model_dump(exclude_none=True)
        scs = [trial(spec, k, points, base).scenario for k in range(n)]
        t1 = time.perf_counter()
        _groups(scs, [])
        sample.append(t1 - t0)
        group.append(time.perf_counter() - t1)
    wall = statistics.median(walls)
    out = {"trials": n, "steps": steps, "threads": threads, "wall_s": wall, "system_steps_per_s": n * steps / wall,
           "sample_ms_per_trial": statistics.median(sample) / n * 1e3,
           "group_and_build_ms_per_trial": statistics.median(group) / n * 1e3}
    print(f"end to end, {n} trials of {steps} steps: {wall:.2f} s, {out['system_steps_per_s']:.3g} system-steps/s; "
          f"per trial {wall / n * 1e3:.2f} ms, of which sampling {out['sample_ms_per_trial']:.2f} ms and grouping "
          f"and building {out['group_and_build_ms_per_trial']:.2f} ms", flush=True)
    return out


def dask_overhead(n: int, duration: float, workers: int, part_size: int) -> dict:
    """Wall time of one n-trial sweep in this process against the same sweep on a LocalCluster.

    Both write a sweep directory (parts, summary, figures), as ``slung sweep`` does. A small
    sweep first compiles the program here and leaves it in slung's persistent compilation
    cache, so the local figure has no compilation and a worker reads the program from that
    cache; the cluster's start and each worker's import and cache read are in the Dask figure.
    """
    import tempfile

    import slung
    from slung.sweep import load_spec

    spec = {"base": "paper-smooth", "trials": n, "seed": 0, "part_size": part_size,
            "set": {"sim.duration": duration},
            "random": {"load.mass": {"dist": "uniform", "low": 0.9, "high": 1.1, "relative": True}}}
    t0 = time.perf_counter()
    slung.sweep(dict(spec, trials=64))
    warm = time.perf_counter() - t0
    out = {"trials": n, "duration_s": duration, "steps": int(round(duration / 1e-3)), "workers": workers,
           "part_size": part_size, "tile": load_spec(spec).tile, "warmup_64_trials_s": warm}
    print(f"warm-up (64 trials, compiles here): {warm:.1f} s", flush=True)
    for name, kw in (("local", {}), (f"dask_{workers}_workers", {"workers": workers})):
        load0 = os.getloadavg()
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            df = slung.sweep(spec, Path(d) / "sw", **kw)
            wall = time.perf_counter() - t0
        assert len(df) == n and sorted(df["trial"]) == list(range(n))
        assert set(df["status"]) == {"ok"}, df["status"].value_counts().to_dict()
        out[name] = {"wall_s": wall, "trials_per_s": n / wall, "loadavg_before": load0,
                     "loadavg_after": os.getloadavg()}
        print(f"{name}: {n} trials of {duration:g} s in {wall:.1f} s ({n / wall:.0f} trials/s), "
              f"load average {load0[0]:.2f} -> {os.getloadavg()[0]:.2f}", flush=True)
    out["dask_over_local"] = out[f"dask_{workers}_workers"]["wall_s"] / out["local"]["wall_s"]
    print(f"Dask / local wall time: {out['dask_over_local']:.3f} (target < 1.15)", flush=True)
    return out


def _write(res: dict, out, default: str) -> None:
    path = Path(out or Path(__file__).with_name("results") / default)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {path}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1.0, help="simulated time per trial, s")
    ap.add_argument("--sizes", default="1,16,64,256,1024", help="batch sizes")
    ap.add_argument("--big", action="store_true", help="also B = 4096")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dask", type=int, default=0, metavar="N",
                    help="only N short trials, local against Dask (writes sweep_dask.json)")
    ap.add_argument("--dask-duration", type=float, default=0.05)
    ap.add_argument("--part-size", type=int, default=500, help="trials per part (one Dask task), --dask")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tile", type=int, default=64, help="lanes per tile (a spec's default)")
    ap.add_argument("--vmap-max", type=int, default=None, metavar="B",
                    help="one B-wide vmap only up to this B, tiles above (a 1024-wide vmap of 20 s trials takes minutes)")
    ap.add_argument("--threads", type=int, default=None, help="calls at a time (default: as a sweep, cores + 1)")
    ap.add_argument("--program", default="", metavar="WIDTHS",
                    help="only the compiled program at these widths (0 = unbatched), e.g. 0,8,32,64 "
                         "(writes sweep_program.json)")
    ap.add_argument("--plant", default="", metavar="WIDTHS",
                    help="only the plant step, vmap against lane-last, at these widths (writes sweep_plant.json)")
    ap.add_argument("--end-to-end", type=int, default=0, metavar="N",
                    help="only a sweep's run_parts of N trials, warm (writes sweep_end_to_end.json)")
    ap.add_argument("--compare-tiles", default="", metavar="WIDTHS",
                    help="only: the largest of --sizes in tiles of these widths, in turn (writes sweep_tiles.json)")
    ap.add_argument("--compare-shared", action="store_true",
                    help="only: the largest of --sizes in --tile-wide tiles with and without a shared reference, "
                         "in turn (writes sweep_shared_reference.json); with --program, also each width's "
                         "program with the shared reference")
    ap.add_argument("--compare-compile-options", default="", metavar="TEAMS",
                    help="only: one --tile-wide tile of ring trials per team size, with and without slung's "
                         "compile options, in turn (writes sweep_compile_options.json)")
    ap.add_argument("--out", default=None, help="results JSON (default results/sweep.json, sweep_dask.json)")
    a = ap.parse_args(argv)
    if a.program or a.plant:  # compile afresh: a program read from slung's cache does not give XLA's cost analysis
        os.environ["SLUNG_NO_CACHE"] = "1"
    import slung  # noqa: F401  (x64)
    from slung.sweep._execute import local_threads

    a.threads = local_threads() if a.threads is None else a.threads

    from _machine import machine as _machine  # benchmarks/ is this script's own directory

    machine = _machine()
    if a.dask:
        res = {"machine": machine, "dask": dask_overhead(a.dask, a.dask_duration, a.workers, a.part_size)}
        return _write(res, a.out, "sweep_dask.json")
    if a.compare_compile_options:
        teams = [int(x) for x in a.compare_compile_options.split(",")]
        res = {"machine": machine, "duration_s": a.duration,
               "compile_options": compile_option_rates(teams, a.tile, a.duration, a.repeats)}
        return _write(res, a.out, "sweep_compile_options.json")
    if a.end_to_end:
        res = {"machine": machine, "end_to_end": end_to_end(a.end_to_end, a.duration, a.repeats, a.threads)}
        return _write(res, a.out, "sweep_end_to_end.json")
    sizes = [int(x) for x in a.sizes.split(",")] + ([4096] if a.big else [])
    if a.compare_tiles or (a.compare_shared and not a.program):  # the largest of --sizes, variants in turn
        variants = [(int(w), True) for w in a.compare_tiles.split(",")] if a.compare_tiles \
            else [(a.tile, False), (a.tile, True)]
        res = {"machine": machine, "tiles": tile_rates(variants, max(sizes), a.duration, a.repeats, a.threads)}
        return _write(res, a.out, "sweep_tiles.json" if a.compare_tiles else "sweep_shared_reference.json")
    if a.plant:
        res = {"machine": machine, "plant": plant_rates([int(x) for x in a.plant.split(",")], max(a.repeats, 10))}
        return _write(res, a.out, "sweep_plant.json")
    if a.program:
        widths = [int(x) for x in a.program.split(",")]
        res = {"machine": machine, "program": program_rates(widths, a.duration, max(a.repeats, 5), a.compare_shared)}
        return _write(res, a.out, "sweep_program.json")
    res = {"machine": machine, "batch": batch_rates(sizes, a.duration, a.repeats, a.tile, a.threads, a.vmap_max)}
    best = max(res["batch"]["rows"] + res["batch"]["tiled"], key=lambda r: r["system_steps_per_s"])
    res["best"] = {"B": best["B"], "system_steps_per_s": best["system_steps_per_s"], "target": 1.5e6}
    print(f"best: B = {best['B']}, {best['system_steps_per_s']:.3g} system-steps/s (target 1.5e6)")
    _write(res, a.out, "sweep.json")


if __name__ == "__main__":
    main()

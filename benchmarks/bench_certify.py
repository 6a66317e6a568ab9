"""Benchmark of slung.certify: the paper's case, large teams, and the SDP path.

Usage::

    python benchmarks/bench_certify.py [--out benchmarks/results/certify.json] [--repeat 20]
                                       [--skip-sdp] [--naive]

Cases (targets for a 2-core machine in brackets):

* ``paper_n3``: the paper's 3-agent team, fast path; first call and warm calls (< 50 ms);
* ``hetero_n1e4``: 10,000 agents, masses, lengths and gains uniform within +-20 % of the
  paper's (seed 0), per-agent bounds (< 2 s);
* ``identical_n1e6``: 1,000,000 identical agents, given as scalars with ``n=``, and as
  length-n arrays (< 1 s);
* ``sdp_hetero_n100``: the SDP path (chordal arrow form, CLARABEL) for 100 heterogeneous
  agents (< 30 s);
* ``naive_dense_n3`` (with ``--naive``): one inner solve of the unreduced dense SDP
  (full 36 x 36 P, 63 x 63 W_L) at the optimal alpha, for comparison.

Times exclude imports. Memory: ``tracemalloc`` peak of each case (numpy buffers included)
in a separate untimed run, and the process's peak resident set size.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

M_L = 0.225
KL = (9.0 * np.ones(3), 3.5 * np.ones(3), 0.2 * np.ones(3))
KU = (40.0 * np.array([1, 1, 1.5]), 10.0 * np.array([1, 1, 1.2]), 2.0 * np.array([1, 1, 2]))
TARGETS = {"paper_n3": 0.05, "hetero_n1e4": 2.0, "identical_n1e6": 1.0, "sdp_hetero_n100": 30.0}


def maxrss_mb() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 1024.0 if sys.platform != "darwin" else r / 2**20


def hetero(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    f = lambda *s: rng.uniform(0.8, 1.2, s)  # noqa: E731
    kU = tuple(k * f(n, 3) for k in KU)
    return dict(m_L=M_L, kL=KL, m=0.5 * f(n), L=f(n), kU=kU, c1=f(n), c2=f(n), c3=f(n))


def timed(fn, repeat: int = 1):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, times


def peak_mb(fn) -> float:
    tracemalloc.start()
    fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 2**20


def describe(cert) -> dict:
    return {"status": cert.status, "verified": bool(cert.verified), "alpha": cert.alpha, "size": cert.size,
            "n_evaluations": cert.n_evaluations, "timing": cert.timing,
            "verification_mode": None if cert.verification is None else cert.verification.mode}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results/certify.json")
    ap.add_argument("--repeat", type=int, default=20, help="warm calls for the paper case")
    ap.add_argument("--skip-sdp", action="store_true", help="skip the SDP case")
    ap.add_argument("--naive", action="store_true", help="also time one unreduced dense SDP solve at n = 3")
    args = ap.parse_args(argv)

    t_imp = time.perf_counter()
    from slung import certify as C

    t_imp = time.perf_counter() - t_imp
    results = {
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count(), "numpy": np.__version__},
        "import_s": t_imp,
        "maxrss_after_import_mb": maxrss_mb(),
        "cases": {},
    }
    cases = results["cases"]

    def report(name, rec):
        rec["maxrss_after_mb"] = maxrss_mb()
        cases[name] = rec
        tgt = TARGETS.get(name)
        main_t = rec.get("warm_median_s", rec.get("time_s"))
        flag = "" if tgt is None else (" ok" if main_t < tgt else " OVER TARGET") + f" (target {tgt:g} s)"
        extra = f", first call {rec['first_call_s'] * 1e3:.2f} ms" if "first_call_s" in rec else ""
        mem = (f"traced peak {rec['tracemalloc_peak_mb']:.1f} MB" if "tracemalloc_peak_mb" in rec
               else f"peak RSS so far {rec['maxrss_after_mb']:.0f} MB")
        print(f"{name:22s} {main_t * 1e3:10.2f} ms{extra}, {mem}{flag}  [{rec['status']}, verified={rec['verified']}]")

    # paper, n = 3
    paper = lambda: C.certify(M_L, KL, [0.5] * 3, [1.0] * 3, KU, 1.0, 1.0, 1.0)  # noqa: E731
    cert, t_first = timed(paper)
    _, t_warm = timed(paper, args.repeat)
    rec = describe(cert)
    rec.update(first_call_s=t_first[0], warm_median_s=statistics.median(t_warm), warm_min_s=min(t_warm),
               tracemalloc_peak_mb=peak_mb(paper), alpha_max=cert.alpha_max,
               slowest_mode=cert.slowest.to_json_dict(), load_position_bound_m=list(cert.bounds.load_position),
               bounds_c=1.0)
    report("paper_n3", rec)

    # heterogeneous, n = 10,000
    data = hetero(10_000)
    run = lambda: C.certify(**data)  # noqa: E731
    cert, t = timed(run, 3)
    rec = describe(cert)
    rec.update(time_s=statistics.median(t), times_s=t, tracemalloc_peak_mb=peak_mb(run), n=10_000)
    report("hetero_n1e4", rec)

    # identical, n = 1,000,000
    n6 = 10**6
    run = lambda: C.certify(M_L, KL, 0.5, 1.0, KU, 1.0, 1.0, 1.0, n=n6)  # noqa: E731
    cert, t = timed(run, 3)
    rec = describe(cert)
    rec.update(time_s=statistics.median(t), times_s=t, tracemalloc_peak_mb=peak_mb(run), n=n6, inputs="scalars, n=")
    report("identical_n1e6", rec)
    arr = dict(m=np.full(n6, 0.5), L=np.full(n6, 1.0), kU=tuple(np.tile(k, (n6, 1)) for k in KU))
    c = np.ones(n6)
    run = lambda: C.certify(M_L, KL, arr["m"], arr["L"], arr["kU"], c, c, c)  # noqa: E731
    cert, t = timed(run, 3)
    rec = describe(cert)
    rec.update(time_s=statistics.median(t), times_s=t, tracemalloc_peak_mb=peak_mb(run), n=n6,
               inputs="length-n arrays (about 100 MB of input)")
    report("identical_n1e6_arrays", rec)

    # SDP, heterogeneous n = 100
    if not args.skip_sdp:
        data = hetero(100, seed=1)
        fast = C.certify(**data)
        run = lambda: C.certify(**data, method="sdp")  # noqa: E731
        cert, t = timed(run)
        rec = describe(cert)
        rec.update(time_s=t[0], form=cert.form, solver=cert.solver, n=100,
                   size_rel_diff_vs_fast=(cert.size - fast.size) / fast.size)
        report("sdp_hetero_n100", rec)

    if args.naive:
        fast = paper()
        run = lambda: C.certify(M_L, KL, [0.5] * 3, [1.0] * 3, KU, 1.0, 1.0, 1.0, method="sdp",  # noqa: E731
                                form="dense", alpha_range=(fast.alpha, fast.alpha))
        cert, t = timed(run)
        rec = describe(cert)
        rec.update(time_s=t[0], note="one inner solve of the unreduced dense SDP at the optimal alpha",
                   size_rel_diff_vs_fast=(cert.size - fast.size) / fast.size)
        report("naive_dense_n3", rec)

    results["maxrss_end_mb"] = maxrss_mb()
    print(f"peak RSS {results['maxrss_end_mb']:.0f} MB (after imports {results['maxrss_after_import_mb']:.0f} MB), "
          f"import {t_imp:.2f} s")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2, default=float))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

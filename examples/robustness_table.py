"""Print the robustness table (Markdown) of a ``slung sweep examples/robustness.toml`` run (the parts
written so far, so a sweep still running gives the rows it has).

    python examples/robustness_table.py runs/robustness

One row per controller, gain set (and allocation, when the sweep varies it) and mean wind: trials, success rate with its 95 % Wilson interval
(status ok and the steady load error under the spec's threshold), and the steady load error's p50,
p95 and max over the trials (a trial that did not finish ok counts as an infinite error, so p95 and
max read "inf" when more than 5 % or any trial failed).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from slung.sweep import wilson


def table(run: Path) -> str:
    df = pd.concat([pd.read_parquet(p) for p in sorted((run / "trials").glob("part-*.parquet"))], ignore_index=True)
    success = json.loads((run / "sweep.json").read_text())["spec"]["success"]  # the parts written so far
    metric, thr = success["metric"], success["threshold"]
    alloc = "allocation.method" in df.columns  # a column of its own when the sweep varies the allocation
    lines = [f"| controller | gains | {'allocation | ' if alloc else ''}mean wind (m/s) | trials | success (95 % Wilson) "
             f"| {metric} p50 | p95 | max |",
             "|---|---|---|" + ("---|" if alloc else "") + "---|---|---|---|---|"]
    fmt = lambda x: "inf" if not np.isfinite(x) else f"{x * 100:.1f} cm" if x < 1 else f"{x:.3g} m"
    for point, sel in df.groupby("point"):
        first = sel.iloc[0]
        e = np.where(sel["status"].to_numpy() == "ok", sel[metric].to_numpy(float), np.inf)
        e = np.where(np.isfinite(e), e, np.inf)
        ok = int((e < thr).sum())
        p, lo, hi = wilson(ok, len(e))
        wind = float(np.linalg.norm([first.get(f"wind.mean[{k}]", 0.0) for k in range(3)]))
        a = f"{first['allocation.method']} | " if alloc else ""
        lines.append(f"| {first.get('controller.law', 'paper')} | {first.get('gains.set', 'auto')} | {a}{wind:g} | {len(e)} | "
                     f"{p * 100:.0f} % ({lo * 100:.0f}-{hi * 100:.0f} %) | {fmt(np.quantile(e, 0.5, method='inverted_cdf'))} | "
                     f"{fmt(np.quantile(e, 0.95, method='inverted_cdf'))} | {fmt(e.max())} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table(Path(sys.argv[1])))

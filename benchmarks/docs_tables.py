"""The measured tables of the docs, rendered from the JSON that the benchmark scripts write.

    python benchmarks/docs_tables.py            # print every table
    python benchmarks/docs_tables.py --write    # rewrite the tables in docs/ in place

Each table in a docs page sits between ``<!-- table: NAME ... -->`` and ``<!-- /table -->``; its rows
are exactly :func:`render` of ``NAME`` (``tests/test_docs_tables.py`` checks that, and reruns a few
rows of each JSON against the current code). Numbers are printed to 3 significant digits (times to
0.01 s, angles to 0.1 degree), so a table agrees with its JSON to that rounding.

========================  ==========================================  ===============================
table                     JSON                                        written by
========================  ==========================================  ===============================
``controllers``           ``benchmarks/results/controllers.json``      ``compare_controllers.py``
``world-effects``         ``benchmarks/results/world_effects.json``    ``world_effects.py``
``world-failure``         ``benchmarks/results/world_effects.json``    ``world_effects.py``
``allocation``            ``benchmarks/results/allocation.json``       ``bench_allocation.py``
========================  ==========================================  ===============================
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
#: table name -> (docs page, JSON file)
TABLES = {
    "controllers": ("docs/controllers.md", "controllers.json"),
    "world-effects": ("docs/realworld.md", "world_effects.json"),
    "world-failure": ("docs/realworld.md", "world_effects.json"),
    "allocation": ("docs/allocation.md", "allocation.json"),
}
BEGIN = re.compile(r"^<!-- table: ([a-z-]+)\b.*-->$")
END = "<!-- /table -->"


def sig(v: float, digits: int = 3) -> str:
    """``v`` to ``digits`` significant digits, trailing zeros kept (0.547, 1.20, 457, 6113)."""
    if v == 0 or not math.isfinite(v):
        return "0" if v == 0 else str(v)
    decimals = max(0, digits - 1 - math.floor(math.log10(abs(v))))
    return f"{v:.{decimals}f}"


def length(v: float | None) -> str:
    """A distance in m: millimetres below 1 m, metres from there."""
    if v is None:
        return "—"
    return f"{sig(v * 1e3)} mm" if abs(v) < 1 else f"{sig(v)} m"


def seconds(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f} s"


def status(row: dict) -> str:
    t = row.get("t_fail")
    return row["status"] if t is None else f"{row['status']} at {t:.2f} s"


def factor(v: float | None) -> str:
    return "—" if v is None else f"{sig(v, 2)}×"


def _controllers(d: dict) -> list[str]:
    head = ["| controller | the same run alone | status | load error RMS / max | steady RMS (t ≥ 10 s) | peak thrust "
            "| peak tilt | slack time | compile | run (real-time factor) |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    rows = []
    for c in d["cases"]:
        cmd = " ".join(["slung run", c["scenario"], *(f"--set {k}={v}" for k, v in c["settings"].items())])
        rows.append(f"| {c['controller']} | `{cmd}` | {status(c)} | {length(c['load_error_rms_m'])} / "
                    f"{length(c['load_error_max_m'])} | {length(c['load_error_steady_rms_m'])} | "
                    f"{sig(c['peak_thrust_N'])} N | {c['peak_tilt_deg']:.1f}° | {seconds(c['slack_time_s'])} | "
                    f"{c['compile_time_s']:.1f} s | {c['run_time_s']:.2f} s ({factor(c['real_time_factor'])}) |")
    return head + rows


def _world_effects(d: dict) -> list[str]:
    head = ["| effect on `paper-smooth` | status | load error RMS / max | time with a cable slack | rotor saturation "
            "| peak tilt | real-time factor |",
            "|---|---|---|---|---|---|---|"]
    rows = [f"| {r['case']} | {status(r)} | {length(r['load_error_rms'])} / {length(r['load_error_max'])} | "
            f"{seconds(r['slack_time'])} | {seconds(r['rotor_saturation_time'])} | {r['peak_tilt_deg']:.1f}° | "
            f"{factor(r['real_time_factor'])} |" for r in d["effects"]]
    return head + rows


def _world_failure(d: dict) -> list[str]:
    head = ["| case | status | peak load error after the fault | time back under 5 cm | command |",
            "|---|---|---|---|---|"]
    rows = []
    for r in d["failure"]:
        rec = "never" if r["recovery_time"] is None else seconds(r["recovery_time"])
        rows.append(f"| {r['case']} | {status(r)} | {length(r['peak_error'])} | {rec} | `{r['command']}` |")
    return head + rows


def _allocation(d: dict) -> list[str]:
    head = ["| scenario | allocation | status | load error RMS | peak thrust | energy | min tension | slack time "
            "| min separation | infeasible steps | real time | compile |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    rows = [f"| {r['scenario']} | {r['allocation']} | {status(r)} | {length(r['load_error_rms_m'])} | "
            f"{sig(r['peak_thrust_N'])} N | {sig(r['energy_J'], 4)} J | {sig(r['min_tension_N'])} N | "
            f"{seconds(r['slack_time_s'])} | {length(r['min_uav_separation_m'])} | {r['infeasible_steps']} | "
            f"{factor(r['real_time_factor'])} | {r['compile_time_s']:.1f} s |" for r in d["closed_loop"]]
    return head + rows


_RENDER = {"controllers": _controllers, "world-effects": _world_effects, "world-failure": _world_failure,
           "allocation": _allocation}


def render(name: str, results: Path = RESULTS) -> list[str]:
    """The markdown lines (header, rule, rows) of table ``name`` from its JSON."""
    page, js = TABLES[name]
    return _RENDER[name](json.loads((results / js).read_text()))


def blocks(text: str) -> dict[str, list[str]]:
    """The tables of a page between their markers: name -> lines."""
    out, name, lines = {}, None, []
    for line in text.splitlines():
        m = BEGIN.match(line.strip())
        if m:
            name, lines = m.group(1), []
        elif line.strip() == END and name is not None:
            out[name] = lines
            name = None
        elif name is not None and line.strip():
            lines.append(line)
    return out


def rewrite(text: str, results: Path = RESULTS) -> str:
    """``text`` with every marked table replaced by its rendering."""
    out, skipping = [], False
    for line in text.splitlines():
        m = BEGIN.match(line.strip())
        if m:
            out.append(line)
            out.extend(["", *render(m.group(1), results), ""])  # blank lines: a table, not part of the comment
            skipping = True
        elif line.strip() == END and skipping:
            out.append(line)
            skipping = False
        elif not skipping:
            out.append(line)
    return "\n".join(out) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", action="store_true", help="rewrite the tables in the docs pages in place")
    args = ap.parse_args()
    for page in sorted({p for p, _ in TABLES.values()}):
        path = ROOT / page
        if args.write:
            path.write_text(rewrite(path.read_text()))
            print(f"rewrote {page}")
        else:
            for name in blocks(path.read_text()):
                print(f"\n{page}: {name}\n" + "\n".join(render(name)))


if __name__ == "__main__":
    main()

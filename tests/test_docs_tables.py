"""The docs' measured tables are the benchmark scripts' output, and that output is today's code's.

Two links, each checked:

1. A table in a page (between its ``<!-- table: NAME -->`` markers) is exactly
   ``benchmarks/docs_tables.py``'s rendering of its JSON in ``benchmarks/results/``: every number
   agrees with the JSON to the printed rounding (3 significant digits; times to 0.01 s; angles to
   0.1 degree). Fast.
2. Some rows of each JSON, rerun now through the same function of the script that wrote it, agree
   with the JSON to ``RTOL`` (1e-6 relative: far above a host's rounding, 1e-12 and less on these
   metrics, and far below any change of behaviour). Slow (one 10 s or 20 s run per row).

When a change of the code moves a result, link 2 fails: rerun the script (the command in each JSON's
page) and then ``python benchmarks/docs_tables.py --write``.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RTOL = 1e-6


def _script(name: str):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


tables = _script("docs_tables")


@pytest.mark.parametrize("name", sorted(tables.TABLES))
def test_a_docs_table_is_its_json_rendered(name):
    page, _ = tables.TABLES[name]
    found = tables.blocks((ROOT / page).read_text())
    assert name in found, f"{page} has no table marked {name!r}"
    assert found[name] == tables.render(name), (
        f"{page}: the {name} table differs from its JSON; run python benchmarks/docs_tables.py --write")


def test_the_formats_round_as_stated():
    assert [tables.sig(v) for v in (0.5468, 1.2013, 457.0, 6113.24, 0.004961)] == [
        "0.547", "1.20", "457", "6113", "0.00496"]
    assert tables.length(0.0013534) == "1.35 mm" and tables.length(2.5965) == "2.60 m"
    assert tables.status({"status": "event_limit", "t_fail": 10.57}) == "event_limit at 10.57 s"


def _close(now: dict, then: dict, keys):
    for k in keys:
        a, b = now[k], then[k]
        if isinstance(b, str) or b is None or isinstance(b, bool):
            assert a == b, (k, a, b)
        else:
            assert a == pytest.approx(b, rel=RTOL, abs=1e-12), (k, a, b)


@pytest.mark.slow
def test_controllers_json_is_todays_paper_smooth():
    cc = _script("compare_controllers")
    then = json.loads((ROOT / "benchmarks/results/controllers.json").read_text())["cases"][0]
    assert (then["scenario"], then["settings"]) == ("paper-smooth", {})
    now = cc._case("paper-smooth", None, {}, None)
    _close(now, then, ["status", "t_fail", "load_error_rms_m", "load_error_max_m", "load_error_steady_rms_m",
                       "peak_thrust_N", "peak_tilt_deg", "slack_time_s"])


@pytest.mark.slow
# rows that keep every cable taut: a row that loses a cable (the printed gains in drag or noise) is
# chaotic, so its stop time depends on the host's rounding (docs/realworld.md says so)
@pytest.mark.parametrize("case", ["drag only, min-norm allocation", "rotor limits + 20 ms lag",
                                  "ring-failure, reconfigured after 0.1 s over the default 3 s handover"])
def test_world_effects_json_is_todays(case):
    we = _script("world_effects")
    d = json.loads((ROOT / "benchmarks/results/world_effects.json").read_text())
    row = next(r for r in d["effects"] + d["failure"] if r["case"] == case)
    label, name, sets = next(c for c in we.CASES + we.FAILURE if c[0] == case)
    r = we._run(name, sets)
    m = r.metrics
    if "peak_error" in row:
        f = m["world"]["faults"][0]
        _close({"status": r.status, **f}, row, ["status", "peak_error", "recovery_time"])
    else:
        now = {"status": m["status"], "t_fail": m["t_fail"], "load_error_rms": m["load_error"]["all"]["rms"],
               "load_error_max": m["load_error"]["all"]["max"], "slack_time": m["slack"]["total_time"],
               "peak_tilt_deg": m["tilt_deg"]["peak"]}
        _close(now, row, list(now))


@pytest.mark.slow
def test_allocation_json_is_todays_ring_min_norm():
    ba = _script("bench_allocation")
    d = json.loads((ROOT / "benchmarks/results/allocation.json").read_text())
    then = next(r for r in d["closed_loop"] if r["scenario"] == "ring --n 12" and r["allocation"] == "min-norm")
    now = ba.closed_loop("ring", 12, "min-norm", d["duration_s"])
    _close(now, then, ["status", "t_fail", "load_error_rms_m", "peak_thrust_N", "energy_J", "min_tension_N",
                       "slack_time_s", "min_uav_separation_m", "infeasible_steps"])

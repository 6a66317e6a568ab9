"""Every file in ``examples/`` is tested, found by a glob (a new example needs no new test): a
Python example runs as written (MPLBACKEND=Agg) at a short duration; a sweep spec parses and
validates (fast tier) and runs at reduced size (slow tier: 2 trials per grid point, 1 s of flight,
tiles of 2, and of each grid axis one value per compiled program it makes, so every program of the
spec runs); a scenario file loads and flies 0.5 s. A file of another kind fails the test."""

import runpy
import tomllib
from pathlib import Path

import numpy as np
import pytest

import slung

EXAMPLES = Path(__file__).parents[1] / "examples"
FILES = sorted(p for p in EXAMPLES.iterdir() if p.is_file() and not p.name.startswith("."))
#: Scripts that read a finished sweep's output instead of running one (test_robustness_table_reads_a_sweep).
TABLE_SCRIPTS = {"robustness_table.py"}
#: Scripts that train a learner instead of flying a scenario, each with its own test file.
TRAINING_SCRIPTS = {"train_residual.py": "test_train_residual.py"}
PY = [p for p in FILES if p.suffix == ".py" and p.name not in TABLE_SCRIPTS | set(TRAINING_SCRIPTS)]
TOML = [p for p in FILES if p.suffix == ".toml"]


def _is_sweep(path):
    return {"base", "trials"} <= set(tomllib.loads(path.read_text()))


SWEEPS = [p for p in TOML if _is_sweep(p)]
SCENARIOS = [p for p in TOML if not _is_sweep(p)]


def test_every_example_is_of_a_kind_this_file_tests():
    assert FILES and {p.suffix for p in FILES} <= {".py", ".toml"}, [p.name for p in FILES]
    assert len(PY) + len(TABLE_SCRIPTS) + len(TRAINING_SCRIPTS) + len(TOML) == len(FILES) and SWEEPS
    assert all((EXAMPLES / name).is_file() for name in TABLE_SCRIPTS | set(TRAINING_SCRIPTS))
    assert all((Path(__file__).parent / test).is_file() for test in TRAINING_SCRIPTS.values())


# What each Python example must show; an example not listed here must at least run, return
# results whose status is "ok", and write what it says.
def _user_controller(results, tmp_path):
    """The user-written load law tracks the smooth spiral, every cable taut. Bound 1.5 x the
    measured maximum load error over 3 s (1.35 mm on an AMD EPYC, scripts/closed_loop_bounds.py)."""
    mine, paper = results
    assert mine.status == "ok" and paper.status == "ok"
    assert mine.metrics["load_error"]["all"]["max"] < 2.1e-3
    assert mine.metrics["slack"]["total_time"] == 0.0
    assert (tmp_path / "user_controller_load.png").is_file()


CHECKS = {"user_controller.py": _user_controller}


@pytest.mark.slow
@pytest.mark.parametrize("path", PY, ids=[p.name for p in PY])
def test_python_example_runs(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    mod = runpy.run_path(str(path))
    assert callable(mod.get("main")), f"{path.name}: defines no main(duration=...)"
    results = mod["main"](duration=3.0)
    flat = results if isinstance(results, (tuple, list)) else [results]
    assert all(getattr(r, "status", None) == "ok" for r in flat), [getattr(r, "status", None) for r in flat]
    if path.name in CHECKS:
        CHECKS[path.name](results, tmp_path)


@pytest.mark.parametrize("path", SWEEPS, ids=[p.name for p in SWEEPS])
def test_sweep_spec_parses_and_validates(path):
    """The spec as written: its trials, grid and random draws validate, and the first trial of
    every grid point builds."""
    from slung.sweep import load_spec, trial

    spec = load_spec(tomllib.loads(path.read_text()))
    assert spec.n_trials > 0
    data = tomllib.loads(path.read_text())
    points = int(np.prod([len(v) for v in data.get("grid", {}).values()]))
    assert spec.n_trials == points * data["trials"]
    for p in range(points):
        slung.build(trial(spec, p * data["trials"]).scenario)


#: Sweep specs whose grid holds configurations that fail by design (the printed gains in the real
#: world), so that their table shows where the stack stops.
SHOWS_FAILURES = {"robustness.toml", "robustness_paper.toml"}


def _programs(data) -> int:
    """How many compiled programs the spec ``data`` runs: those of the first trial of each grid point."""
    from slung.sweep import load_spec, program_groups, trial

    spec = load_spec(data)
    return len(program_groups([trial(spec, k).scenario for k in range(0, spec.n_trials, data["trials"])]))


def _short(data):
    data = {**data, "trials": 2, "tile": 2, "part_size": 4}
    data["set"] = {**data.get("set", {}), "sim.duration": 1.0, "sim.settle_time": 0.5}
    return data


def _reduced(path):
    """The spec at test size: 2 trials per grid point, 1 s of flight, tiles of 2, and of each grid
    axis its first value and the last of each set of values that share their programs (holding the
    other axes at their first value): still air and the strongest wind. Values that differ only in
    data (a non-zero wind's speed) run the same programs, so every program of the spec, every kind
    of row, is still run and compiled; the rows only get fewer."""
    from slung.sweep import load_spec, program_groups, trial

    data = _short(tomllib.loads(path.read_text()))
    grid = data.get("grid", {})
    kept = {}
    for key, values in grid.items():
        one = {k: [v[0]] for k, v in grid.items()}
        scs = []
        for v in values:
            spec = load_spec({**data, "trials": 1, "grid": {**one, key: [v]}})
            scs.append(trial(spec, 0).scenario)
        last = {idx[-1] for idx in program_groups(scs)}
        kept[key] = [v for i, v in enumerate(values) if i == 0 or i in last]
    return {**data, "grid": kept}


#: The reduced robustness sweep is run once and read by two tests, which therefore run in one
#: process under ``--dist loadgroup`` (tests/conftest.py). The paper's robustness spec runs in the
#: same process: two of its four programs (the paper's law with its own split, both gain sets) are
#: the robustness spec's, found compiled there.
SHARED_RUN = pytest.mark.xdist_group("robustness-sweep")
SHARES_PROGRAMS = {"robustness.toml", "robustness_paper.toml"}


@pytest.fixture(scope="module")
def reduced_run(tmp_path_factory):
    """``reduced_run(path)``: (the reduced spec, its table, its output folder), the sweep run once
    per process and module, and shared by every test that asks for the same spec."""
    runs = {}

    def run(path):
        if path.name not in runs:
            data = _reduced(path)
            out = tmp_path_factory.mktemp(path.stem) / "out"
            runs[path.name] = (data, slung.sweep(data, out), out)
        return runs[path.name]

    return run


@pytest.mark.slow
@pytest.mark.parametrize("path", [pytest.param(p, marks=SHARED_RUN) if p.name in SHARES_PROGRAMS else p
                                  for p in SWEEPS], ids=[p.name for p in SWEEPS])
def test_sweep_spec_runs_at_reduced_size(path, reduced_run):
    """The spec at reduced size (``_reduced``: 2 trials per grid point over 1 s, every program of
    the spec): every trial has a status and the success metric the spec names, and every trial of
    the reduced study flies (status ok)."""
    data, table, _ = reduced_run(path)
    points = int(np.prod([len(v) for v in data.get("grid", {}).values()]))
    assert len(table) == 2 * points
    assert _programs(data) == _programs(_short(tomllib.loads(path.read_text())))  # every program of the spec
    if path.name in SHOWS_FAILURES:  # rows of printed gains, which fail by design in that world
        assert set(table["status"]) <= set(slung.STATUS), table["status"].value_counts().to_dict()
    else:
        assert set(table["status"]) == {"ok"}, table["status"].value_counts().to_dict()
    metric = data["success"]["metric"]
    assert metric in table.columns, list(table.columns)
    flew = (table["status"] == "ok").to_numpy()
    assert flew.any() and np.all(np.isfinite(table[metric].to_numpy(float)[flew]))  # a failed trial may read inf


def test_scenario_examples_fly():
    """Each scenario file in examples/ (none today) loads and flies 0.5 s."""
    for path in SCENARIOS:
        r = slung.simulate(slung.load_scenario(path).updated(**{"sim.duration": 0.5}))
        assert r.status == "ok", (path.name, r.status)


@pytest.mark.slow
@SHARED_RUN
def test_robustness_table_reads_a_sweep(reduced_run, capsys):
    """examples/robustness_table.py prints a Markdown table from the reduced robustness sweep (the
    run test_sweep_spec_runs_at_reduced_size checks, made once)."""
    import sys

    spec = next(p for p in SWEEPS if p.name == "robustness.toml")
    data, _, out = reduced_run(spec)
    capsys.readouterr()  # what the sweep printed, if this test ran it
    argv = sys.argv
    try:
        sys.argv = ["robustness_table.py", str(out)]
        runpy.run_path(str(spec.parent / "robustness_table.py"), run_name="__main__")
    finally:
        sys.argv = argv
    text = capsys.readouterr().out
    assert "|" in text and "---" in text, text[:500]
    rows = [line for line in text.splitlines() if line.startswith("| ") and not line.startswith("| controller")]
    assert len(rows) == int(np.prod([len(v) for v in data["grid"].values()])), text[:500]  # a row per point

"""Sweep specs validated before anything is written, and a resume that checks what it takes.

Every reproducer here used to pass validation and then fail (a MemoryError after writing
sweep.json, an OverflowError traceback, a 0 % success rate on a metric that does not exist, a
scheduler that fails after the marker is written), or, on --resume, to take a damaged or foreign
part file as done.
"""

import json
import shutil

import pandas as pd
import pytest
import tomli_w
from click.testing import CliRunner

import slung
from slung._config import ConfigError
from slung.cli import main
from slung.sweep import load_spec
from slung.sweep import _storage
from slung.sweep._spec import MAX_POINTS, MAX_TRIALS, metric_names


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_error_line(r, field: str) -> str:
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {field}"), r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    return lines[0]


BASE = {"base": "paper-smooth", "set": {"sim.duration": 0.05, "sim.settle_time": 0.02}}


def _write(tmp_path, spec: dict | bytes, name="spec.toml"):
    p = tmp_path / name
    p.write_bytes(spec if isinstance(spec, bytes) else tomli_w.dumps(spec).encode())
    return p


BAD_SPECS = [
    ({**BASE, "trials": 10**15}, "trials:"),  # a MemoryError after writing sweep.json
    ({**BASE, "grid": {"load.mass": [0.1 + 1e-4 * i for i in range(2000)],
                       "sim.settle_time": [0.01 + 1e-5 * i for i in range(2000)]}}, "grid:"),  # 4e6 points
    ({**BASE, "random": {"load.mass": {"dist": "lognormal", "mean": 1.0, "std": 1e300}}}, "random.load.mass.std:"),
    ({**BASE, "random": {"load.mass": {"dist": "uniform", "low": -1.7e308, "high": 1.7e308}}},
     "random.load.mass.high:"),
    ({**BASE, "success": {"metric": "nonexistent.metric"}}, "success.metric:"),  # reported 0 % success
    (b'base = "paper-smooth"\n# caf\xe9 au lait\n', "spec:"),  # not UTF-8: a traceback
]


@pytest.mark.parametrize("spec, field", BAD_SPECS, ids=["trials", "grid", "lognormal", "uniform", "metric", "latin1"])
def test_bad_spec_is_one_line_and_writes_nothing(spec, field, tmp_path):
    path = _write(tmp_path, spec)
    r = invoke("sweep", path, "--out", tmp_path / "sw", "--quiet")
    line = one_error_line(r, field)
    assert not (tmp_path / "sw").exists()
    if field in ("trials:", "grid:"):
        assert "core-" in line and "trial table" in line  # the estimate of time and size


def test_bounds_are_stated_and_the_largest_allowed_passes():
    assert MAX_POINTS <= MAX_TRIALS
    s = load_spec({**BASE, "trials": MAX_TRIALS})
    assert s.n_trials == MAX_TRIALS and s.estimate()["trials"] == MAX_TRIALS
    with pytest.raises(ConfigError, match="^trials: "):
        load_spec({**BASE, "trials": MAX_TRIALS + 1})
    with pytest.raises(ConfigError, match=r"^random\.load\.mass\.low: must be a finite number"):
        load_spec({**BASE, "random": {"load.mass": {"dist": "uniform", "low": 10**400, "high": 1.0}}})


def test_success_metric_is_checked_against_the_trials_own_metrics():
    sc = slung.scenarios.get("paper-smooth")
    names = metric_names(sc, certify=False)
    assert {"load_error.all.max", "tension.min", "thrust.peak", "slack.per_cable_time[2]", "t_fail"} <= names
    assert "slack.per_cable_time[3]" not in names
    for ok in ("load_error.steady.rms", "uav_error_per_agent_rms[0]"):
        assert load_spec({**BASE, "success": {"metric": ok}}).success_metric == ok
    # a metric of a world effect exists when the base (or a grid point) switches it on
    with pytest.raises(ConfigError, match="^success.metric: 'world.wind.peak_speed' is not a metric"):
        load_spec({**BASE, "success": {"metric": "world.wind.peak_speed"}})
    load_spec({**BASE, "grid": {"wind.mean": [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]},
               "success": {"metric": "world.wind.peak_speed"}})
    # certificates add their columns
    load_spec({**BASE, "certify": True, "success": {"metric": "cert.load_bound"}})


def test_unusable_scheduler_fails_before_the_marker_is_written(tmp_path):
    pytest.importorskip("distributed")
    path = _write(tmp_path, BASE)
    out = tmp_path / "sw"
    r = invoke("sweep", path, "--out", out, "--scheduler", "garbage", "--quiet")
    one_error_line(r, "--scheduler:")
    assert not out.exists()  # so the next run to that directory is not refused
    r = invoke("sweep", path, "--out", out, "--scheduler", "tcp://127.0.0.1:9", "--quiet")
    one_error_line(r, "--scheduler:")
    assert not out.exists()


# ---------------------------------------------------------------------- resume
SMALL = {**BASE, "trials": 2, "seed": 3, "part_size": 2, "tile": 1, "grid": {"load.mass": [0.2, 0.25]}}


@pytest.fixture(scope="module")
def done_sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("resume")
    out = root / "sw"
    table = slung.sweep(SMALL, out)
    other = root / "other"
    slung.sweep({**SMALL, "seed": 4}, other)
    return out, table, other


def _fresh(done_sweep, tmp_path):
    out, table, other = done_sweep
    work = tmp_path / "sw"
    shutil.copytree(out, work)
    return work, table, other


def test_marker_records_each_part_range_and_digest(done_sweep):
    out, table, _ = done_sweep
    marker = json.loads((out / "sweep.json").read_text())
    assert marker["parts"] == {
        "0": {"trials": [0, 2], "sha256": _storage._sha256(out / "trials" / "part-00000.parquet")},
        "1": {"trials": [2, 4], "sha256": _storage._sha256(out / "trials" / "part-00001.parquet")},
    }
    assert list(table["trial"]) == [0, 1, 2, 3]


@pytest.mark.parametrize("damage", ["truncated", "empty", "other-spec", "copied"])
def test_resume_recomputes_a_part_that_does_not_match_its_record(damage, done_sweep, tmp_path, capsys):
    """A truncated or 0-byte part gave a pyarrow traceback; a part from another spec was taken
    silently (2 of 12 rows differed); a copied part gave duplicate trial numbers. Each is now
    recomputed (stated on stderr) and the table is the uninterrupted one."""
    work, table, other = _fresh(done_sweep, tmp_path)
    part1 = work / "trials" / "part-00001.parquet"
    if damage == "truncated":
        part1.write_bytes(part1.read_bytes()[:100])
    elif damage == "empty":
        part1.write_bytes(b"")
    elif damage == "other-spec":
        shutil.copy(other / "trials" / "part-00001.parquet", part1)
    else:
        shutil.copy(work / "trials" / "part-00000.parquet", part1)
    resumed = slung.sweep(SMALL, work, resume=True)
    assert "1 part file(s) do not match the sweep's record" in capsys.readouterr().err
    pd.testing.assert_frame_equal(resumed, table, check_exact=True)
    assert list(resumed["trial"]) == [0, 1, 2, 3]
    summary = json.loads((work / "summary.json").read_text())
    assert summary["trials"] == 4
    # and the record is whole again: a second resume takes every part as it is
    slung.sweep(SMALL, work, resume=True)
    assert "do not match" not in capsys.readouterr().err


def test_resume_of_a_part_without_a_record_recomputes_it(done_sweep, tmp_path, capsys):
    """A kill between a part's rename and its record leaves a whole part with no record: it is
    recomputed, never trusted."""
    work, table, _ = _fresh(done_sweep, tmp_path)
    marker = json.loads((work / "sweep.json").read_text())
    del marker["parts"]["0"]
    (work / "sweep.json").write_text(json.dumps(marker))
    resumed = slung.sweep(SMALL, work, resume=True)
    assert "1 part file(s)" in capsys.readouterr().err
    pd.testing.assert_frame_equal(resumed, table, check_exact=True)


def test_a_stray_file_beside_the_parts_is_not_read(done_sweep, tmp_path):
    work, table, _ = _fresh(done_sweep, tmp_path)
    shutil.copy(work / "trials" / "part-00000.parquet", work / "trials" / "part-00000 copy.parquet")
    resumed = slung.sweep(SMALL, work, resume=True)
    pd.testing.assert_frame_equal(resumed, table, check_exact=True)


@pytest.mark.slow
def test_a_workers_compiled_programs_are_bounded(monkeypatch):
    """A long-lived process keeps at most _RUNNER_CACHE sweep programs, the least recently used
    dropped first (each holds machine code and hundreds of memory mappings)."""
    from slung.sweep import _execute as E

    monkeypatch.setattr(E, "_PROGRAMS", type(E._PROGRAMS)())
    monkeypatch.setattr(E, "_RUNNER_CACHE", 2)
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.1})
    key = E.program_key(sc)
    a = E._runner(key + "a", sc)
    b = E._runner(key + "b", sc)
    assert E._runner(key + "a", sc) is a  # a is now the most recent
    E._runner(key + "c", sc)
    assert list(E._PROGRAMS) == [key + "a", key + "c"]
    assert E._runner(key + "b", sc) is not b  # dropped, built again

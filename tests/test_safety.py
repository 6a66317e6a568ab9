"""Output safety, clean errors and strict configurations at the CLI/config boundary.

Every reproducer of a bad outcome has a test here: a scenario name that reaches outside
runs/, output replaced without --force, tracebacks instead of one-line errors, runs too big to
write, physically impossible starts, and a fuzzer over mutated configs whose every outcome must
be exit 0 (complete, finite output), exit 3 (finite rows) or exit 2 (one error line, nothing
written). Runs are 0.05 s of a 2-UAV ring, so the step compiles once per session.
"""

import json
import os
import random
import resource
import signal
import subprocess
import sys
import time
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import tomli_w
from click.testing import CliRunner

import slung
from slung import _output
from slung.cli import check_budget, main, output_bytes, output_columns

BASE = slung.scenarios.get("paper").to_toml()
SHORT = ["--duration", "0.05", "--no-plots"]
RING = ["run", "ring", "--n", "2", *SHORT]


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_error_line(r, field: str) -> str:
    """The output is exactly one ``error:`` line that names ``field``, and there was no traceback."""
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    assert field in lines[0], r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    return lines[0]


def listing(root: Path) -> set:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


# --------------------------------------------------------------------------- 1. names are labels

BAD_NAMES = ["..", ".", "", "../../x", "/tmp/abs", "a/b", ".hidden", "x" * 65, "sp ace", "a\\b", "-\n"]


@pytest.mark.parametrize("name", BAD_NAMES)
def test_name_that_is_a_path_is_refused_and_nothing_is_touched(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs" / "keep").mkdir(parents=True)
    (tmp_path / "runs" / "keep" / "precious.txt").write_text("x")
    cfg = tmp_path / "d.toml"
    cfg.write_text(BASE.replace('name = "paper"', f"name = {json.dumps(name)}"))
    before = listing(tmp_path)
    for args in (["run", cfg, *SHORT], ["run", cfg, *SHORT, "--force"], ["certify", cfg], ["tune", cfg]):
        one_error_line(invoke(*args), "name")
    assert listing(tmp_path) == before


def test_name_set_on_the_command_line_and_in_a_written_config(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    one_error_line(invoke(*RING, "--set", 'name="../../x"'), "name")
    # a config.toml that a run wrote, edited to point elsewhere, is checked the same way
    r = invoke(*RING)
    assert r.exit_code == 0, r.output
    written = tmp_path / "runs" / "ring" / "config.toml"
    evil = tmp_path / "evil.toml"
    evil.write_text(written.read_text().replace('name = "ring"', 'name = ".."'))
    one_error_line(invoke("run", evil, *SHORT, "--force"), "name")
    assert written.is_file()
    assert set(os.listdir(tmp_path)) == {"runs", "evil.toml"}
    with pytest.raises(slung.ConfigError, match="^name: "):
        slung.scenarios.get("ring", n=2).updated(name="../x")
    assert slung.scenarios.get("ring", n=2).updated(name="ok_name-1.v2").name == "ok_name-1.v2"


def test_out_that_holds_the_current_directory_is_never_replaced(tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    (work / "mine.txt").write_text("x")
    monkeypatch.chdir(work)
    for out in (".", "..", str(tmp_path)):
        one_error_line(invoke(*RING, "--out", out, "--force"), "--out")
    assert (work / "mine.txt").read_text() == "x"


def test_force_replaces_only_slung_output(tmp_path):
    other = tmp_path / "documents"
    other.mkdir()
    (other / "thesis.tex").write_text("x")
    one_error_line(invoke(*RING, "--out", other, "--force"), "not a slung output")
    assert (other / "thesis.tex").read_text() == "x"


# --------------------------------------------------------------------------- 2. commit, force, leftovers

def test_second_run_to_one_out_fails_and_force_replaces(tmp_path):
    out = tmp_path / "o"
    r = invoke(*RING, "--out", out)
    assert r.exit_code == 0, r.output
    marker = json.loads((out / _output.OUTPUT_MARKER).read_text())
    assert marker["written_by"] == "slung" and marker["command"] == "run"
    first = (out / "metrics.json").read_text()
    one_error_line(invoke(*RING, "--out", out), "--force")
    assert (out / "metrics.json").read_text() == first
    (out / "extra.txt").write_text("old")
    r = invoke(*RING, "--out", out, "--force")
    assert r.exit_code == 0, r.output
    assert not (out / "extra.txt").exists() and (out / "trajectory.parquet").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]  # nothing aside, nothing staged


def test_directory_that_appears_during_the_work_is_kept_and_the_result_too(tmp_path):
    out = tmp_path / "o"
    staged = _output.prepare(out)
    (staged.path / "result.txt").write_text("new")
    out.mkdir()  # another run finished first
    (out / "theirs.txt").write_text("theirs")
    with pytest.raises(slung.ConfigError, match="^--out: .*appeared.*kept in") as err:
        staged.commit("test")
    kept = Path(str(err.value).rsplit("kept in ", 1)[1])
    assert (out / "theirs.txt").read_text() == "theirs"
    assert (kept / "result.txt").read_text() == "new" and kept.parent == tmp_path
    assert not (kept / _output.PARTIAL_MARKER).exists()
    # files: an exclusive link, never an overwrite
    target = tmp_path / "c.json"
    staged = _output.prepare(target, kind="files", names=("c.json", "c.png"), field="--json")
    (staged.path / "c.json").write_text("new")
    target.write_text("theirs")
    with pytest.raises(slung.ConfigError, match="^--json: .*appeared"):
        staged.commit()
    assert target.read_text() == "theirs" and not (tmp_path / "c.png").exists()


def test_empty_directory_is_used_and_abort_leaves_nothing(tmp_path):
    out = tmp_path / "a" / "b" / "o"
    staged = _output.prepare(out)
    assert staged.path.name.startswith(_output.TMP_PREFIX) and (staged.path / _output.PARTIAL_MARKER).is_file()
    staged.abort()
    assert list(tmp_path.iterdir()) == []  # the parents it made are gone too
    empty = tmp_path / "e"
    empty.mkdir()
    staged = _output.prepare(empty)
    (staged.path / "x").write_text("1")
    assert staged.commit() == empty and (empty / "x").read_text() == "1"


_KILL_SCRIPT = r"""
import os, signal, sys
from slung import _output
for target, stage in zip(sys.argv[1::2], sys.argv[2::2]):
    st = _output.prepare(target, force=True)
    (st.path / "new.txt").write_text("new")
    if stage == "aside":
        st._aside(st.target)  # the first half of a --force replace
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_kill_9_in_the_middle_of_a_replace_is_recovered(tmp_path):
    stages = ("staged", "aside")
    for stage in stages:
        out = tmp_path / stage / "o"
        out.mkdir(parents=True)
        (out / _output.OUTPUT_MARKER).write_text("{}")
        (out / "old.txt").write_text("old")
    args = [x for st in stages for x in (str(tmp_path / st / "o"), st)]
    p = subprocess.run([sys.executable, "-c", _KILL_SCRIPT, *args], capture_output=True)
    assert p.returncode == -signal.SIGKILL, p.stderr
    for stage in stages:
        root = tmp_path / stage
        out = root / "o"
        left = sorted(q.name for q in root.iterdir() if q.name.startswith(".slung-"))
        assert left and all(n.startswith((_output.TMP_PREFIX, _output.OLD_PREFIX)) for n in left)
        assert _output.is_slung_output(out) == (stage == "staged")
        staged = _output.prepare(out, force=True)  # the next command to the same place
        assert any("interrupted" in note for note in staged.notes), staged.notes
        assert (out / "old.txt").read_text() == "old"  # an interrupted replace puts the old output back
        staged.abort()
        assert sorted(q.name for q in root.iterdir()) == ["o"]


@pytest.mark.slow
def test_kill_9_during_a_real_run_leaves_a_marked_temp_that_the_next_run_cleans(tmp_path):
    env = dict(os.environ, SLUNG_QUIET="1")
    p = subprocess.Popen([sys.executable, "-m", "slung.cli", "run", "ring", "--n", "2", "--duration", "5",
                          "--out", str(tmp_path / "o")], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while not any(tmp_path.glob(".slung-tmp.o.*")) and time.time() - t0 < 120:
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    (tmp,) = tmp_path.glob(".slung-tmp.o.*")
    info = json.loads((tmp / _output.PARTIAL_MARKER).read_text())
    assert info["pid"] == p.pid and info["target"] == str(tmp_path / "o")
    assert not (tmp_path / "o").exists()
    r = invoke(*RING, "--out", tmp_path / "o")
    assert r.exit_code == 0, r.output
    assert "note: removed" in r.output and str(p.pid) in r.output
    assert sorted(q.name for q in tmp_path.iterdir()) == ["o"]


# --------------------------------------------------------------------------- 4. one-line errors

def test_unreadable_config_files(tmp_path):
    cases = {
        "utf16.toml": BASE.encode("utf-16"),
        "latin1.toml": BASE.replace('description = "', 'description = "\u00e9').encode("latin-1"),
        "deep.toml": ("x = " + "[" * 5000 + "]" * 5000 + "\n").encode(),
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        one_error_line(invoke("run", tmp_path / name, "--out", tmp_path / "o"), "scenario file")
    (tmp_path / "x.toml").mkdir()
    assert "is a directory" in one_error_line(invoke("run", tmp_path / "x.toml"), "scenario file")
    one_error_line(invoke("run", "/proc/self/mem", "--out", tmp_path / "o"), "scenario file")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("args,field", [
    (["--dt", "1e-300"], "sim.control_dt"),
    (["--dt", "nan"], "--dt"),
    (["--set", "sim.duration.x=1"], "sim.duration.x"),
    (["--set", "name.x=1"], "name.x"),
    (["--set", "team.mass.0=1"], "team.mass"),
    (["--set", "=1"], "--set"),
    (["--set", "nosuch=1"], "nosuch: unknown key"),
    (["--set", "sim.substeps=100000000"], "sim.substeps"),
    (["--set", "sim.substeps=true"], "sim.substeps"),
    (["--set", "sim.log_every=0"], "sim.log_every"),
    (["--n", "abc"], "--n"),
    (["--bogus"], "--bogus"),
    (["--out", "/proc/x"], "--out"),
])
def test_bad_options_one_line(args, field, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    one_error_line(invoke("run", "paper", "--duration", "0.2", *args), field)
    assert list(tmp_path.iterdir()) == []


def test_click_usage_errors_are_one_line():
    one_error_line(invoke("certify", "--method", "foo"), "--method")
    one_error_line(invoke("tune", "--max-evals", "0"), "--max-evals")
    one_error_line(invoke("nosuchcommand"), "command")
    one_error_line(invoke("certify", "--bounds"), "--bounds: requires an argument")
    one_error_line(invoke("run", "a", "b"), "unexpected extra argument")
    r = invoke()
    assert r.exit_code == 0 and r.output.startswith("Usage:")  # plain `slung` shows the help


def test_api_errors_name_the_field():
    sc = slung.scenarios.get("ring", n=2)
    for path in ("sim.duration.x", "name.x", "team.mass.0"):
        with pytest.raises(slung.ConfigError, match=rf"^{path}: "):
            sc.updated(**{path: 1})
    for n in (2.5, "3", True):
        with pytest.raises(slung.ConfigError, match="^team.n: must be an integer"):
            slung.scenarios.get("ring", n=n)
    assert slung.scenarios.get("ring", n=np.int64(2)).team.n == 2


def test_messages_are_mended():
    def msg(**changes):
        with pytest.raises(slung.ConfigError) as err:
            slung.scenarios.get("paper").updated(**changes)
        return str(err.value)

    assert msg(**{"team.mass": [0.5, float("nan"), 0.5]}) == "team.mass: must be finite (got NaN or inf)"
    m = msg(**{"gains.uav.kp": [40.0, "a", 60.0]})
    assert m.startswith("gains.uav.kp: ") and "list[" not in m and "function" not in m
    assert msg(**{"team.position": [[0, 0, 1], [0, 0, "x"], [1, 1, 1]]}).startswith("team.position[1][2]: ")
    # gains: shared or per agent, each value finite and non-negative, named by its field
    assert msg(**{"gains.uav.kd": [[1.0, 2.0, 3.0], [1.0, -2.0, 3.0], [1.0, 2.0, 3.0]]}) == \
        "gains.uav.kd: gains must be non-negative"
    assert msg(**{"gains.load.ki": [1.0, float("inf"), 1.0]}) == "gains.load.ki: must be finite (got NaN or inf)"
    assert msg(**{"gains.attitude.beta": [[0.1, 0.1, 0.1]] * 2 + [[0.1, float("nan"), 0.1]]}) in (
        "gains.attitude.beta: must be finite (got NaN or inf)", "gains.attitude.beta: must be finite")
    assert msg(**{"gains.geometric.k_q": -1.0}) == "gains.geometric.k_q: gains must be non-negative"


def test_output_locations_checked_before_simulating(tmp_path):
    (tmp_path / "afile").write_text("x")
    one_error_line(invoke(*RING, "--out", tmp_path / "afile" / "sub"), "--out")
    one_error_line(invoke(*RING, "--out", tmp_path / "afile"), "not a directory")
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    for name in ("link", "dangling"):
        one_error_line(invoke(*RING, "--out", tmp_path / name, "--force"), "symbolic link")
    one_error_line(invoke("certify", "paper", "--json", "/proc/x/c.json"), "--json")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "dangling", "link", "real"]
    assert list((tmp_path / "real").iterdir()) == []


def test_location_that_refuses_writes(tmp_path):
    """A directory without write permission; as root (who may write anywhere) sysfs's top level,
    where mkdir fails for everyone."""
    if os.geteuid() == 0:
        if not Path("/sys").is_dir():
            pytest.skip("not on this host: no /sys to stand for a read-only location")
        target = Path("/sys") / f"slung-test-{os.getpid()}"
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        target = ro / "o"
    try:
        line = one_error_line(invoke(*RING, "--out", target), "--out")
    finally:
        if os.geteuid() != 0:
            (tmp_path / "ro").chmod(0o755)
    assert "cannot write" in line or "cannot create" in line, line
    assert not target.exists()


def test_full_disk_keeps_old_output_and_prints_one_line(tmp_path):
    """A file-size limit (RLIMIT_FSIZE with SIGXFSZ ignored) makes writes fail with an OSError, as a
    full disk does (ENOSPC and EFBIG take the same path). The limit is lowered in this process only
    for the command and then restored."""
    out = tmp_path / "o"
    out.mkdir()
    (out / _output.OUTPUT_MARKER).write_text("{}")
    (out / "old.txt").write_text("old")
    invoke(*RING, "--out", tmp_path / "warm")  # compile first: nothing large is written while limited
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    old_handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (8000, hard))
    try:
        r = invoke(*RING, "--force", "--out", out)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, old_handler)
    errors = [x for x in r.output.splitlines() if not x.startswith("slung: ")]
    assert r.exit_code == 2 and len(errors) == 1, r.output
    assert errors[0].startswith("error: --out: writing the output failed"), r.output
    assert (out / "old.txt").read_text() == "old"
    assert sorted(q.name for q in tmp_path.iterdir()) == ["o", "warm"]


def test_no_numpy_warnings(tmp_path):
    """With every warning shown and recorded: inputs with huge numbers and a run that diverges at
    once raise no numpy warning, and print only their result."""
    cfg = tmp_path / "huge.toml"
    cfg.write_text(BASE.replace("position = [0.0, 0.0, 0.0]", "position = [1e308, -1e308, 0.0]", 1))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        one_error_line(invoke("run", cfg), "team.cable_length")
        one_error_line(invoke("run", "paper", "--set", "team.quaternion=[[1e200,0,0,0],[1,0,0,0],[1,0,0,0]]"),
                       "team.quaternion")
        r = invoke(*RING, "--out", tmp_path / "o", "--set", "sim.divergence_bound=1e-3")
    assert r.exit_code == 3 and "Warning" not in r.output, r.output
    assert [str(w.message) for w in caught] == []


# --------------------------------------------------------------------------- 5. budget

def test_output_budget_and_step_bounds(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("SLUNG_MAX_OUTPUT", raising=False)
    line = one_error_line(invoke("run", "paper", "--duration", "10000"), "sim.duration")
    assert "sim.log_every" in line and "8 GB" in line
    sc = slung.scenarios.get("paper").updated(**{"sim.duration": 10000.0})
    assert output_bytes(sc) == 10_000_000 * output_columns(3) * 8
    assert check_budget(sc, "9GB") == output_bytes(sc)
    assert check_budget(sc.updated(**{"sim.log_every": 10}), None) == output_bytes(sc) // 10
    paper = slung.scenarios.get("paper")  # 20 s: 20,000 rows x 101 columns x 8 B = 16.16 MB
    monkeypatch.setenv("SLUNG_MAX_OUTPUT", "100MB")
    assert check_budget(paper, None) == 16_160_000
    monkeypatch.setenv("SLUNG_MAX_OUTPUT", "1MB")
    with pytest.raises(slung.ConfigError, match="SLUNG_MAX_OUTPUT"):
        check_budget(paper, None)
    one_error_line(invoke("run", "paper", "--duration", "5"), "SLUNG_MAX_OUTPUT")
    one_error_line(invoke("run", "paper", "--max-output", "lots"), "--max-output")
    assert list(tmp_path.iterdir()) == []


def test_output_size_estimate_counts_the_columns_written(tmp_path):
    r = invoke(*RING, "--out", tmp_path / "o")
    assert r.exit_code == 0, r.output
    assert pq.read_schema(tmp_path / "o" / "trajectory.parquet").names.__len__() == output_columns(2)


# --------------------------------------------------------------------------- 6. physics and types

def _err(**changes) -> str:
    with pytest.raises(slung.ConfigError) as err:
        slung.scenarios.get("paper").updated(**changes)
    return str(err.value)


def test_overstretched_cable_is_refused_with_the_amount():
    m = _err(**{"load.position": [-1.0, 0.0, 0.0]})
    # UAV 3 is at L (sin 30 deg, 0, cos 30 deg): |x_L - x_3| = sqrt(1.5^2 + 0.75) = sqrt(3)
    assert m.startswith("team.cable_length[2]: cable 3 starts ") and f"{np.sqrt(3) - 1:.3g} m" in m
    m = _err(**{"team.cable_length": [0.5, 0.5, 0.5]})
    assert "0.5 m longer" in m
    # within the relative tolerance is accepted (the printed positions are computed in floats)
    slung.scenarios.get("paper").updated(**{"team.cable_length": [1.0 - 1e-9] * 3})


def test_impossible_starts():
    x = slung.scenarios.get("paper").team.position
    assert "same point" in _err(**{"team.position": [x[0], x[0], x[2]]})
    assert "below the load" in _err(**{"team.position": [x[0], x[1], [0.5, 0.0, -0.5]]})
    assert "load's position" in _err(**{"load.position": x[2], "team.cable_length": [2.0] * 3})


@pytest.mark.parametrize("field,value", [("load.mass", True), ("load.mass", "1.0"), ("sim.substeps", True),
                                         ("sim.substeps", 2.0), ("team.mass", [0.5, True, 0.5]),
                                         ("gains.load.kp", [9.0, False, 9.0]), ("sim.duration", "5")])
def test_strict_types(field, value):
    assert _err(**{field: value}).startswith(field)


def test_ints_are_numbers_and_round_trip_as_floats(tmp_path):
    sc = slung.scenarios.get("paper").updated(**{"load.mass": 1, "gains.load.kp": [9, 9, 9]})
    assert isinstance(sc.load.mass, float) and sc.load.mass == 1.0 and sc.gains.load.kp == [9.0] * 3
    path = tmp_path / "s.toml"
    path.write_text(sc.to_toml())
    assert slung.load_scenario(path) == sc


# --------------------------------------------------------------------------- fuzzer

_BAD_VALUES = [0, -1, 1e308, -1e308, float("nan"), float("inf"), True, "1.0", 1e-300, 10**30, [], {}, [[1.0]]]


def _leaves(d, prefix=()):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, prefix + (k,))
        else:
            yield prefix + (k,), v


def _set(d, path, value):
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value


def _mutate(rng: random.Random, cfg: dict) -> str:
    leaves = list(_leaves(cfg))
    path, value = rng.choice(leaves)
    kind = rng.choice(["bad", "bad", "scale", "scale", "delete", "extra", "short", "name", "wrap", "diverge"])
    if kind == "diverge":  # valid, and the run stops at once
        cfg["sim"]["divergence_bound"] = rng.choice([1e-3, 0.9])
        return kind
    if kind == "bad":
        _set(cfg, path, rng.choice(_BAD_VALUES))
    elif kind == "scale":  # often still valid: floats only, so the step's shapes do not change
        fl = [(p, v) for p, v in leaves if isinstance(v, float) or (isinstance(v, list) and v and
                                                                   all(isinstance(x, float) for x in v))]
        path, value = rng.choice(fl)
        f = rng.choice([0.5, 0.9, 1.1, 2.0, -1.0])
        _set(cfg, path, [x * f for x in value] if isinstance(value, list) else value * f)
    elif kind == "delete":
        node = cfg
        for k in path[:-1]:
            node = node[k]
        del node[path[-1]]
    elif kind == "extra":
        _set(cfg, path[:-1] + ("surplus",), 1.0)
    elif kind == "short" and isinstance(value, list) and value:
        _set(cfg, path, value[:-1])
    elif kind == "name":
        cfg["name"] = rng.choice(["..", "", "ok-name", "a/b", "/x", "x" * 70, "fine.v1"])
    else:
        _set(cfg, path, [value])
    return f"{kind} {'.'.join(path)}"


def _check_finite_rows(out: Path):
    table = pq.read_table(out / "trajectory.parquet")
    data = np.column_stack([np.asarray(c, float) for c in table.columns]) if table.num_rows else np.zeros((0, 1))
    return bool(np.isfinite(data).all())


@pytest.mark.slow
def test_fuzz_mutated_configs_end_in_a_contract_outcome(tmp_path):
    """Seeded mutations of an exported config. Allowed outcomes: exit 0 with complete,
    finite output; exit 3 with finite rows; exit 2 with one error line and nothing written."""
    rng = random.Random(20261213)
    base = tomllib.loads(slung.scenarios.get("ring", n=2).to_toml())
    outcomes = {}
    for case in range(36):
        cfg = json.loads(json.dumps(base))  # deep copy
        what = "; ".join(_mutate(rng, cfg) for _ in range(rng.choice([1, 1, 2])))
        work = tmp_path / f"c{case}"
        work.mkdir()
        path = work / "s.toml"
        path.write_text(tomli_w.dumps(cfg))
        out = work / "out"
        r = invoke("run", path, "--out", out, *SHORT)
        outcomes[r.exit_code] = outcomes.get(r.exit_code, 0) + 1
        assert r.exception is None or isinstance(r.exception, SystemExit), (what, r.exception)
        assert "Traceback" not in r.output and "Warning" not in r.output, (what, r.output)
        if r.exit_code == 2:
            one_error_line(r, ":")
            assert sorted(p.name for p in work.iterdir()) == ["s.toml"], what
        elif r.exit_code in (0, 3):
            for name in ("trajectory.parquet", "metrics.json", "config.toml", _output.OUTPUT_MARKER):
                assert (out / name).is_file(), (what, name)
            m = json.loads((out / "metrics.json").read_text())
            assert m["status"] == ("ok" if r.exit_code == 0 else "diverged"), what
            if r.exit_code == 0:
                assert _check_finite_rows(out), what
                assert 1 <= pq.read_metadata(out / "trajectory.parquet").num_rows <= 50, what
            else:
                assert _check_finite_rows(out), f"{what}: a diverged run wrote non-finite rows"
            assert sorted(p.name for p in work.iterdir()) == ["out", "s.toml"], what
        else:
            pytest.fail(f"{what}: exit {r.exit_code}: {r.output}")
    # the fuzzer reaches every outcome
    assert outcomes.get(2, 0) >= 10 and outcomes.get(0, 0) >= 2 and outcomes.get(3, 0) >= 1, outcomes

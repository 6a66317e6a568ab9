"""Configuration validation, the command line and the files a run writes."""

import json
import os
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

import slung
from slung.cli import main

BASE = slung.scenarios.get("paper").to_toml()

BAD = {
    "unknown key": (BASE.replace("[load]\n", '[load]\ncolour = "red"\n'), "load.colour"),
    "wrong type": (BASE.replace("mass = 0.225", 'mass = "heavy"'), "load.mass"),
    "negative mass": (BASE.replace("mass = [0.5, 0.5, 0.5]", "mass = [0.5, -0.5, 0.5]"), "team.mass"),
    "zero load mass": (BASE.replace("mass = 0.225", "mass = 0.0"), "load.mass"),
    "zero length": (BASE.replace("cable_length = [1.0, 1.0, 1.0]", "cable_length = [1.0, 0.0, 1.0]"),
                    "team.cable_length"),
    "negative inertia": (BASE.replace("[0.0232, 0.0232, 0.04],\n]", "[0.0232, -0.0232, 0.04],\n]"), "team.inertia"),
    "non-unit quaternion": (BASE.replace("[team]\n", "[team]\nquaternion = [[1.0,0,0,0],[0.5,0,0,0],[1.0,0,0,0]]\n"),
                            "team.quaternion"),
    "zero quaternion": (BASE.replace("[team]\n", "[team]\nquaternion = [[1.0,0,0,0],[0.0,0,0,0],[1.0,0,0,0]]\n"),
                        "team.quaternion"),
    "list length": (BASE.replace("mass = [0.5, 0.5, 0.5]", "mass = [0.5, 0.5]"), "team.mass"),
    "gain list length": (BASE.replace("kp = [40.0, 40.0, 60.0]", "kp = [[40.0, 40.0, 60.0]]"), "gains.uav.kp"),
    "n < 1": (BASE.replace("n = 3 ", "n = 0 "), "team.n"),
    "NaN": (BASE.replace("mass = 0.225", "mass = nan"), "load.mass"),
    "NaN in a list": (BASE.replace("cable_length = [1.0, 1.0, 1.0]", "cable_length = [1.0, nan, 1.0]"),
                      "team.cable_length"),
    "NaN gain": (BASE.replace("kp = [9.0, 9.0, 9.0]", "kp = [9.0, nan, 9.0]"), "gains.load.kp"),
    "not TOML": (BASE + "\n[[[", "scenario file"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_config_one_line_error_and_no_output(case, tmp_path):
    text, field = BAD[case]
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["run", str(cfg), "--out", str(out)])
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and field in lines[0], r.output
    assert "Traceback" not in r.output
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["bad.toml"]  # no stray temporary directory


def test_missing_file_and_unknown_scenario(tmp_path):
    r = CliRunner().invoke(main, ["run", str(tmp_path / "nope.toml")])
    assert r.exit_code == 2 and "does not exist" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(main, ["run", "nosuch"])
    assert r.exit_code == 2 and "scenario" in r.output
    r = CliRunner().invoke(main, ["run", "ring", "--n", "0"])
    assert r.exit_code == 2 and r.output.startswith("error: --n: ")  # the option the user gave
    r = CliRunner().invoke(main, ["run", "paper", "--n", "5"])
    assert r.exit_code == 2 and "--n" in r.output


def test_real_entry_point_prints_no_traceback(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(BAD["negative mass"][0])
    r = subprocess.run([sys.executable, "-m", "slung.cli", "run", str(cfg)], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip() == "error: team.mass: every entry must be positive"


def test_existing_output_is_not_lost(tmp_path):
    out = tmp_path / "keep"
    out.mkdir()
    (out / "precious.txt").write_text("x")
    r = CliRunner().invoke(main, ["run", "ring", "--n", "2", "--duration", "0.05", "--out", str(out), "--no-plots"])
    assert r.exit_code == 2 and "--out" in r.output
    assert (out / "precious.txt").read_text() == "x"


def test_run_writes_outputs_and_reruns_from_config(tmp_path):
    out = tmp_path / "ring"
    r = CliRunner().invoke(main, ["run", "ring", "--n", "4", "--duration", "0.5", "--out", str(out)])
    assert r.exit_code == 0, r.output
    for name in ("trajectory.parquet", "metrics.json", "config.toml"):
        assert (out / name).is_file()
    assert len(list((out / "figures").glob("*.png"))) == 6
    table = pq.read_table(out / "trajectory.parquet")
    cols = set(table.column_names)
    need = {"t", "load_x", "load_vz", "load_ref_y"}
    for i in range(1, 5):
        need |= {f"uav{i}_{k}" for k in ("x", "y", "z", "vx", "vy", "vz", "ref_x", "ref_y", "ref_z", "qw", "qx",
                                          "qy", "qz", "wx", "wy", "wz", "thrust", "tau_x", "tau_y", "tau_z")}
        need |= {f"cable{i}_tension", f"cable{i}_tension_ref"}
    assert need <= cols
    assert table.num_rows == 500
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok"
    for key in ("load_error", "uav_error", "tension", "slack", "thrust", "tilt_deg", "constraint_drift",
                "wall_time"):
        assert key in m
    # what the timings depend on, in the file only
    env = m["environment"]
    import jax
    import jaxlib

    assert (env["slung"], env["jax"], env["jaxlib"]) == (slung.__version__, jax.__version__, jaxlib.__version__)
    assert env["x64"] is True and env["device"].startswith("cpu") and env["xla_flags"] == os.environ.get("XLA_FLAGS", "")
    assert env["compiler_options"] == slung._jaxsetup.compiler_options() and env["compilation_cache"] is True
    # the written configuration reproduces the run exactly: every column and every metric but the
    # timings, bit for bit (same host; see docs/reproducibility.md)
    again = slung.run(out / "config.toml")
    df = again.to_pandas()
    assert list(df.columns) == table.column_names
    for c in table.column_names:
        np.testing.assert_array_equal(df[c].to_numpy(), table.column(c).to_numpy(), err_msg=c)
    assert "environment" not in again.metrics
    timing = ("wall_time", "compile_time", "real_time_factor", "steps_per_s")
    written = {k: v for k, v in m.items() if k not in timing and k != "environment"}
    rerun = json.loads(json.dumps({k: v for k, v in again.metrics.items() if k not in timing}))
    assert rerun == written


def test_export_config_round_trip():
    for name in ("paper", "paper-smooth"):
        r = CliRunner().invoke(main, ["export-config", name])
        assert r.exit_code == 0
        import tomllib

        assert slung.validate_scenario(tomllib.loads(r.output)) == slung.scenarios.get(name)
    r = CliRunner().invoke(main, ["scenarios"])
    assert all(k in r.output for k in ("paper", "paper-smooth", "ring"))


def test_divergence_returns_status_and_time():
    """An attitude gain far beyond what a 1 kHz zero-order hold can carry: status diverged, time kept."""
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 2.0, "gains.attitude.kd": [300.0] * 3})
    r = slung.simulate(sc)
    assert r.status == "diverged"
    assert 0 < r.t_fail < 2.0
    t = r.t
    assert t.size > 0 and t[-1] < r.t_fail
    df = r.to_pandas()
    assert np.isfinite(df.to_numpy()).all()  # no NaN handed back
    assert r.metrics["status"] == "diverged" and r.metrics["t_fail"] == r.t_fail

"""The rigid-body load's attitude figure (``07_load_attitude.png``): written with the other
figures of a rigid run and only then, its lines the load's Z-Y-X Euler angles of the logged
quaternions (checked against SciPy) and its logged attitude error."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")

from scipy.spatial.transform import Rotation  # noqa: E402

from slung import plotting  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from test_plotting import spiral_log  # noqa: E402


def _rigid_log(rows=500):
    df = spiral_log(3, rows=rows)
    t = df["t"].to_numpy()
    # a tumble through more than a full turn of yaw (unwrapped) with roll and pitch under 90 deg
    eul = np.column_stack([4.0 * t, 0.3 * np.sin(t), 0.5 * np.cos(2 * t)])  # yaw, pitch, roll (rad)
    q = Rotation.from_euler("ZYX", eul).as_quat()  # x, y, z, w
    extra = {"load_qw": q[:, 3], "load_qx": q[:, 0], "load_qy": q[:, 1], "load_qz": q[:, 2],
             "load_att_error": np.degrees(np.abs(0.3 * np.sin(t)))}
    return pd.concat([df, pd.DataFrame(extra)], axis=1), eul


def _line(fig, gid):
    for ax in fig.axes:
        for ln in ax.get_lines():
            if ln.get_gid() == gid:
                return np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)
    raise AssertionError(f"no line {gid}")


def test_attitude_figure_draws_the_rows_euler_angles_and_error():
    df, eul = _rigid_log()
    figs = plotting.figures(df)
    assert list(figs) == list(plotting.FIGURE_FILES) + ["load_attitude"]
    fig = figs["load_attitude"]
    t, yaw = _line(fig, "yaw")
    np.testing.assert_array_equal(t, df["t"].to_numpy())
    np.testing.assert_allclose(yaw, np.degrees(eul[:, 0]), rtol=0, atol=1e-9)  # unwrapped past 180 deg
    np.testing.assert_allclose(_line(fig, "pitch")[1], np.degrees(eul[:, 1]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(_line(fig, "roll")[1], np.degrees(eul[:, 2]), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(_line(fig, "att_error")[1], df["load_att_error"].to_numpy())
    assert fig.axes[0].get_ylabel() == "load attitude (deg)" and fig.axes[1].get_ylabel() == "attitude error (deg)"


def test_euler_zyx_matches_scipy():
    rng = np.random.default_rng(0)
    R = Rotation.random(200, random_state=rng)
    q = R.as_quat()[:, [3, 0, 1, 2]]
    mine = plotting.euler_zyx(q)
    ref = R.as_euler("ZYX")[:, ::-1]  # roll, pitch, yaw
    np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-9)


def test_a_point_mass_log_keeps_its_six_figures(tmp_path):
    paths = plotting.save_figures(spiral_log(3, rows=200), tmp_path)
    assert [p.name for p in paths] == list(plotting.FIGURE_FILES.values())
    assert not (tmp_path / "07_load_attitude.png").exists()


@pytest.mark.slow
def test_slung_run_plank_writes_the_attitude_figure(tmp_path):
    """``slung run plank`` (1 s here) writes ``figures/07_load_attitude.png`` with the other six,
    a real PNG, drawn from the rows of its ``trajectory.parquet``."""
    out = tmp_path / "plank"
    p = subprocess.run([sys.executable, "-m", "slung.cli", "run", "plank", "--set", "sim.duration=1.0",
                        "--out", str(out)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    names = sorted(f.name for f in (out / "figures").iterdir())
    assert names == sorted(list(plotting.FIGURE_FILES.values()) + ["07_load_attitude.png"])
    assert (out / "figures" / "07_load_attitude.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    df = pd.read_parquet(out / "trajectory.parquet")
    fig = plotting.figures(df)["load_attitude"]
    np.testing.assert_array_equal(_line(fig, "att_error")[1], df["load_att_error"].to_numpy())

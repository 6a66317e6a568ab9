"""Figures of a run log: files written, labelled axes, one line per UAV."""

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

from slung import plotting  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PER_UAV = ("uav_positions", "uav_quaternions", "tensions", "control_inputs")


def spiral_log(n: int, rows: int = 2000, t_end: float = 10.0, vectors: bool = True,
               m_L: float = 0.225, g: float = 9.81) -> pd.DataFrame:
    """A synthetic run: the load on the paper's spiral, UAVs 1 m away on a cone above it."""
    t = np.linspace(0.0, t_end, rows)
    w = 2.0 * np.pi / 5.0
    ref = np.column_stack([1 - np.cos(w * t), np.sin(w * t), t / 10])
    load = ref + 0.05 * np.exp(-t)[:, None] * np.array([1.0, -1.0, 0.5])
    cols = {"t": t}
    for k, a in enumerate("xyz"):
        cols[f"load_{a}"] = load[:, k]
        cols[f"load_v{a}"] = np.gradient(load[:, k], t)
        cols[f"load_ref_{a}"] = ref[:, k]
    for i in range(1, n + 1):
        phi = 2.0 * np.pi * (i - 1) / n
        alpha = np.array([np.cos(phi) * 0.5, np.sin(phi) * 0.5, np.sqrt(0.75)])
        if n == 1:
            alpha = np.array([0.0, 0.0, 1.0])
        wobble = 0.1 * np.exp(-2 * t) * np.sin(3 * t + i)
        pos = load + alpha + wobble[:, None]
        des = ref + alpha
        tens_d = m_L * g / (n * alpha[2]) * np.ones_like(t)
        tens = tens_d * (1 + 0.2 * np.exp(-t) * np.sin(5 * t + i))
        half = 0.1 * np.sin(0.5 * t + i) * np.exp(-0.3 * t)
        q = np.column_stack([np.cos(half), np.sin(half) * 0.6, np.sin(half) * 0.8, 0 * t])
        for k, a in enumerate("xyz"):
            cols[f"uav{i}_{a}"] = pos[:, k]
            cols[f"uav{i}_v{a}"] = np.gradient(pos[:, k], t)
            cols[f"uav{i}_ref_{a}"] = des[:, k]
            cols[f"uav{i}_w{a}"] = 0.1 * np.cos(t + k)
            cols[f"uav{i}_tau_{a}"] = 0.01 * np.sin(2 * t + k + i)
        for k, c in enumerate("wxyz"):
            cols[f"uav{i}_q{c}"] = q[:, k]
        cols[f"uav{i}_thrust"] = 0.5 * g + tens
        cols[f"cable{i}_tension"] = tens
        cols[f"cable{i}_tension_ref"] = tens_d
        if vectors:
            for k, a in enumerate("xyz"):
                cols[f"cable{i}_f{a}"] = tens * alpha[k]
                cols[f"cable{i}_fref_{a}"] = tens_d * alpha[k]
    return pd.DataFrame(cols)


def _all_axes(figs):
    return [(key, ax) for key, fig in figs.items() for ax in fig.axes]


def _gid_count(ax, prefix: str) -> int:
    """Lines whose gid is exactly ``prefix<number>`` (actual signals of one agent)."""
    return sum(
        1 for ln in ax.get_lines()
        if (gid := ln.get_gid() or "").startswith(prefix) and gid[len(prefix):].isdigit()
    )


@pytest.fixture(scope="module")
def log3():
    return spiral_log(3)


@pytest.fixture(scope="module")
def figs3(log3):
    return plotting.figures(log3, title="spiral, n=3")


def test_import_does_not_load_matplotlib():
    code = "import sys, slung.plotting; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("n", [3, 1])
def test_save_figures_writes_six_pngs(tmp_path, n):
    df = spiral_log(n)
    target = tmp_path / "nested" / "figs"
    paths = plotting.save_figures(df, target, dpi=60)
    assert [p.name for p in paths] == list(plotting.FIGURE_FILES.values())
    assert len(paths) == 6
    for p in paths:
        assert p.parent == target
        data = p.read_bytes()
        assert len(data) > 5000, p.name
        assert data[:8] == PNG_MAGIC, p.name


def test_figures_keys_and_titles(figs3):
    assert list(figs3) == list(plotting.FIGURE_FILES)
    for key, fig in figs3.items():
        assert fig.get_suptitle().startswith("spiral, n=3: "), key
        has_legend = bool(fig.legends) or any(ax.get_legend() for ax in fig.axes)
        assert has_legend, key


def test_every_axes_is_labelled(figs3):
    for key, ax in _all_axes(figs3):
        assert ax.get_xlabel().strip(), (key, "xlabel")
        assert ax.get_ylabel().strip(), (key, "ylabel")
        assert "(" in ax.get_ylabel(), (key, "ylabel has no unit")
        if ax.name == "3d":
            assert ax.get_zlabel().strip(), (key, "zlabel")
        if ax.name != "3d":
            assert any(gl.get_visible() for gl in ax.get_ygridlines()), (key, "grid")


def test_time_axes_in_seconds(figs3):
    for key in ("load_position",) + PER_UAV:
        for ax in figs3[key].axes:
            assert ax.get_xlabel() == "t (s)", key


def test_panel_counts(figs3):
    assert len(figs3["load_position"].axes) == 2
    assert len(figs3["uav_positions"].axes) == 3
    assert len(figs3["uav_quaternions"].axes) == 4
    assert len(figs3["tensions"].axes) == 4
    assert len(figs3["control_inputs"].axes) == 4
    traj = figs3["trajectories"].axes
    assert sorted(ax.name for ax in traj) == ["3d", "rectilinear"]


@pytest.mark.parametrize("n", [1, 3])
def test_line_counts_match_team_size(n):
    figs = plotting.figures(spiral_log(n, rows=300))
    for ax in figs["uav_positions"].axes:
        assert len(ax.get_lines()) == 2 * n  # actual and desired per UAV
        assert _gid_count(ax, "uav") == n
    for ax in figs["uav_quaternions"].axes:
        assert len(ax.get_lines()) == n
    for ax in figs["control_inputs"].axes:
        assert len(ax.get_lines()) == n
    top, *components = figs["tensions"].axes
    assert len(top.get_lines()) == 2 * n + 2  # per cable, plus total actual/desired
    assert _gid_count(top, "cable") == n
    for ax in components:
        assert len(ax.get_lines()) == 2 * n
    for ax in figs["trajectories"].axes:
        assert _gid_count(ax, "uav") == n
        cables = [ln for ln in ax.get_lines() if ln.get_gid() == "cable"]
        assert len(cables) > 0 and len(cables) % n == 0
    assert figs["load_position"].axes[0].get_lines().__len__() == 6


def test_load_error_is_position_minus_reference(log3, figs3):
    ax_e = figs3["load_position"].axes[1]
    err = [ln.get_ydata() for ln in ax_e.get_lines()]
    expected = log3["load_x"] - log3["load_ref_x"]
    np.testing.assert_allclose(err[0], expected.to_numpy(), atol=1e-12)
    np.testing.assert_allclose(err[2], (log3["load_z"] - log3["load_ref_z"]).to_numpy())


def test_total_tension_is_norm_of_vector_sum(log3, figs3):
    top = figs3["tensions"].axes[0]
    total = next(ln for ln in top.get_lines() if ln.get_gid() == "total")
    f = sum(log3[[f"cable{i}_f{a}" for a in "xyz"]].to_numpy() for i in (1, 2, 3))
    np.testing.assert_allclose(total.get_ydata(), np.linalg.norm(f, axis=1))


def test_tensions_without_vector_columns_plot_magnitudes_only():
    figs = plotting.figures(spiral_log(3, rows=200, vectors=False))
    axes = figs["tensions"].axes
    assert len(axes) == 1
    assert len(axes[0].get_lines()) == 6
    assert all(ln.get_gid() not in ("total", "total_ref") for ln in axes[0].get_lines())


def test_long_run_is_downsampled():
    df = spiral_log(3, rows=20_000, t_end=20.0)
    figs = plotting.figures(df)
    for key, ax in _all_axes(figs):
        for ln in ax.get_lines():
            assert len(ln.get_xdata()) <= 4001, key
    line = figs["uav_positions"].axes[0].get_lines()[0]
    assert line.get_xdata()[-1] == pytest.approx(20.0)  # last sample kept
    assert line.get_xdata()[0] == 0.0


def test_large_team_shows_subset_in_per_uav_figures():
    n = 14
    figs = plotting.figures(spiral_log(n, rows=100))
    for key in PER_UAV:
        fig = figs[key]
        assert f"of {n}" in fig.get_suptitle(), key
        gids = {ln.get_gid() for ax in fig.axes for ln in ax.get_lines()}
        assert {"uav1", "uav6", "uav14"} <= gids or {"cable1", "cable6", "cable14"} <= gids
        assert not {"uav7", "cable7", "uav13", "cable13"} & gids, key
    for ax in figs["uav_positions"].axes:
        assert len(ax.get_lines()) == 2 * 7
    for ax in figs["trajectories"].axes:
        assert _gid_count(ax, "uav") == n  # all paths in the trajectories figure


def test_run_that_stopped_early(tmp_path):
    df = spiral_log(3, rows=2000).iloc[:37]
    paths = plotting.save_figures(df, tmp_path, dpi=50)
    assert all(p.stat().st_size > 0 for p in paths)
    one = spiral_log(1, rows=2000).iloc[:1]
    figs = plotting.figures(one)
    assert len(figs) == 6


def test_bad_input_is_reported():
    df = spiral_log(2, rows=10)
    with pytest.raises(KeyError, match="uav2_thrust"):
        plotting.figures(df.drop(columns=["uav2_thrust"]))
    with pytest.raises(ValueError, match="no UAV columns"):
        plotting.figures(df[["t", "load_x"]])
    with pytest.raises(ValueError, match="no rows"):
        plotting.figures(df.iloc[:0])


def _write_parquet(df, path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), path)


@pytest.mark.slow
def test_figure_worker_draws_the_same_bytes_in_a_second_process(tmp_path):
    """Half of the figures drawn by a FigureWorker (a real second process, reading the rows
    from Parquet) are byte for byte the files this process draws."""
    df = spiral_log(3)
    _write_parquet(df, tmp_path / "trajectory.parquet")
    alone = plotting.save_figures(df, tmp_path / "alone", dpi=60, title="t")
    with plotting.FigureWorker() as w:
        pid = w._proc.pid
        shared = plotting.save_figures(df, tmp_path / "shared", dpi=60, title="t", worker=w,
                                       parquet=tmp_path / "trajectory.parquet")
        assert w._proc.returncode == 0  # the worker ran its job and exited
    assert pid != os.getpid()
    assert [p.name for p in shared] == [p.name for p in alone]
    for a, b in zip(alone, shared):
        assert a.read_bytes() == b.read_bytes(), a.name


@pytest.mark.slow
def test_figure_worker_that_died_is_replaced_by_this_process(tmp_path):
    df = spiral_log(2)
    _write_parquet(df, tmp_path / "trajectory.parquet")
    w = plotting.FigureWorker()
    w._proc.kill()
    w._proc.wait()
    paths = plotting.save_figures(df, tmp_path / "figs", dpi=60, worker=w, parquet=tmp_path / "trajectory.parquet")
    assert len(paths) == 6 and all(p.read_bytes()[:8] == PNG_MAGIC for p in paths)
    # a worker whose job fails (rows it cannot read) is also covered
    w2 = plotting.FigureWorker()
    paths = plotting.save_figures(df, tmp_path / "figs2", dpi=60, worker=w2, parquet=tmp_path / "missing.parquet")
    assert w2._proc.returncode != 0
    assert all(p.read_bytes()[:8] == PNG_MAGIC for p in paths)
    w2.close()


def test_unused_figure_worker_exits_on_close():
    import signal

    w = plotting.FigureWorker()
    w.close()
    # ended on request (a clean exit, or SIGTERM before its handler was set), never killed after a hang
    assert w._proc.returncode in (0, -signal.SIGTERM), w._proc.returncode

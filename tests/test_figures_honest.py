"""Figures that tell the truth: robust y-scales with clipped spikes marked, failed runs and
faults shown in titles and as vertical lines, and vector formats."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")

from slung import plotting  # noqa: E402
from test_plotting import spiral_log  # noqa: E402

TIME_FIGURES = ("load_position", "uav_positions", "uav_quaternions", "tensions", "control_inputs")


@pytest.fixture(scope="module")
def spiky():
    """A 10 s run whose roll torque has a 25 N m start-up spike over the first 3 rows; in flight
    the torques stay below 0.01 N m (the paper-smooth shape, scaled)."""
    df = spiral_log(3, rows=4000)
    df.loc[:2, "uav1_tau_x"] = [25.0, -23.0, 12.0]
    return df


def _legend_texts(ax):
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg is not None else []


def test_y_range_ignores_a_start_up_spike(spiky):
    fig = plotting.figures(spiky)["control_inputs"]
    ax = fig.axes[1]  # tau_x
    lo, hi = ax.get_ylim()
    flight = spiky.loc[3:, [f"uav{i}_tau_x" for i in (1, 2, 3)]].to_numpy()
    assert hi - lo < 0.1, (lo, hi)  # full range would be 48 N m
    assert lo <= flight.min() and hi >= flight.max()  # the flight torques are all inside
    clipped = [ln for ln in ax.get_lines() if ln.get_gid() == "clipped"]
    n_marks = sum(len(ln.get_xdata()) for ln in clipped)
    assert n_marks == 3
    texts = _legend_texts(ax)
    assert any("clipped: 3 samples" in t and "25" in t for t in texts), texts
    # the other torque panels have no spike and are not clipped
    assert not [ln for ln in fig.axes[2].get_lines() if ln.get_gid() == "clipped"]


def test_robust_false_gives_the_full_range(spiky):
    ax = plotting.figures(spiky, robust=False)["control_inputs"].axes[1]
    lo, hi = ax.get_ylim()
    assert lo <= -23.0 and hi >= 25.0


def test_smooth_signals_are_not_clipped():
    figs = plotting.figures(spiral_log(3))
    for key in TIME_FIGURES:
        for ax in figs[key].axes:
            assert not [ln for ln in ax.get_lines() if ln.get_gid() == "clipped"], key


def test_a_failed_run_says_so_in_every_title_with_a_line_at_t_fail():
    df = spiral_log(3, rows=500, t_end=2.5)
    m = plotting.marks("diverged", 2.5, [{"agent": 2, "kind": "release", "time": 1.0, "detect_delay": 0.2}])
    figs = plotting.figures(df, title="paper-smooth", marks=m)
    for key, fig in figs.items():
        title = fig.get_suptitle()
        assert title.startswith("paper-smooth: ")
        assert "[status: diverged at t_fail = 2.5 s]" in title, key
    for key in TIME_FIGURES:
        for ax in figs[key].axes:
            xs = {ln.get_gid(): ln.get_xdata()[0] for ln in ax.get_lines() if ln.get_gid() in ("t_fail", "event")}
            assert xs["t_fail"] == 2.5, key
            events = sorted(ln.get_xdata()[0] for ln in ax.get_lines() if ln.get_gid() == "event")
            assert events == pytest.approx([1.0, 1.2]), key
        labels = [t.get_text() for leg in figs[key].legends for t in leg.get_texts()]
        assert any("t_fail = 2.5 s (diverged)" in x for x in labels), (key, labels)
        assert any("release UAV 2" in x for x in labels) and any("detected" in x for x in labels), key


def test_an_ok_run_names_its_status_and_draws_no_failure_line():
    figs = plotting.figures(spiral_log(2, rows=300), marks=plotting.marks("ok", None))
    for key, fig in figs.items():
        assert fig.get_suptitle().endswith("[status: ok]"), key
        assert not [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == "t_fail"]


@pytest.mark.parametrize("fmt,magic", [("pdf", b"%PDF"), ("svg", b"<?xml")])
def test_vector_formats(tmp_path, fmt, magic):
    df = spiral_log(2, rows=300)
    a = plotting.save_figures(df, tmp_path / "a", fmt=fmt, marks=plotting.marks("event_limit", 1.0))
    b = plotting.save_figures(df, tmp_path / "b", fmt=fmt, marks=plotting.marks("event_limit", 1.0))
    assert [p.name for p in a] == [plotting.figure_file(k, fmt) for k in plotting.FIGURE_FILES]
    for p, q in zip(a, b):
        data = p.read_bytes()
        assert data.startswith(magic), p
        assert data == q.read_bytes(), p  # no creation date: the same bytes
    if fmt == "svg":
        assert "event_limit" in a[4].read_text()


def test_unknown_format_is_refused(tmp_path):
    with pytest.raises(ValueError, match="fmt: must be one of png, pdf, svg"):
        plotting.save_figures(spiral_log(1, rows=50), tmp_path, fmt="jpeg")
    assert not list(tmp_path.iterdir())


def test_worker_draws_the_same_marks(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    df = spiral_log(2, rows=300)
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), tmp_path / "t.parquet")
    m = plotting.marks("diverged", 1.0)
    alone = plotting.save_figures(df, tmp_path / "alone", fmt="svg", marks=m)
    with plotting.FigureWorker() as w:
        shared = plotting.save_figures(df, tmp_path / "shared", fmt="svg", marks=m, worker=w,
                                       parquet=tmp_path / "t.parquet")
    for p, q in zip(alone, shared):
        assert p.read_bytes() == q.read_bytes(), p.name

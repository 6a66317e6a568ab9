"""Run directories load back as results: streamed runs plot, metrics and rows are as written;
``slung run --figure-format`` writes vector figures of a failed run that say it failed."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

import slung
from slung.cli import main

pytest.importorskip("matplotlib")


def _diverging(T=1.0):
    """paper with a 2 SI-unit divergence bound: diverges mid-run (a real failed run)."""
    return slung.scenarios.get("paper").updated(**{"sim.duration": T, "sim.divergence_bound": 2.0})


@pytest.fixture(scope="module")
def streamed(tmp_path_factory):
    d = tmp_path_factory.mktemp("streamed")
    r = slung.simulate(_diverging(), out=d)  # rows stream to disk, the result keeps none
    assert r.log is None and r.status == "diverged"
    return d, r


def test_a_streamed_run_plots_after_loading(streamed):
    d, r = streamed
    with pytest.raises(ValueError):
        r.plot()  # the result of a streamed run has no rows in memory
    res = slung.load(d)
    assert isinstance(res, slung.Result)
    assert res.status == "diverged" and res.t_fail == pytest.approx(r.t_fail)
    figs = res.plot()
    assert set(figs) == {"load_position", "uav_positions", "uav_quaternions", "tensions", "control_inputs",
                         "trajectories"}
    for key, fig in figs.items():
        assert f"[status: diverged at t_fail = {r.t_fail:.4g} s]" in fig.get_suptitle(), key
    xs = [ln.get_xdata()[0] for ln in figs["control_inputs"].axes[0].get_lines() if ln.get_gid() == "t_fail"]
    assert xs == [pytest.approx(r.t_fail)]


def test_loaded_rows_and_metrics_are_as_written(streamed):
    d, r = streamed
    res = slung.load(d)
    table = pq.read_table(d / "trajectory.parquet")
    df = res.to_pandas()
    assert list(df.columns) == table.column_names and len(df) == table.num_rows > 0
    for name in ("t", "load_x", "uav1_tau_x", "cable2_tension"):
        np.testing.assert_array_equal(df[name].to_numpy(), table.column(name).to_numpy())
    np.testing.assert_array_equal(res.t, table.column("t").to_numpy())
    written = json.loads((d / "metrics.json").read_text())
    assert res.environment == written.pop("environment")
    assert res.metrics == written
    assert res.metrics["load_error"]["all"]["max"] == pytest.approx(r.metrics["load_error"]["all"]["max"], rel=0, abs=0)
    assert res.scenario == r.scenario
    assert res.length_error.shape == (len(df), res.n)
    with pytest.raises(ValueError, match="controller"):
        res.disturbances()


def test_loaded_result_saves_a_copy_with_vector_figures(streamed, tmp_path):
    d, _ = streamed
    out = slung.load(d).save(tmp_path / "copy", figure_format="pdf")
    again = slung.load(out)
    assert again.metrics == slung.load(d).metrics
    assert again.to_pandas().equals(slung.load(d).to_pandas())
    assert sorted(p.name for p in (out / "figures").iterdir())[0] == "01_load_position.pdf"


def test_not_a_run_directory(tmp_path):
    with pytest.raises(slung.ConfigError, match=r"^run directory: .* does not exist$"):
        slung.load(tmp_path / "nope")
    with pytest.raises(slung.ConfigError, match="has no config.toml"):
        slung.load(tmp_path)
    (tmp_path / "config.toml").write_text(slung.scenarios.get("paper").to_toml())
    (tmp_path / "metrics.json").write_text("{not json")
    with pytest.raises(slung.ConfigError, match="metrics.json is not a run's metrics"):
        slung.load(tmp_path)


def test_a_run_without_rows_loads_and_says_so(tmp_path):
    r = slung.simulate(_diverging(T=0.05), keep_rows=False)
    r.save(tmp_path)  # metrics.json and config.toml only
    res = slung.load(tmp_path)
    assert res.metrics["steps"] == r.metrics["steps"]
    with pytest.raises(ValueError, match="no trajectory.parquet"):
        res.to_pandas()


def test_cli_figure_format_svg_of_a_failed_run(tmp_path):
    out = tmp_path / "run"
    r = CliRunner().invoke(main, ["run", "paper", "--duration", "1.0", "--set", "sim.divergence_bound=2.0",
                                  "--figure-format", "svg", "--out", str(out)])
    assert r.exit_code != 0 or "diverged" in r.output  # a failed run is reported as such
    names = sorted(p.name for p in (out / "figures").iterdir())
    assert names == ["01_load_position.svg", "02_uav_positions.svg", "03_uav_quaternions.svg", "04_tensions.svg",
                     "05_control_inputs.svg", "06_trajectories.svg"]
    assert "status: diverged at t_fail" in (out / "figures" / "05_control_inputs.svg").read_text()
    res = slung.load(out)  # slung run's output loads back too
    assert res.status == "diverged" and len(res.to_pandas()) > 0
    bad = CliRunner().invoke(main, ["run", "paper", "--figure-format", "jpeg", "--out", str(tmp_path / "x")])
    assert bad.exit_code == 2 and "--figure-format" in bad.output
    assert not (tmp_path / "x").exists()

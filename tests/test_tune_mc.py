"""Gain tuning over a Monte Carlo batch of the scenario's random world: ``slung tune --method
gradient`` (optax Adam on the exact derivative) and ``--method cma-es``, at reduced size."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

import slung
from slung.cli import main


def _short(tmp_path, duration=0.6, settle=0.2):
    """paper-gusty shortened: wind, turbulence, drag, rotor limits, noise and latency, 0.6 s."""
    sc = slung.scenarios.get("paper-gusty").updated(**{"sim.duration": duration, "sim.settle_time": settle})
    cfg = tmp_path / "gusty.toml"
    cfg.write_text(sc.to_toml())
    return sc, cfg


@pytest.mark.parametrize("args, message", [
    (["--trials", "4"], "error: --trials: applies to --method gradient or cma-es, not nelder-mead"),
    (["--iterations", "2"], "error: --iterations: applies to --method gradient or cma-es, not nelder-mead"),
    (["--method", "gradient", "--objective", "p99"], "error: --objective: 'p99' is not one of"),
    (["--method", "gradient", "--trials", "0"], "error: --trials: must be a whole number from 1 to 100000"),
    (["--method", "gradient", "--iterations", "-1"], "error: --iterations: must be a whole number"),
    (["--method", "gradient", "--mass-error", "1.5"], "error: --mass-error: must be a fraction in [0, 1)"),
    (["--method", "gradient", "--learning-rate", "0"], "error: --learning-rate: must be a positive finite"),
    (["--method", "cma-es", "--learning-rate", "0.1"], "error: --learning-rate: applies to --method gradient"),
    (["--method", "gradient", "--max-evals", "5"], "error: --max-evals: applies to --method nelder-mead only"),
    (["--method", "cma-es", "--bounds", "1,1,1"], "error: --bounds: applies to --method nelder-mead only"),
    (["--method", "adam"], "error: --method: 'adam' is not one of"),
])
def test_tune_bad_flags_are_one_line_errors_and_write_nothing(tmp_path, args, message):
    out = tmp_path / "t.toml"
    r = CliRunner().invoke(main, ["tune", "paper-gusty", *args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert message in r.output
    assert "Traceback" not in r.output and not out.exists() and not out.with_suffix(".json").exists()
    if message.startswith("error:"):
        assert r.output.strip().count("\n") == 0


def test_tune_gradient_refuses_another_controller(tmp_path):
    sc = slung.scenarios.get("paper-smooth").updated(**{"controller.law": "geometric"})
    cfg = tmp_path / "geo.toml"
    cfg.write_text(sc.to_toml())
    out = tmp_path / "t.toml"
    r = CliRunner().invoke(main, ["tune", str(cfg), "--method", "gradient", "--out", str(out)])
    assert r.exit_code == 2 and r.output.startswith("error: controller.law:"), r.output
    assert not out.exists()


def test_trials_are_the_sweeps_draws():
    """The random world: each trial its own sim.seed and a payload mass within +-20 %, drawn as a
    sweep of the scenario with that seed draws them; the controller keeps the nominal mass."""
    from slung._tune_mc import printed_start, sample_trials

    sc = printed_start(slung.scenarios.get("paper-gusty"))
    a = sample_trials(sc, 5, 7, 0.2)
    b = sample_trials(sc, 8, 7, 0.2)[:5]
    m = [s.load.mass for s in a]
    assert m == [s.load.mass for s in b]  # a trial does not depend on the batch size
    assert all(0.8 * 0.225 <= x <= 1.2 * 0.225 for x in m) and len(set(m)) == 5
    assert len({s.sim.seed for s in a}) == 5
    assert all(s.controller.load_mass == 0.225 for s in a)
    assert all(s.gains.set == "printed" for s in a)


@pytest.mark.slow
def test_gradient_of_the_batch_matches_central_differences_and_adam_cuts_the_cost():
    """The derivative of the mean cost over a batch of 2 gusty trials in the 18 gain factors
    equals central differences (h = 1e-5 in log-gain, rtol 1e-4 on the larger components); three
    Adam steps lower the cost."""
    from slung._tune_mc import BatchObjective, search

    sc = slung.scenarios.get("paper-gusty").updated(**{"sim.duration": 0.6, "sim.settle_time": 0.2})
    p = BatchObjective(sc, trials=2, seed=0)
    assert len(p.names) >= 12
    f, g, costs, failed = p.value_and_grad(p.theta0)
    assert failed == 0 and np.isfinite(f) and f == pytest.approx(np.mean(costs))
    assert p.value(p.theta0)[0] == pytest.approx(f, rel=1e-12)
    h = 1e-5
    big = np.argsort(-np.abs(g))[:4]
    for j in big:
        e = np.zeros_like(p.theta0)
        e[j] = h
        fd = (p.value(e)[0] - p.value(-e)[0]) / (2 * h)
        assert g[j] == pytest.approx(fd, rel=1e-4), p.names[j]
    theta, best, hist, info = search(p, "gradient", iterations=3)
    costs = [r["cost"] for r in hist.rows]
    assert costs[0] == pytest.approx(f) and best < costs[0] and costs[-1] < costs[0]
    assert all(r["grad_norm"] > 0 for r in hist.rows) and info["evaluations"] == 4
    assert [r["iteration"] for r in hist.rows] == [0, 1, 2, 3]


@pytest.mark.slow
def test_tune_gradient_command_writes_report_and_runnable_toml(tmp_path):
    sc, cfg = _short(tmp_path)
    out = tmp_path / "tuned.toml"
    r = CliRunner().invoke(main, ["tune", str(cfg), "--method", "gradient", "--trials", "2", "--iterations", "3",
                                  "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "iteration 3: cost" in r.output and "gradient norm" in r.output
    assert "Table gains" in r.output and "tuned gains" in r.output
    rep = json.loads(out.with_suffix(".json").read_text())
    for key in ("rows", "notes", "limits", "bounds", "search"):
        assert key in rep
    s = rep["search"]
    assert s["method"] == "gradient" and s["trials"] == 2 and s["objective"] == "robustness"
    assert len(s["history"]) == 4 and s["cost_best"] < s["cost_start"]
    assert rep["rows"]["tuned"]["status"] == "ok" and rep["rows"]["tuned"]["verified"] is True
    tuned = slung.load_scenario(out)
    assert tuned.gains.set == "printed" and tuned.name.endswith("-tuned")
    # the TOML's gains are the best point's: the start's gains times exp(theta)
    from slung._tune_mc import printed_start

    start = printed_start(sc)
    names = s["parameters"]
    th = dict(zip(names, s["theta_best"]))
    kp0 = np.asarray(start.gains.load.kp, float)
    kp = np.asarray(tuned.gains.load.kp, float)
    np.testing.assert_allclose(kp, kp0 * np.exp([th["kpL.xy"], th["kpL.xy"], th["kpL.z"]]), rtol=1e-12)


@pytest.mark.slow
def test_tune_cma_es_command_at_reduced_size(tmp_path):
    _, cfg = _short(tmp_path)
    out = tmp_path / "cma.toml"
    r = CliRunner().invoke(main, ["tune", str(cfg), "--method", "cma-es", "--trials", "2", "--iterations", "2",
                                  "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "generation 2:" in r.output
    rep = json.loads(out.with_suffix(".json").read_text())
    s = rep["search"]
    assert s["method"] == "cma-es" and s["popsize"] >= 4
    assert s["evaluations"] == 1 + 2 * s["popsize"]
    assert s["cost_best"] <= s["cost_start"]
    assert [r["iteration"] for r in s["history"]] == [0, 1, 2]
    assert slung.load_scenario(out).gains.set == "printed"


class _Bowl:
    """A known function of theta with the interface search() reads: F = |theta - c|^2, and every
    "trial" failing where theta[0] > wall (as a run that breaks)."""

    names = ["a", "b"]
    n_trials = 1
    sim_seconds_per_eval = 1.0
    compile_time = {}

    def __init__(self, c=(0.5, -0.3), wall=np.inf):
        self.c, self.wall, self.theta0 = np.asarray(c), wall, np.zeros(2)

    def _compiled(self, which):
        return None

    def value(self, th):
        th = np.asarray(th)
        failed = int(th[0] > self.wall)
        return (np.inf if failed else float(np.sum((th - self.c) ** 2))), None, failed

    def value_and_grad(self, th):
        f, _, failed = self.value(th)
        return f, 2 * (np.asarray(th) - self.c), None, failed


@pytest.mark.slow
@pytest.mark.parametrize("method", ["gradient", "cma-es", "nelder-mead"])
def test_search_methods_find_the_minimum_of_a_known_bowl(method):
    from slung._tune_mc import search

    theta, f, hist, info = search(_Bowl(), method, iterations={"gradient": 300, "cma-es": 60, "nelder-mead": 300}[method],
                                  learning_rate=0.05, seed=1)
    np.testing.assert_allclose(theta, [0.5, -0.3], atol=2e-2)
    assert f < 1e-3 and hist.rows[-1]["best"] == f


def test_gradient_search_steps_back_from_a_failed_batch():
    """Where a batch fails, Adam takes a half step from the last good point instead; the point
    kept is never one that failed."""
    from slung._tune_mc import search

    theta, f, hist, info = search(_Bowl(wall=0.12), "gradient", iterations=40, learning_rate=0.05)
    assert info["rejected_steps"] >= 1
    assert theta[0] <= 0.12 and np.isfinite(f)
    assert any(r["cost"] is None and r["failed"] == 1 for r in hist.rows)
    assert f < hist.rows[0]["cost"] and all(r["best"] == pytest.approx(min(
        q["cost"] for q in hist.rows[:i + 1] if q["cost"] is not None)) for i, r in enumerate(hist.rows))

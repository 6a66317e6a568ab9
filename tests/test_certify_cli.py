"""The certify and tune commands, and validation of the certificate on a simulated run."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

import slung
from slung.cli import main


def test_certify_paper_writes_verified_certificate(tmp_path):
    out = tmp_path / "c.json"
    r = CliRunner().invoke(main, ["certify", "paper", "--json", str(out)])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    for key in ("status", "alpha", "eps", "beta", "size", "P"):
        assert key in d
    assert d["status"] == "optimal" and d["verified"] is True
    P = np.array(d["P"])
    assert P.shape == (36, 36)
    assert np.linalg.eigvalsh(0.5 * (P + P.T)).min() > 0
    # the size recomputed from P: tr(beta/alpha P^-1)
    np.testing.assert_allclose(d["beta"] / d["alpha"] * np.trace(np.linalg.inv(P)), d["size"], rtol=1e-8)
    assert out.with_suffix(".png").is_file()
    assert "worst-case error" in r.output


@pytest.mark.slow
def test_certify_bounds_from_short_simulation(tmp_path):
    """Validation: bounds from a 3 s smooth-start run after 1.5 s; the simulated chi(t) is
    reported entering the ellipsoid and staying inside from then on."""
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 3.0, "sim.settle_time": 1.5})
    cfg = tmp_path / "short.toml"
    cfg.write_text(sc.to_toml())
    out = tmp_path / "c.json"
    r = CliRunner().invoke(main, ["certify", str(cfg), "--bounds-from-sim", "--json", str(out)])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    v = d["validation"]
    assert d["verified"] and v["t_enter"] is not None and v["stays_inside"]
    assert v["max_ratio_after_settle"] <= 1.0
    assert set(v["time_bounds_exceeded_s"]) == {"c1", "c2", "c3"}
    c = d["disturbance_bounds"]
    assert len(c["c1"]) == 3 and all(x >= 0 for x in c["c1"] + c["c2"] + c["c3"])


@pytest.mark.parametrize("bounds,field", [("-1,0,0", "c1"), ("nan,1,1", "c1"), ("1,2", "--bounds"),
                                          ("a,b,c", "--bounds")])
def test_certify_bad_bounds_one_line(bounds, field, tmp_path):
    r = CliRunner().invoke(main, ["certify", "paper", "--bounds", bounds, "--json", str(tmp_path / "x.json")])
    assert r.exit_code == 2
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and field in lines[0]
    assert not (tmp_path / "x.json").exists()


def test_certify_unstable_gains_named(tmp_path):
    sc = slung.scenarios.get("paper").updated(**{"gains.load.ki": [0.2, 0.2, 200.0]})
    cfg = tmp_path / "u.toml"
    cfg.write_text(sc.to_toml())
    r = CliRunner().invoke(main, ["certify", str(cfg), "--json", str(tmp_path / "u.json")])
    assert r.exit_code == 4
    d = json.loads((tmp_path / "u.json").read_text())
    assert d["status"] == "unstable" and "load" in d["message"] and "z" in d["message"]


@pytest.mark.slow
def test_tune_shrinks_certificate_within_limits(tmp_path):
    """A short search (12 simulations) finds gains whose certificate, with their own simulated
    bounds, is at most 0.75 of the starting one (measured on an AMD EPYC: 1423 -> 800, 0.56; a
    tuner that returns its start gives 1.0), the run respects the limits, and the TOML runs
    back."""
    from slung.certify._tune import TuneLimits, tune

    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 3.0, "sim.settle_time": 1.5})
    res = tune(sc, limits=TuneLimits(max_thrust=8.0, max_tilt_deg=25.0), max_evals=12)
    t, n = res.rows["table"], res.rows["tuned"]
    assert n["size_own"] <= 0.75 * t["size_own"], (n["size_own"], t["size_own"])
    assert res.scenario.gains != sc.gains
    assert n["status"] == "ok" and n["thrust"] <= 8.0 and n["tilt"] <= 25.0
    path = tmp_path / "tuned.toml"
    path.write_text(res.scenario.to_toml())
    again = slung.load_scenario(path)
    assert again == res.scenario
    assert "Table gains" in res.table()


@pytest.mark.slow
def test_tune_command_writes_runnable_toml_and_report(tmp_path):
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 2.0, "sim.settle_time": 1.0})
    cfg = tmp_path / "short.toml"
    cfg.write_text(sc.to_toml())
    out = tmp_path / "tuned.toml"
    r = CliRunner().invoke(main, ["tune", str(cfg), "--max-evals", "4", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "Table gains" in r.output and "tuned gains" in r.output
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["rows"]["tuned"]["status"] == "ok"
    tuned = slung.load_scenario(out)
    assert tuned.name == "custom-tuned" or tuned.name.endswith("-tuned")
    r = CliRunner().invoke(main, ["tune", str(cfg), "--gain-range", "2,4", "--out", str(tmp_path / "x.toml")])
    assert r.exit_code == 2 and "gain_range" in r.output


def test_overflowing_bounds_are_never_verified(tmp_path):
    """Finite bounds whose sum overflows give an infinite beta and size: reported, never verified."""
    out = tmp_path / "c.json"
    r = CliRunner().invoke(main, ["certify", "paper", "--bounds", "1e308,1e308,1e308", "--json", str(out)])
    assert r.exit_code == 4, r.output
    assert "NOT verified" in r.output and "(verified)" not in r.output
    d = json.loads(out.read_text())  # strict JSON: inf is written as null
    assert d["verified"] is False and d["beta"] is None and d["size"] is None
    assert any("not finite" in f for f in d["verification"]["failures"])
    assert not out.with_suffix(".png").exists()


def test_tampered_infinite_certificate_fails_verification():
    from dataclasses import replace

    cert = slung.certify.certify_scenario(slung.scenarios.get("paper"), (1.0, 1.0, 1.0))
    assert cert.verified
    for change in ({"beta": float("inf")}, {"size": float("inf")}):
        ver = slung.certify.verify(replace(cert, **change))
        assert not ver.passed and any("not finite" in f for f in ver.failures)


@pytest.mark.parametrize("args,field", [
    (["--bounds", ""], "--bounds"),
    (["--bounds", " "], "--bounds"),
    (["--settle", "-1"], "--settle"),
    (["--settle", "2"], "--settle"),
    (["--bounds-from-sim", "--settle", "-1"], "--settle"),
    (["--bounds-from-sim", "--settle", "nan"], "--settle"),
    (["--json", "c.txt"], "--json"),
])
def test_certify_options_refused_before_any_work(args, field, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(main, ["certify", "paper", *args])
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {field}:"), r.output
    assert list(tmp_path.iterdir()) == []


def test_certify_json_and_tune_out_need_force_to_replace(tmp_path):
    out = tmp_path / "c.json"
    out.write_text("mine")
    r = CliRunner().invoke(main, ["certify", "paper", "--json", str(out)])
    assert r.exit_code == 2 and "--force" in r.output and out.read_text() == "mine"
    r = CliRunner().invoke(main, ["certify", "paper", "--json", str(out), "--force"])
    assert r.exit_code == 0, r.output
    assert json.loads(out.read_text())["verified"] is True and out.with_suffix(".png").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json", "c.png"]  # nothing staged or aside left
    tuned = tmp_path / "t.toml"
    tuned.write_text("mine")
    r = CliRunner().invoke(main, ["tune", "paper", "--max-evals", "1", "--out", str(tuned)])
    assert r.exit_code == 2 and "--force" in r.output and tuned.read_text() == "mine"
    long = slung.scenarios.get("paper").updated(name="n" * 60)
    cfg = tmp_path / "long.toml"
    cfg.write_text(long.to_toml())
    r = CliRunner().invoke(main, ["tune", str(cfg), "--out", str(tmp_path / "x.toml")])
    assert r.exit_code == 2 and r.output.startswith("error: name:"), r.output

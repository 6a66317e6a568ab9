"""The Python API checks its arguments at the boundary (one line naming the argument), and
``simulate(sc, out=DIR)`` follows the command line's output rules: staged, then committed
atomically, never over an existing output unless ``overwrite=True``."""

from __future__ import annotations

import os

import pytest

import slung


def _sc():
    return slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.01})


@pytest.mark.parametrize("call, message", [
    (lambda: slung.simulate("paper-smooth"),
     r"^sc: expected a slung\.Scenario, got str \(slung\.run\('paper-smooth'\) takes a name or a file\)$"),
    (lambda: slung.simulate(_sc(), chunks=0), r"^chunks: must be a positive integer or None \(got 0\)$"),
    (lambda: slung.Runner(_sc(), chunks=True), r"^chunks: must be a positive integer or None \(got True\)$"),
    (lambda: slung.simulate(_sc(), out="/proc/x"), r"^out: cannot write in /proc"),
    (lambda: slung.simulate(_sc(), out=3), r"^out: expected a path, got int$"),
    (lambda: slung.simulate(_sc(), progress="yes"), r"^progress: expected a function or None, got str$"),
])
def test_misuse_is_one_line_naming_the_argument(call, message):
    with pytest.raises(slung.ConfigError, match=message) as info:
        call()
    assert "\n" not in str(info.value)


def test_simulate_out_is_exclusive_unless_overwrite(tmp_path):
    out = tmp_path / "run"
    first = slung.simulate(_sc(), out=out)
    assert sorted(os.listdir(out)) == [".slung-output", "config.toml", "metrics.json", "trajectory.parquet"]
    before = (out / "metrics.json").read_bytes()
    with pytest.raises(slung.ConfigError, match=r"^out: .* already exists and is not empty \(pass overwrite=True"):
        slung.simulate(_sc(), out=out)
    assert (out / "metrics.json").read_bytes() == before  # nothing already written is lost
    again = slung.simulate(_sc(), out=out, overwrite=True)
    assert again.metrics["load_error"] == first.metrics["load_error"]
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no staging or aside copies left


def test_a_run_that_fails_midway_leaves_nothing_at_out(tmp_path):
    out = tmp_path / "run"

    def broken_sink(log):
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        slung.simulate(_sc(), out=out, sink=broken_sink)
    assert list(tmp_path.iterdir()) == []

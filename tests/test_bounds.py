"""Bounds on every size that shapes a buffer, and the memory estimate made before compiling.

Each reproducer is a command that used to abort inside XLA, print a long traceback or run out of
memory after minutes; each must now be one ``error:`` line naming the field, exit 2, with
nothing written, and quickly (nothing is compiled).
"""

import time

import pytest
from click.testing import CliRunner

import slung
from slung import _memory
from slung._config import MAX_AGENTS, ConfigError
from slung.cli import main
from slung.world._config import MAX_LATENCY


def invoke(*args, env=None):
    return CliRunner().invoke(main, [str(a) for a in args], env=env)


def one_error_line(r, field: str) -> str:
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {field}:"), r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    return lines[0]


@pytest.mark.parametrize("setting, field", [
    ("sim.log_every=1000000000000000000", "sim.log_every"),  # aborted inside XLA (exit 134)
    ("sensors.latency=4611686018427387904", "sensors.latency"),  # the same
    ("sensors.latency=1000000000", "sensors.latency"),  # an 80-line RESOURCE_EXHAUSTED traceback
    ("sensors.latency=10000000", "sensors.latency"),  # ran past 150 s taking 9 GB
    ("sim.log_every=100000001", "sim.log_every"),
    (f"sensors.latency={MAX_LATENCY + 1}", "sensors.latency"),
])
def test_sizes_beyond_their_bound_are_one_line_errors(setting, field, tmp_path):
    t0 = time.perf_counter()
    r = invoke("run", "--duration", "0.2", "--no-plots", "--out", tmp_path / "r", "--set", setting)
    one_error_line(r, field)
    assert time.perf_counter() - t0 < 30
    assert list(tmp_path.iterdir()) == []


def test_bounds_hold_for_the_python_api_too():
    sc = slung.scenarios.get("paper-smooth")
    for changes, field in (({"sim.log_every": 10**18}, "sim.log_every"), ({"sensors.latency": 2**62}, "sensors.latency"),
                           ({"team.n": MAX_AGENTS + 1}, "team.n")):
        with pytest.raises(ConfigError, match=field):
            sc.updated(**changes)
    assert sc.updated(**{"sim.log_every": 10**8}).sim.log_every == 10**8  # the bound itself is allowed
    assert sc.updated(**{"sensors.latency": MAX_LATENCY}).sensors.latency == MAX_LATENCY


def test_log_every_beyond_the_run_keeps_the_first_row_like_log_every_equal_to_it():
    """A row every k steps from step 0: with k past the run's length that is the first row alone,
    and the program's piece is the run's, not k steps (the build clamps k to the step count)."""
    from slung.sim import build

    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.05, "sim.log_every": 10**8})
    assert build(sc).log_every == 50


@pytest.mark.parametrize("n", [1_000_000, 100_000])
def test_a_team_too_large_for_memory_is_refused_before_it_is_built(n, tmp_path):
    """`slung run ring --n 1000000` passed every check and died with std::bad_alloc after 135 s
    (`--n 100000` the same). Now the program's memory is estimated from n before the team is even
    built; the limit is set here so that the test holds on a machine of any size."""
    t0 = time.perf_counter()
    r = invoke("run", "ring", "--n", n, "--duration", "0.2", "--no-plots", "--out", tmp_path / "r",
               env={_memory.MAX_MEMORY_ENV: "8GB"})
    line = one_error_line(r, "--n")
    assert "GB of memory" in line and _memory.MAX_MEMORY_ENV in line and "--max-memory" in line
    assert time.perf_counter() - t0 < 20
    assert list(tmp_path.iterdir()) == []


def test_a_million_agents_is_refused_on_this_machine_without_any_setting(tmp_path, monkeypatch):
    monkeypatch.delenv(_memory.MAX_MEMORY_ENV, raising=False)
    if _memory.available()[0] > _memory.estimate_agents(1_000_000):
        pytest.skip("this machine has the memory for 10^6 agents")
    one_error_line(invoke("run", "ring", "--n", 1_000_000, "--duration", "0.2", "--no-plots", "--out",
                          tmp_path / "r"), "--n")


def test_the_latency_buffer_is_part_of_the_estimate_and_named_when_it_dominates():
    sc = slung.scenarios.get("ring", n=200).updated(**{"sim.duration": 1.0})
    lat = sc.updated(**{"sensors.latency": MAX_LATENCY})
    t = _memory.terms(lat)
    assert t["latency"] == 3 * MAX_LATENCY * _memory.state_bytes(200)
    assert _memory.estimate(lat) - _memory.estimate(sc) == pytest.approx(t["latency"])
    with pytest.raises(ConfigError, match=r"^sensors\.latency: .* raise --max-memory / SLUNG_MAX_MEMORY"):
        _memory.check_run(lat, "2GB")
    assert _memory.check_run(lat, "inf") == _memory.estimate(lat)  # the override turns it off


def test_memory_limit_comes_from_the_option_then_the_environment(monkeypatch):
    sc = slung.scenarios.get("ring", n=3000)
    monkeypatch.setenv(_memory.MAX_MEMORY_ENV, "100MB")
    with pytest.raises(ConfigError, match=r"^team\.n: .*of SLUNG_MAX_MEMORY"):
        _memory.check_run(sc, None)
    assert _memory.check_run(sc, "64GB") == _memory.estimate(sc)  # the option wins over the variable
    with pytest.raises(ConfigError, match="^--max-memory: expected a size"):
        _memory.check_run(sc, "lots")
    monkeypatch.setenv(_memory.MAX_MEMORY_ENV, "-1")
    with pytest.raises(ConfigError, match=f"^{_memory.MAX_MEMORY_ENV}: must be positive"):
        _memory.check_run(sc, None)


def test_bad_max_memory_on_the_command_line_is_one_line(tmp_path):
    one_error_line(invoke("run", "--duration", "0.05", "--no-plots", "--out", tmp_path / "r", "--max-memory", "x"),
                   "--max-memory")
    assert list(tmp_path.iterdir()) == []


def test_the_model_is_the_calibrated_one():
    """The fit of docs/memory.md: peak RSS of `slung run ring --n N --duration 0.05 --no-plots`,
    fitted at n = 100, 1000, 3000 and 10000 and checked at 30000; the model is within its stated
    error of each."""
    measured = {**_memory.CALIBRATION, **_memory.VALIDATION}
    for n, rss in measured.items():
        sc = slung.scenarios.get("ring", n=n).updated(**{"sim.duration": {10_000: 0.01, 30_000: 0.002}.get(n, 0.05)})
        assert abs(_memory.estimate(sc) - rss) <= _memory.MODEL_ERROR * rss, (n, _memory.estimate(sc), rss)

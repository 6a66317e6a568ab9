"""The memory model's terms that grow with the rows: a row group held on the host, and what the
Parquet writer keeps per column and row group. Both are linear in n for a given number of rows,
because a row group holds at least GROUP_ROWS rows however few a piece holds."""

from __future__ import annotations

import sys

import pytest

import slung
from slung import _memory
from slung.sim import _runner, _writing


def test_the_model_uses_the_runner_constants():
    assert _memory.GROUP_ROWS == _writing.GROUP_ROWS
    assert _memory.MIN_CHUNK == _runner._MIN_CHUNK and _memory.ROW_BYTES_ON_DEVICE == _runner._ROW_BYTES


@pytest.mark.parametrize("n, pieces_rows, groups", [(10_000, 13, 4), (3000, 46, 3)])
def test_a_written_run_counts_its_row_groups_not_its_pieces(n, pieces_rows, groups):
    """ring --n N, 20 s: rows of 4.8 MB (n = 10^4) make pieces of 13 rows (64 MiB); the writer
    joins them into groups of 65 rows, 4 groups for the 200 rows, and keeps META_BYTES per column and
    group; the host holds one group (its rows and their columns)."""
    sc = slung.scenarios.get("ring", n)
    rb = _memory.row_bytes(n)
    assert sc.sim.duration == 20.0 and 20.0 / (sc.sim.control_dt * sc.sim.log_every) == pytest.approx(200)
    assert _memory.ROW_BYTES_ON_DEVICE // rb == pieces_rows
    t = _memory.terms(sc)
    held = pieces_rows * -(-64 // pieces_rows)
    assert t["writer"] == _memory.META_BYTES * (30 * n + 11) * groups == _memory.META_BYTES * (30 * n + 11) * -(-200 // held)
    assert t["rows"] == (pieces_rows + 2 * held) * rb
    # a sweep's trials write no trajectory
    assert _memory.terms(sc, writes=False)["writer"] == 0


def test_the_estimate_is_linear_in_n_for_a_fixed_number_of_rows():
    """Doubling n (same duration, rows and row groups) doubles every per-agent term: no n^2 term.
    With one group per piece the writer's term grew like n^2 (pieces hold 64 MiB / row bytes rows)."""
    base = slung.scenarios.get("ring", 20_000)
    est = {}
    for n in (20_000, 40_000, 80_000):
        sc = _scaled(base, n)
        est[n] = _memory.estimate(sc) - _memory.BASE
    assert est[80_000] - est[40_000] == pytest.approx(2 * (est[40_000] - est[20_000]), rel=0.02)


def _scaled(sc, n):
    """``sc`` with the team size n and the same duration, control period and log_every (so the same rows)."""
    import types

    team = types.SimpleNamespace(n=n)
    return types.SimpleNamespace(team=team, sim=sc.sim, sensors=sc.sensors)


def test_the_model_holds_for_the_default_20_s_run_of_ten_thousand_agents():
    """The measured peak RSS of `slung run ring --n 10000 --no-plots` (20 s, 4 row groups of
    3 x 10^5 columns) is within the model's error; without the writer's and the row group's terms
    the model gave 2.2 GB (-30 %)."""
    for n, rss in _memory.VALIDATION_FULL.items():
        sc = slung.scenarios.get("ring", n)
        assert sc.sim.duration == 20.0
        assert abs(_memory.estimate(sc) - rss) <= _memory.MODEL_ERROR * rss, (_memory.estimate(sc), rss)


def test_the_model_holds_at_a_hundred_thousand_agents():
    """`slung run ring --n 100000 --duration 0.001 --no-plots` ran (status ok) at the measured peak
    RSS, within the model's error; the scenario is described, not built (building takes seconds)."""
    import types

    from slung import scenarios as S

    for n, rss in _memory.VALIDATION_LARGE.items():
        sim = types.SimpleNamespace(duration=0.001, control_dt=S.ring_control_dt(n), log_every=S.ring_log_every(n),
                                    log_signals=True)
        sc = types.SimpleNamespace(team=types.SimpleNamespace(n=n), sim=sim, sensors=types.SimpleNamespace(latency=0))
        assert abs(_memory.estimate(sc) - rss) <= _memory.MODEL_ERROR * rss, (_memory.estimate(sc), rss)


# -- the check against the process's own limit, and the model against live peaks -----------------

def _cli_under_limit(args, cwd, as_bytes: int, timeout: float = 300):
    """``python -m slung.cli ARGS`` in a fresh process under ``ulimit -v`` (RLIMIT_AS) of as_bytes,
    without SLUNG_MAX_MEMORY, killed after ``timeout`` s: (exit code, stdout + stderr, peak RSS B,
    wall s)."""
    import os
    import subprocess
    import sys
    import threading
    import time

    env = {k: v for k, v in os.environ.items() if k != _memory.MAX_MEMORY_ENV}
    log, hwm = cwd / "cli.log", cwd / "cli.hwm"
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        # The limit is set by the child's interpreter before it imports slung (and so jax), not by a
        # preexec_fn: forking this multithreaded (jax) process to run Python code can deadlock.
        # The peak is the child's own VmHWM, written at its exit: getrusage's ru_maxrss of a child
        # also holds the RSS of the (large, jax-loaded) test process it was started from.
        boot = ("import atexit, resource, runpy, sys; "
                f"resource.setrlimit(resource.RLIMIT_AS, ({as_bytes}, {as_bytes})); "
                "atexit.register(lambda: open(" + repr(str(hwm)) + ", 'w').write(next(l.split()[1] for l in "
                "open('/proc/self/status') if l.startswith('VmHWM:')))); "
                "sys.argv = ['slung'] + sys.argv[1:]; runpy.run_module('slung.cli', run_name='__main__')")
        p = subprocess.Popen([sys.executable, "-c", boot, *map(str, args)], stdout=fh, stderr=subprocess.STDOUT,
                             env=env, cwd=cwd)
        timer = threading.Timer(timeout, p.kill)
        timer.start()
        p.wait()
        timer.cancel()
    text = log.read_text()
    log.unlink()
    peak = int(hwm.read_text()) * 1024 if hwm.exists() else float("nan")  # kB; none when killed
    hwm.unlink(missing_ok=True)
    return p.returncode, text, peak, time.perf_counter() - t0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ulimit -v is enforced on Linux")
@pytest.mark.parametrize("n", [100_000, 1_000_000])
def test_a_team_beyond_the_process_limit_is_refused_in_one_line(n, tmp_path):
    """Under ``ulimit -v 4 GB`` ring --n 100000 passed every check (the machine had 22 GB available)
    and then compiled for minutes towards XLA's std::bad_alloc; now the limit, less the address
    space a jax process maps without using, is the budget: one line naming --n, exit 2, nothing
    written, in seconds (nothing is built or compiled)."""
    rc, text, _, wall = _cli_under_limit(["run", "ring", "--n", n, "--duration", "0.2", "--no-plots", "--out",
                                          tmp_path / "r"], tmp_path, 4 * 10**9, timeout=60)
    lines = text.strip().splitlines()
    assert rc == 2 and len(lines) == 1, text
    assert lines[0].startswith("error: --n: ") and "this process's limit (ulimit -v)" in lines[0], lines[0]
    assert f"more than the {(4e9 - _memory.UNRESIDENT) / 1e9:.3g} GB" in lines[0], lines[0]
    assert wall < 30 and list(tmp_path.iterdir()) == []


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ulimit -v is enforced on Linux")
def test_the_estimate_bounds_the_measured_peak_at_two_sizes_and_a_run_that_fits_runs(tmp_path):
    """Peak RSS of ``slung run ring --n N --duration 0.05 --no-plots --no-cache`` at n = 500 and
    2000, each in a fresh process under ``ulimit -v 8 GB`` (which both fit, so neither is refused
    and both end ok): the estimate is at least 0.9 and at most 1.35 times the measured peak
    (measured on the 2-core development host: 0.51 GB and 0.70 GB, estimates +23 % and +15 %; the
    model's fixed part was fitted to peaks about 60 MB higher, so it errs on the safe side)."""
    for n in (500, 2000):
        rc, text, peak, _ = _cli_under_limit(["run", "ring", "--n", n, "--duration", "0.05", "--no-plots", "--no-cache",
                                              "--quiet", "--out", tmp_path / f"r{n}"], tmp_path, 8 * 10**9)
        assert rc == 0, text
        assert (tmp_path / f"r{n}" / "trajectory.parquet").exists()
        est = _memory.estimate(slung.scenarios.get("ring", n).updated(**{"sim.duration": 0.05}))
        assert 0.9 * peak <= est <= 1.35 * peak, (n, est, peak)

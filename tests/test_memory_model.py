"""The memory model's terms that grow with the rows: a row group held on the host, and what the
Parquet writer keeps per column and row group. Both are linear in n for a given number of rows,
because a row group holds at least GROUP_ROWS rows however few a piece holds."""

from __future__ import annotations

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

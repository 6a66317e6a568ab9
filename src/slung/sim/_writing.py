"""Writing a run as it goes: its rows streamed to ``trajectory.parquet`` in row groups, then
``metrics.json`` and ``config.toml`` (:func:`write_run`, the command line's and
:func:`slung.simulate`'s ``out``)."""

from __future__ import annotations

import time
from pathlib import Path

import jax
import numpy as np

from .._result import TrajectoryWriter

#: The fewest rows of a row group that this module writes (the run's last one may hold
#: fewer): pieces with fewer rows are joined on the host first. Writing a row group costs about
#: 40 us per column whatever its rows (pyarrow, 10^5 columns: 3.9 s for 2 rows, 6.2 s for 26), a
#: row has about 60 n columns and a piece about 64 MiB / row bytes rows, so one group per piece
#: made a run's writing O(n^2) (n = 10^4: 13 rows a piece, some 15 s a group).
GROUP_ROWS = 64


def write_run(runner, outdir, *, progress=None, sink=None, keep_rows: bool = False):
    """Run ``runner`` (a :class:`slung.sim.Runner`) and write ``trajectory.parquet`` (streamed, a row group per chunk, pieces of
    fewer than :data:`GROUP_ROWS` rows joined into one group),
    ``metrics.json`` and ``config.toml`` into the existing directory ``outdir`` (the command line's
    and :func:`simulate`'s staging directory); returns the :class:`slung.Result`."""
    sc = runner.scenario
    outdir = Path(outdir)
    with TrajectoryWriter(outdir / "trajectory.parquet", sc) as writer:
        held = []  # pieces not yet written: a row group holds at least GROUP_ROWS rows (or the run's rest)

        def flush():
            if held:
                writer(held[0] if len(held) == 1 else
                       jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *held))
                held.clear()

        def both(log):
            held.append(log)
            if sum(len(h.t) for h in held) >= GROUP_ROWS:
                flush()
            if sink is not None:
                sink(log)

        result = runner.run(progress=progress, sink=both, keep_rows=bool(keep_rows))
        t0 = time.perf_counter()
        flush()
        result.wall_time += time.perf_counter() - t0  # the run's time includes its rows' writing, as streamed
    result.save(outdir, plots=False, trajectory=False)
    return result

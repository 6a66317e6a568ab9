"""Short runs share one compiled program: the piece length is rounded up to a shared one, and
the rows and metrics stay those of a piece of exactly the run's length, bit for bit."""

from __future__ import annotations

import numpy as np

import slung
from slung.sim import SHARED_CHUNKS, shared_chunk


def test_piece_lengths_are_shared():
    assert [shared_chunk(n) for n in (1, 13, 1000, 1001, 10_000, 10_001)] == [1000, 1000, 1000, 10_000, 10_000,
                                                                               20_000]
    assert SHARED_CHUNKS == (1000, 10_000)


def test_runs_of_different_durations_share_one_program_bit_for_bit():
    base = slung.scenarios.get("paper-smooth").updated(**{"load.mass": 0.2311})
    a = slung.Runner(base.updated(**{"sim.duration": 0.013}))
    b = slung.Runner(base.updated(**{"sim.duration": 0.029}))
    assert a.chunk == b.chunk == 1000 and b.compiled is a.compiled and b.compile_time == 0.0
    exact = slung.Runner(base.updated(**{"sim.duration": 0.029}), chunks=1)  # a piece of exactly 29 steps
    assert exact.chunk == 29 and exact.compiled is not b.compiled
    rb, re_ = b.run(), exact.run()
    assert rb.log.t.shape == (29,)
    for k, v in re_.columns().items():
        assert np.asarray(rb.columns()[k]).tobytes() == np.asarray(v).tobytes(), k
    assert rb.metrics["load_error"] == re_.metrics["load_error"]

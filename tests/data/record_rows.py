"""Record the reference rows the bit-for-bit tests compare with:

    SLUNG_XLA_DEFAULTS=0 python tests/data/record_rows.py

writes ``tests/data/rows_reference.npz``: the first 200 rows (every column, and the
certification signals as ``dist_*``) of ``paper-smooth`` and ``paper`` run for 0.2 s, without
slung's XLA loop option, as they were first recorded (on an Intel host). The tests compare them
to a rounding tolerance (``tests/_fixtures.py::rows_to_rounding``), so they hold on other hosts
and with slung's default options too. Re-record only for a change that is meant to alter results
beyond rounding, and say by how much in the commit (``rows_before_plugins.npz`` keeps the rows
of the first opened simulator). To check that a change moves nothing, record on your host
before it and compare bit for bit after it (see docs/reproducibility.md).
"""

import os
from pathlib import Path

os.environ.setdefault("SLUNG_XLA_DEFAULTS", "0")

import numpy as np  # noqa: E402

import slung  # noqa: E402

out = {}
for name in ("paper-smooth", "paper"):
    r = slung.simulate(slung.scenarios.get(name).updated(**{"sim.duration": 0.2}))
    for k, v in r.columns().items():
        out[f"{name}/{k}"] = np.asarray(v)[:200]
    for k, v in r.disturbances().items():
        out[f"{name}/dist_{k}"] = np.asarray(v)[:200]
np.savez_compressed(Path(__file__).with_name("rows_reference.npz"), **out)
print(f"{len(out)} arrays")

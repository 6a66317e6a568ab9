"""Monte Carlo and parameter sweeps: many trials of one base scenario, batched, in process or on Dask.

    >>> import slung
    >>> df = slung.sweep({"base": "paper-smooth", "trials": 2, "seed": 0,
    ...                   "set": {"sim.duration": 0.3},
    ...                   "random": {"load.mass": {"dist": "uniform", "low": 0.8, "high": 1.2,
    ...                                            "relative": True}}})  # doctest: +SKIP

See :func:`sweep` for the arguments, :mod:`slung.sweep._spec` for the spec, and the docs page
Sweeps (docs/sweeps.md) for the command line and the output directory.
"""

import sys as _sys
import types as _types

from ._execute import program_groups, program_key, run_group, run_part
from ._sampling import SampledTrial, trial
from ._spec import Random, Spec, load_spec
from ._summary import summarize, wilson
from ._sweep import sweep

EXAMPLE = '''\
# A sweep spec: run it with `slung sweep FILE.toml` (about a minute on two cores).
base = "paper-smooth"     # a built-in scenario (slung scenarios) or a scenario TOML path
trials = 8                # trials per grid point
seed = 1                  # trial k's random numbers come from (seed, k) alone
part_size = 16            # trials per part file; the unit of --resume (keep it when resuming)
tile = 32                 # lanes per vmap-ed program (default 64, faster for large sweeps; 1: each
                          # trial alone, as slung.simulate runs it)
certify = false           # true: each trial's certified load-error bound (slung.certify)

[set]                     # fixed changes to the base scenario (dotted config keys)
"sim.duration" = 2.0      # s
"sim.settle_time" = 1.0   # s

[grid]                    # every combination of these values (the Cartesian product)
"allocation.method" = ["paper", "min-norm"]
"load.mass" = [0.18, 0.225, 0.27]   # kg

[random]                  # drawn per trial; relative = true: the value is base * X
"team.mass" = { dist = "uniform", low = 0.9, high = 1.1, relative = true }  # per agent, +-10 %
# "load.velocity" = { dist = "normal", mean = 0.0, std = 0.05 }             # m/s, per component
# "gains.load.kp" = { dist = "lognormal", mean = 1.0, std = 0.1, relative = true }

[keep]
trajectories = "failed"   # none | failed | all: which trials keep their trajectory
every = 10                # keep every 10th control step

[success]                 # a trial succeeds with status ok and metric < threshold
metric = "load_error.all.max"   # m
threshold = 0.05                # m
'''

__all__ = ["EXAMPLE", "Random", "Spec", "SampledTrial", "load_spec", "program_groups", "program_key",
           "run_group", "run_part",
           "summarize", "sweep", "trial", "wilson"]


class _Package(_types.ModuleType):
    """``slung.sweep`` is this package (``slung.sweep.program_groups``, ``slung.sweep.Spec``), and
    calling it runs a sweep: ``slung.sweep(spec, out)`` is :func:`sweep`."""

    def __call__(self, *args, **kwargs):
        return sweep(*args, **kwargs)


_sys.modules[__name__].__class__ = _Package

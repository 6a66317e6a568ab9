"""slung: cooperative aerial transport of a cable-suspended load by n quadrotors.

Public API::

    import slung
    result = slung.run("paper-smooth")        # or a Scenario, or a path to a TOML file
    result.metrics["load_error"]; result.to_pandas(); result.plot()

Plug-ins: ``slung.simulate(sc, controller=..., allocation=..., reference=..., cables=...,
attitude=...)``, or register a name for scenario files with :func:`register_allocation`,
:func:`register_controller`, :func:`register_attitude` and :func:`register_cables`.

``import slung`` changes nothing in the process (no jax option, no ``XLA_FLAGS``, no jax
computation); slung's entry points establish float64 and slung's XLA options when first
called (see :mod:`slung._jaxsetup`).
"""

from ._api import run
from ._config import Scenario, load_scenario, validate_scenario
from .plugins import (
    register_allocation,
    register_attitude,
    register_cables,
    register_controller,
)
from ._result import Result, TrajectoryWriter
from ._load import LoadedResult, load
from .errors import ConfigError, PrecisionError
from .sim import STATUS, Acc, Log, Runner, build, simulate
from . import scenarios
from . import costs
from ._grad import Gradient, grad, rollout, value_and_grad
from . import sweep  # the package; calling it runs a sweep (slung.sweep(spec, out))
from . import _builtins  # noqa: F401  (registers the built-in plug-ins, in one place)

from ._version import __version__

__all__ = ["Acc", "ConfigError", "LoadedResult", "Log", "PrecisionError", "Result", "Runner", "STATUS", "Scenario",
           "TrajectoryWriter", "Gradient", "build", "costs", "grad", "load", "load_scenario", "register_allocation", "register_attitude",
           "register_cables", "register_controller", "rollout", "run", "scenarios", "simulate", "sweep", "validate_scenario",
           "value_and_grad"]

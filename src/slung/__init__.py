"""slung: cooperative aerial transport of a cable-suspended load by n quadrotors.

Public API::

    import slung
    result = slung.run("paper-smooth")        # or a Scenario, or a path to a TOML file
    result.metrics["load_error"]; result.to_pandas(); result.plot()

Plug-ins: ``slung.simulate(sc, controller=..., allocation=..., reference=..., cables=...,
attitude=...)``, or register a name for scenario files with :func:`register_allocation`,
:func:`register_controller`, :func:`register_attitude` and :func:`register_cables`.
"""

from . import _jaxsetup

_jaxsetup.configure()  # XLA flags must be in place before jax starts its backend

import jax as _jax  # noqa: E402

_jax.config.update("jax_enable_x64", True)

from ._api import run  # noqa: E402
from ._config import ConfigError, Scenario, load_scenario, validate_scenario  # noqa: E402
from ._registry import (  # noqa: E402
    register_allocation,
    register_attitude,
    register_cables,
    register_controller,
)
from ._result import Result, TrajectoryWriter  # noqa: E402
from .sim import STATUS, Acc, Log, Runner, build, simulate  # noqa: E402
from . import scenarios  # noqa: E402
from .sweep import sweep  # noqa: E402  (the function; the package is slung.sweep)
from . import allocation_qp as _allocation_qp  # noqa: E402,F401  (registers the qp and min-thrust allocations)

__version__ = "0.1.0"
__all__ = ["Acc", "ConfigError", "Log", "Result", "Runner", "STATUS", "Scenario", "TrajectoryWriter", "build",
           "load_scenario", "register_allocation", "register_attitude", "register_cables", "register_controller",
           "run", "scenarios", "simulate", "sweep", "validate_scenario"]

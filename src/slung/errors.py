"""The errors slung raises for input it cannot use.

Every one is a :class:`ValueError` whose message is one line that names the offending field or
argument first (``"sim.duration: must be > 0"``, ``"chunks: must be a positive integer"``); the
command line prints it as ``error: <message>`` and exits with status 2.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration that cannot be run. The message is one line and names the field."""


class PrecisionError(RuntimeError):
    """slung's float64 programs cannot run in this process: its jax already computes with
    ``jax_enable_x64`` off (see :func:`slung._jaxsetup.establish`). The message is one line."""


__all__ = ["ConfigError", "PrecisionError"]

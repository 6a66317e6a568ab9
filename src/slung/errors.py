"""The errors slung raises for input it cannot use.

Every one is a :class:`ValueError` whose message is one line that names the offending field or
argument first (``"sim.duration: must be > 0"``, ``"chunks: must be a positive integer"``); the
command line prints it as ``error: <message>`` and exits with status 2.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration that cannot be run. The message is one line and names the field."""


__all__ = ["ConfigError"]

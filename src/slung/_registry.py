"""Named plug-ins: one table per role feeds both the TOML names and the code.

``slung.register_allocation("mine", fn)`` (:mod:`slung.plugins`) makes
``allocation.method = "mine"`` valid in a scenario file, and :func:`slung.simulate` then uses
``fn``. The same holds for controllers (``controller.law``), attitude laws
(``gains.attitude.law``) and cable models (``sim.cables``). The tables hold plug-ins already
adapted to their role's base (:mod:`slung.plugins` checks and adapts them on the way in); the
built-in entries are registered in one place, :mod:`slung._builtins`. An unknown name is a
:class:`slung.ConfigError` that names the field and lists the choices. This module imports
nothing of slung but its errors, so that the configuration can consult it.
"""

from __future__ import annotations

from typing import Any

from .errors import ConfigError


class Registry:
    """A name -> plug-in table for one configuration field.

    Parameters
    ----------
    field : str
        The dotted scenario field whose values name the entries, e.g. ``"allocation.method"``.
    role : str
        The name of the role's base in :mod:`slung.plugins`, e.g. ``"Allocation"``.
    """

    def __init__(self, field: str, role: str):
        self.field = field
        self.role = role
        self._items: dict[str, Any] = {}

    def register(self, name: str, obj: Any, *, replace: bool = False) -> Any:
        """Add ``obj`` (already in its role, see :func:`slung.plugins.adapt`) under ``name``;
        returns ``obj``. A taken name needs ``replace=True``."""
        if not isinstance(name, str) or not name:
            raise ConfigError(f"{self.field}: a plug-in name must be a non-empty string")
        if name in self._items and not replace and self._items[name] != obj:
            raise ConfigError(f"{self.field}: '{name}' is already registered (pass replace=True)")
        self._items[name] = obj
        return obj

    def get(self, name: str) -> Any:
        """The plug-in registered as ``name``; a one-line :class:`ConfigError` otherwise.

        A name not registered yet makes the installed packages' plug-ins load (entry points of
        the group ``slung.plugins``, see :mod:`slung.plugins`) once, then is looked up again. A
        name ``"<package>:<plug-in>"`` whose package is not installed is an error naming it."""
        if isinstance(name, str) and name not in self._items and DISCOVER is not None:
            DISCOVER()
        try:
            return self._items[name]
        except (KeyError, TypeError):
            pass
        if isinstance(name, str) and ":" in name and MISSING is not None:
            problem = MISSING(name.split(":", 1)[0])
            if problem:
                raise ConfigError(f"{self.field}: '{name}' {problem}") from None
        raise ConfigError(f"{self.field}: unknown '{name}' (choose from {', '.join(self.names())})") from None

    def check(self, name: str) -> str:
        """``name`` if registered, else the one-line error (used by the scenario validation)."""
        self.get(name)
        return name

    def names(self) -> list[str]:
        """Registered names, in registration order."""
        return list(self._items)

    def __contains__(self, name) -> bool:
        return name in self._items


#: Set by :mod:`slung._builtins`: loads the installed packages' plug-ins (once), and says why a
#: package's plug-in is missing (None when the package is installed).
DISCOVER = None
MISSING = None

ALLOCATIONS = Registry("allocation.method", "Allocation")
CONTROLLERS = Registry("controller.law", "Controller")
ATTITUDE_LAWS = Registry("gains.attitude.law", "AttitudeLaw")
CABLE_MODELS = Registry("sim.cables", "CableModel")

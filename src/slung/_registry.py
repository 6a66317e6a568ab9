"""Named plug-ins: one table per role feeds both the TOML names and the code.

``register_allocation("mine", fn)`` makes ``allocation.method = "mine"`` valid in a scenario
file, and :func:`slung.simulate` then uses ``fn``. The same holds for controllers
(``controller.law``), attitude laws (``gains.attitude.law``) and cable models
(``sim.cables``). The built-in entries register themselves when their modules are imported,
which ``import slung`` does. An unknown name is a :class:`slung.ConfigError` that names the
field and lists the choices.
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
    """

    def __init__(self, field: str):
        self.field = field
        self._items: dict[str, Any] = {}

    def register(self, name: str, obj: Any, *, replace: bool = False) -> Any:
        """Add ``obj`` under ``name``; returns ``obj``. A taken name needs ``replace=True``."""
        if not isinstance(name, str) or not name:
            raise ConfigError(f"{self.field}: a plug-in name must be a non-empty string")
        if name in self._items and not replace and self._items[name] is not obj:
            raise ConfigError(f"{self.field}: '{name}' is already registered (pass replace=True)")
        self._items[name] = obj
        return obj

    def get(self, name: str) -> Any:
        """The plug-in registered as ``name``; a one-line :class:`ConfigError` otherwise."""
        try:
            return self._items[name]
        except (KeyError, TypeError):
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


ALLOCATIONS = Registry("allocation.method")
CONTROLLERS = Registry("controller.law")
ATTITUDE_LAWS = Registry("gains.attitude.law")
CABLE_MODELS = Registry("sim.cables")


def register_allocation(name: str, fn, *, replace: bool = False):
    """Register an allocation ``fn(F (3,), team) -> t (n, 3)`` as ``allocation.method = name``.

    See :mod:`slung.allocation` for the contract (sum of rows equals F, smooth in F)."""
    return ALLOCATIONS.register(name, fn, replace=replace)


def register_controller(name: str, controller, *, replace: bool = False):
    """Register a controller as ``controller.law = name``.

    ``controller(t, state, ref, params, memory) -> (Inputs, memory, ControlOut)``; see
    :mod:`slung.control` for the protocol and its optional ``init`` and ``specialise`` hooks."""
    return CONTROLLERS.register(name, controller, replace=replace)


def register_attitude(name: str, law, *, replace: bool = False):
    """Register an attitude law as ``gains.attitude.law = name``.

    ``law(q (n,4), w (n,3), q_d (n,4), w_d (n,3), dw_d (n,3), J (n,3), gains) -> tau (n,3)`` N m;
    see :func:`slung.control.quaternion_attitude`."""
    return ATTITUDE_LAWS.register(name, law, replace=replace)


def register_cables(name: str, model, *, replace: bool = False):
    """Register a cable model (see :class:`slung.dynamics.CableModel`) as ``sim.cables = name``."""
    return CABLE_MODELS.register(name, model, replace=replace)

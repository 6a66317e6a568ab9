"""The built-in plug-ins, registered here and only here (``import slung`` imports this module);
installed packages' plug-ins load through entry points when a name is first not found."""

from __future__ import annotations

from . import _registry, allocation, control, dynamics
from ._registry import ALLOCATIONS, ATTITUDE_LAWS, CABLE_MODELS, CONTROLLERS
from .plugins import Allocation, AttitudeLaw, CableModel, Controller, adapt, discover_entry_points, missing_package

BUILTINS = (
    (CABLE_MODELS, CableModel, {"pull-only": dynamics.PULL_ONLY, "rigid": dynamics.RIGID}),
    (CONTROLLERS, Controller, {"paper": control.PAPER, "geometric": control.GEOMETRIC, "pose": control.POSE,
                               "geometric-rigid": control.RIGID_GEOMETRIC}),
    (ATTITUDE_LAWS, AttitudeLaw, {"quaternion": control.QUATERNION, "so3": control.SO3}),
    (ALLOCATIONS, Allocation, {**allocation.METHODS, "qp": allocation.QP, "min-thrust": allocation.MIN_THRUST}),
)

for _table, _base, _entries in BUILTINS:
    for _name, _obj in _entries.items():
        _table.register(_name, adapt(_obj, _base, _table.field))

_registry.DISCOVER = discover_entry_points
_registry.MISSING = missing_package

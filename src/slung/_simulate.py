"""Older import path of the simulator, kept for code that imports it; see :mod:`slung.sim`."""

from .sim import *  # noqa: F401,F403
from .sim import __all__  # noqa: F401
from .sim._build import carry0 as _carry0  # noqa: F401
from .sim._program import _LAYOUTS, _PROGRAMS, _compiled  # noqa: F401

"""Plant: rigid-body quadrotors, a point-mass or rigid-body load and pull-only cables."""

from ._cables import PULL_ONLY, RIGID, CableModel, PullOnly, Rigid, apply_M, pivot_lcp, solve_active, solve_lcp
from . import _rigid as rigid_body  # the rigid-body load (BodyState, BodyParams, step, ...)
from ._cables import _solve3 as solve3x3  # C z = y for one 3 x 3 C, by the adjugate (the allocations use it)
from ._plant import (
    Inputs,
    Params,
    State,
    StepInfo,
    at_length,
    energy,
    geometry,
    impulse,
    inputs,
    momentum,
    project,
    rk4,
    settle,
    step,
    tensions,
    vector_field,
)
from ._rigid import BodyParams, BodyState

__all__ = [
    "BodyParams", "BodyState", "CableModel", "PULL_ONLY", "PullOnly", "RIGID", "Rigid", "Inputs", "Params", "State", "StepInfo", "apply_M", "at_length", "energy", "geometry",
    "impulse", "inputs", "momentum", "pivot_lcp", "project", "rigid_body", "rk4", "settle", "solve3x3", "solve_active", "solve_lcp", "step",
    "tensions", "vector_field",
]

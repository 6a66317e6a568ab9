"""Controllers. The paper's hierarchical controller is the built-in one."""

from ._hierarchical import (
    Aux,
    ControlParams,
    Gains,
    Memory,
    attitude_torque,
    desired_attitude,
    desired_rate,
    make_controller,
    zero_memory,
)

__all__ = [
    "Aux", "ControlParams", "Gains", "Memory", "attitude_torque", "desired_attitude",
    "desired_rate", "make_controller", "zero_memory",
]

"""Real-world effects: wind and turbulence, drag, rotor limits and motor lag, sensing, faults.

Each model is a pure JAX function of pytrees (jit- and vmap-able, no Python branch per step);
:class:`World` assembles the ones a scenario turns on into the stage the simulator runs
before and after the plant step. Every effect is off by default.
"""

from ._actuators import (
    RotorParams,
    allocation_matrix,
    at_limit,
    mix,
    motor_step,
    rotor_params,
    rotor_positions,
    wrench,
)
from ._aero import AeroParams, load_drag, uav_drag
from ._config import Actuators, Aero, Fault, Gust, Sensors, Wind
from ._faults import FaultParams, cable_lengths, fault_params, masks
from ._model import controller_plant
from ._report import columns, recovery
from ._sensors import SensorParams, buffer_init, delay, measure, small_rotation
from ._stage import SenseContext, World, WorldParams, WorldState, enabled
from ._wind import (
    WindParams,
    airspeed,
    discretize,
    dryden_psd,
    filters,
    gusts,
    preset,
    turbulence_init,
    turbulence_record,
    turbulence_step,
    wind,
    wind_params,
)

__all__ = [
    "Actuators", "Aero", "AeroParams", "SenseContext", "Fault", "FaultParams", "Gust", "RotorParams", "SensorParams",
    "Sensors", "Wind", "WindParams", "World", "WorldParams", "WorldState", "airspeed", "allocation_matrix",
    "at_limit", "buffer_init", "cable_lengths", "columns", "controller_plant", "delay", "discretize", "dryden_psd", "enabled", "fault_params",
    "filters", "gusts", "load_drag", "masks", "measure", "mix", "motor_step", "preset", "recovery", "rotor_params",
    "rotor_positions", "small_rotation", "turbulence_init", "turbulence_record", "turbulence_step", "uav_drag",
    "wind", "wind_params", "wrench",
]

"""Controllers. The paper's hierarchical controller is the built-in one (``controller.law = "paper"``).

A controller is ``controller(t, state, ref, params, memory) -> (Inputs, memory, ControlOut)``;
an attitude law is ``law(q, w, q_d, w_d, dw_d, J, gains) -> tau``. Register your own with
:func:`slung.register_controller` and :func:`slung.register_attitude`, or pass them to
:func:`slung.simulate`. See :mod:`slung.control._hierarchical` for the protocol.
"""

from ._hierarchical import (
    PAPER,
    QUATERNION,
    Allocated,
    ControlOut,
    ControlParams,
    Gains,
    Hierarchical,
    LoadOut,
    Memory,
    PaperSignals,
    QuaternionAttitude,
    UavOut,
    allocation_layer,
    attitude_torque,
    desired_attitude,
    desired_rate,
    load_law,
    paper_params,
    uav_law,
    zero_memory,
)
from ._geometric import GEOMETRIC, Geometric, GeometricGains, GeometricMemory, GeometricParams, GeometricSignals
from ._rigid_geometric import (RIGID_GEOMETRIC, RigidGeometric, RigidGeometricGains, RigidGeometricParams,
                               RigidGeometricSignals, grasp_pinv, rigid_geometric_params)
from ._pose import POSE, Pose, PoseParams, PoseSignals, wrench_allocation, yaw_profile
from ._so3 import SO3, SO3Attitude, SO3Gains, attitude_errors, error_function, so3_torque

__all__ = [
    "Allocated", "ControlOut", "ControlParams", "Gains", "Hierarchical", "LoadOut", "Memory", "PAPER",
    "PaperSignals", "QUATERNION", "QuaternionAttitude", "UavOut", "allocation_layer", "attitude_torque",
    "desired_attitude", "desired_rate", "load_law", "paper_params", "uav_law", "zero_memory",
    "GEOMETRIC", "Geometric", "GeometricGains", "GeometricMemory", "GeometricParams", "GeometricSignals",
    "RIGID_GEOMETRIC", "RigidGeometric", "RigidGeometricGains", "RigidGeometricParams", "RigidGeometricSignals",
    "grasp_pinv", "rigid_geometric_params",
    "POSE", "Pose", "PoseParams", "PoseSignals", "wrench_allocation", "yaw_profile",
    "SO3", "SO3Attitude", "SO3Gains", "attitude_errors", "error_function", "so3_torque",
]

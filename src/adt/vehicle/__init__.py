"""Vehicle models: parameters, kinematic family, the dynamic truck, sensors and tracks."""

from adt.vehicle.kinematic import (
    INPUT_NAMES,
    NU,
    NX,
    STATE_NAMES,
    articulation_for_curvature,
    slip_jacobians,
    slip_rhs,
    slip_sideslip_partials,
    turning_radius,
    yaw_rate,
)
from adt.vehicle.params import GRAVITY, GroundParams, KinematicParams, VehicleParams

__all__ = [
    "GRAVITY",
    "INPUT_NAMES",
    "NU",
    "NX",
    "STATE_NAMES",
    "GroundParams",
    "KinematicParams",
    "VehicleParams",
    "articulation_for_curvature",
    "slip_jacobians",
    "slip_rhs",
    "slip_sideslip_partials",
    "turning_radius",
    "yaw_rate",
]

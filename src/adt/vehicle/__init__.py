"""Vehicle models: parameters, kinematic family, the dynamic truck, sensors and tracks."""

from adt.vehicle.kinematic import (
    INPUT_NAMES,
    NU,
    NX,
    STATE_NAMES,
    GrayBoxModel,
    KinematicModel,
    KinematicSlipModel,
    SideslipFunction,
    VehicleModel,
    articulation_for_curvature,
    slip_jacobians,
    slip_rhs,
    turning_radius,
)
from adt.vehicle.params import GRAVITY, GroundParams, KinematicParams, VehicleParams

__all__ = [
    "GRAVITY",
    "INPUT_NAMES",
    "NU",
    "NX",
    "STATE_NAMES",
    "GrayBoxModel",
    "GroundParams",
    "KinematicModel",
    "KinematicParams",
    "KinematicSlipModel",
    "SideslipFunction",
    "VehicleModel",
    "VehicleParams",
    "articulation_for_curvature",
    "slip_jacobians",
    "slip_rhs",
    "turning_radius",
]

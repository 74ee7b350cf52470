"""adt.vehicle: the truck. Parameters (Table I), the kinematic family of eq. (1)/(2) with its
Jacobians and their compiled twin (:mod:`~adt.vehicle.kinematic_compiled`), and the dynamic
truck (the simulated plant).

Public names are loaded on first use (importing one submodule stays cheap).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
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
    from adt.vehicle.kinematic_compiled import (
        kinematic_rows_into,
        slip_linearise_into,
        slip_rhs_into,
        yaw_rate_terms,
    )
    from adt.vehicle.params import GRAVITY, GroundParams, KinematicParams, VehicleParams
    from adt.vehicle.truck import DynamicTruck

_EXPORTS = {
    "DynamicTruck": "adt.vehicle.truck",
    "GRAVITY": "adt.vehicle.params",
    "GroundParams": "adt.vehicle.params",
    "INPUT_NAMES": "adt.vehicle.kinematic",
    "KinematicParams": "adt.vehicle.params",
    "NU": "adt.vehicle.kinematic",
    "NX": "adt.vehicle.kinematic",
    "STATE_NAMES": "adt.vehicle.kinematic",
    "VehicleParams": "adt.vehicle.params",
    "articulation_for_curvature": "adt.vehicle.kinematic",
    "kinematic_rows_into": "adt.vehicle.kinematic_compiled",
    "slip_jacobians": "adt.vehicle.kinematic",
    "slip_linearise_into": "adt.vehicle.kinematic_compiled",
    "slip_rhs": "adt.vehicle.kinematic",
    "slip_rhs_into": "adt.vehicle.kinematic_compiled",
    "slip_sideslip_partials": "adt.vehicle.kinematic",
    "turning_radius": "adt.vehicle.kinematic",
    "yaw_rate": "adt.vehicle.kinematic",
    "yaw_rate_terms": "adt.vehicle.kinematic_compiled",
}

__all__ = [
    "GRAVITY",
    "INPUT_NAMES",
    "NU",
    "NX",
    "STATE_NAMES",
    "DynamicTruck",
    "GroundParams",
    "KinematicParams",
    "VehicleParams",
    "articulation_for_curvature",
    "kinematic_rows_into",
    "slip_jacobians",
    "slip_linearise_into",
    "slip_rhs",
    "slip_rhs_into",
    "slip_sideslip_partials",
    "turning_radius",
    "yaw_rate",
    "yaw_rate_terms",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)

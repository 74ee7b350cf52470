"""adt.controller: prediction models (kinematic, kinematic-slip, gray-box), the LTV-MPC with
its OSQP problem, delay compensation and the cautious variant. The closed loop that judges
it is :mod:`adt.evaluation`. Never imports torch or ``adt.gp_training``.

Public names are loaded on first use (importing one submodule stays cheap).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.controller.models import SideslipModel
    from adt.controller.mpc import LtvMpc, make_model
    from adt.controller.reference import TrackLike, TrackReference
    from adt.controller.settings import ControllerName, MpcSettings

_EXPORTS = {
    "ControllerName": "adt.controller.settings",
    "LtvMpc": "adt.controller.mpc",
    "MpcSettings": "adt.controller.settings",
    "SideslipModel": "adt.controller.models",
    "TrackLike": "adt.controller.reference",
    "TrackReference": "adt.controller.reference",
    "make_model": "adt.controller.mpc",
}

__all__ = [
    "ControllerName",
    "LtvMpc",
    "MpcSettings",
    "SideslipModel",
    "TrackLike",
    "TrackReference",
    "make_model",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)

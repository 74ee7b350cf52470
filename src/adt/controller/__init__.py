"""adt.controller: prediction models (kinematic, kinematic-slip, gray-box), the LTV-MPC with
its OSQP problem, delay compensation and the cautious variant. The closed loop that judges
it is :mod:`adt.evaluation`. Never imports torch or ``adt.gp_training``.

Public names are loaded on first use (importing one submodule stays cheap).
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from adt.controller.mpc import LtvMpc, make_model
    from adt.controller.settings import MpcSettings

_EXPORTS = {
    "LtvMpc": "adt.controller.mpc",
    "MpcSettings": "adt.controller.settings",
    "make_model": "adt.controller.mpc",
}

__all__ = [
    "LtvMpc",
    "MpcSettings",
    "make_model",
]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__

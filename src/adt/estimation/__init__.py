"""adt.estimation: the EKF, one home for ingestion (EKF + RTS) and the closed loop.

:mod:`~adt.estimation.settings` (noise, gates), :mod:`~adt.estimation.models` (process and
sensor models, noise vectors), :mod:`~adt.estimation.equations` (predict and update in
numpy), :mod:`~adt.estimation.compiled` (their compiled twins, the segment loop and the RTS
recursion), :mod:`~adt.estimation.filter` (the segment EKF, three backends),
:mod:`~adt.estimation.smoother` (RTS), :mod:`~adt.estimation.online` (the online EKF) and
:mod:`~adt.estimation.fixed_lag` (the online EKF with a fixed-lag smoother).
It knows no files, no MPC and no pipeline.

Public names are loaded on first use, so importing one submodule stays cheap.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "EkfSettings": "adt.estimation.settings",
    "Measurements": "adt.estimation.filter",
    "EkfTrace": "adt.estimation.filter",
    "run_ekf": "adt.estimation.filter",
    "rts_smooth": "adt.estimation.smoother",
    "OnlineEkf": "adt.estimation.online",
    "FixedLagEkf": "adt.estimation.fixed_lag",
    "SENSORS": "adt.estimation.models",
    "STATE_NAMES": "adt.estimation.models",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'adt.estimation' has no attribute {name!r}")

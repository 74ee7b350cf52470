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

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.estimation.filter import EkfTrace, Measurements, run_ekf
    from adt.estimation.fixed_lag import FixedLagEkf
    from adt.estimation.models import ALPHA, PSI, SENSORS, STATE_NAMES
    from adt.estimation.online import OnlineEkf
    from adt.estimation.settings import EkfSettings
    from adt.estimation.smoother import rts_smooth

_EXPORTS = {
    "ALPHA": "adt.estimation.models",
    "EkfSettings": "adt.estimation.settings",
    "EkfTrace": "adt.estimation.filter",
    "FixedLagEkf": "adt.estimation.fixed_lag",
    "Measurements": "adt.estimation.filter",
    "OnlineEkf": "adt.estimation.online",
    "PSI": "adt.estimation.models",
    "SENSORS": "adt.estimation.models",
    "STATE_NAMES": "adt.estimation.models",
    "rts_smooth": "adt.estimation.smoother",
    "run_ekf": "adt.estimation.filter",
}

__all__ = [
    "ALPHA",
    "PSI",
    "SENSORS",
    "STATE_NAMES",
    "EkfSettings",
    "EkfTrace",
    "FixedLagEkf",
    "Measurements",
    "OnlineEkf",
    "rts_smooth",
    "run_ekf",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)

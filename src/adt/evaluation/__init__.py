"""adt.evaluation: the controllers judged in closed loop on the dynamic truck.

:func:`~adt.evaluation.evaluate.evaluate` runs the MPCs of :mod:`adt.controller` against
the plant (:mod:`~adt.evaluation.plant`) with truth or EKF feedback
(:mod:`~adt.evaluation.ekf_feedback`, optionally adapting online:
:mod:`~adt.evaluation.adapting_feedback`), scores them (:mod:`~adt.evaluation.metrics`) and
writes reports (:mod:`~adt.evaluation.report`, :mod:`~adt.evaluation.foxglove_log`).
Never imports torch or ``adt.gp_training``.

Public names are loaded on first use (importing one submodule stays cheap).
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from adt.evaluation.evaluate import CONTROLLERS, EvaluationResult, evaluate
    from adt.evaluation.foxglove_log import write_closed_loop_mcap
    from adt.evaluation.metrics import ControllerMetrics
    from adt.evaluation.report import write_report
    from adt.evaluation.settings import ClosedLoopSettings

_EXPORTS = {
    "CONTROLLERS": "adt.evaluation.evaluate",
    "ClosedLoopSettings": "adt.evaluation.settings",
    "ControllerMetrics": "adt.evaluation.metrics",
    "EvaluationResult": "adt.evaluation.evaluate",
    "evaluate": "adt.evaluation.evaluate",
    "write_closed_loop_mcap": "adt.evaluation.foxglove_log",
    "write_report": "adt.evaluation.report",
}

__all__ = [
    "CONTROLLERS",
    "ClosedLoopSettings",
    "ControllerMetrics",
    "EvaluationResult",
    "evaluate",
    "write_closed_loop_mcap",
    "write_report",
]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__

"""adt.evaluation: the controllers judged in closed loop on the dynamic truck.

:func:`~adt.evaluation.comparison.evaluate` runs the MPCs of :mod:`adt.controller` against
the plant (:mod:`~adt.evaluation.plant`) with truth or EKF feedback
(:mod:`~adt.evaluation.ekf_feedback`, optionally adapting online:
:mod:`~adt.evaluation.adapting_feedback`), scores them (:mod:`~adt.evaluation.metrics`) and
writes reports (:mod:`~adt.evaluation.report`, :mod:`~adt.evaluation.foxglove_log`).
Never imports torch or ``adt.gp_training``.

Public names are loaded on first use (importing one submodule stays cheap).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.evaluation.adapting_feedback import AdaptingFeedback
    from adt.evaluation.closed_loop import run_closed_loop
    from adt.evaluation.comparison import CONTROLLERS, EvaluationResult, evaluate
    from adt.evaluation.ekf_feedback import EkfFeedback
    from adt.evaluation.foxglove_log import write_closed_loop_mcap
    from adt.evaluation.metrics import ControllerMetrics
    from adt.evaluation.report import (
        REPORT_LEGEND,
        SUMMARY_COLUMNS,
        check_report_dir,
        summary_rows,
        write_report,
    )
    from adt.evaluation.settings import ClosedLoopSettings

_EXPORTS = {
    "AdaptingFeedback": "adt.evaluation.adapting_feedback",
    "CONTROLLERS": "adt.evaluation.comparison",
    "ClosedLoopSettings": "adt.evaluation.settings",
    "ControllerMetrics": "adt.evaluation.metrics",
    "EkfFeedback": "adt.evaluation.ekf_feedback",
    "EvaluationResult": "adt.evaluation.comparison",
    "REPORT_LEGEND": "adt.evaluation.report",
    "SUMMARY_COLUMNS": "adt.evaluation.report",
    "check_report_dir": "adt.evaluation.report",
    "evaluate": "adt.evaluation.comparison",
    "run_closed_loop": "adt.evaluation.closed_loop",
    "summary_rows": "adt.evaluation.report",
    "write_closed_loop_mcap": "adt.evaluation.foxglove_log",
    "write_report": "adt.evaluation.report",
}

__all__ = [
    "CONTROLLERS",
    "REPORT_LEGEND",
    "SUMMARY_COLUMNS",
    "AdaptingFeedback",
    "ClosedLoopSettings",
    "ControllerMetrics",
    "EkfFeedback",
    "EvaluationResult",
    "check_report_dir",
    "evaluate",
    "run_closed_loop",
    "summary_rows",
    "write_closed_loop_mcap",
    "write_report",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)

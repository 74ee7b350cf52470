"""adt.controller: prediction models, the LTV-MPC with OSQP, closed-loop evaluation on the
dynamic truck, and reports. Never imports torch or ``adt.gp_training``."""

from adt.controller.evaluate import CONTROLLERS, EvaluationResult, evaluate
from adt.controller.mpc import LtvMpc
from adt.controller.report import write_report
from adt.controller.settings import ClosedLoopSettings, MpcSettings

__all__ = [
    "CONTROLLERS",
    "ClosedLoopSettings",
    "EvaluationResult",
    "LtvMpc",
    "MpcSettings",
    "evaluate",
    "write_report",
]

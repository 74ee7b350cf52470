"""adt.controller: the sideslip runtime (numpy), the LTV-MPC with OSQP, closed-loop
evaluation on the dynamic truck, and reports. Never imports torch."""

from adt.controller.evaluate import CONTROLLERS, EvaluationResult, evaluate
from adt.controller.mpc import LtvMpc
from adt.controller.report import write_report
from adt.controller.settings import ClosedLoopSettings, MpcSettings
from adt.controller.sideslip import SideslipRuntime

__all__ = [
    "CONTROLLERS",
    "ClosedLoopSettings",
    "EvaluationResult",
    "LtvMpc",
    "MpcSettings",
    "SideslipRuntime",
    "evaluate",
    "write_report",
]

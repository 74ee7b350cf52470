"""adt.workflows: orchestration across packages. Training with registration, retraining for a
site with its gate, the closed-loop evaluation run, the demo, the sweep, the MLflow export;
the executor seam (the local pool, Ray) and the fleet jobs on it.

Only ``service`` and ``cli`` import it; ``cli`` calls one function here per command.
Public names are loaded on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.workflows.demo import run_demo
    from adt.workflows.evaluation_run import (
        EvaluationOutcome,
        EvaluationRequest,
        Feedback,
        run_evaluation,
    )
    from adt.workflows.executor import executor_for, make_executor
    from adt.workflows.fleet import (
        SiteRetrainTask,
        data_by_site,
        retrain_site,
        retrain_sites,
        site_failure,
    )
    from adt.workflows.mlflow_export import export_to_mlflow
    from adt.workflows.registration import train_and_register
    from adt.workflows.retrain import finish_retrain, site_alias
    from adt.workflows.sweep import plan_sweep, resolve_models, run_sweep

_EXPORTS = {
    "EvaluationOutcome": "adt.workflows.evaluation_run",
    "EvaluationRequest": "adt.workflows.evaluation_run",
    "Feedback": "adt.workflows.evaluation_run",
    "SiteRetrainTask": "adt.workflows.fleet",
    "data_by_site": "adt.workflows.fleet",
    "executor_for": "adt.workflows.executor",
    "export_to_mlflow": "adt.workflows.mlflow_export",
    "finish_retrain": "adt.workflows.retrain",
    "make_executor": "adt.workflows.executor",
    "plan_sweep": "adt.workflows.sweep",
    "resolve_models": "adt.workflows.sweep",
    "retrain_site": "adt.workflows.fleet",
    "retrain_sites": "adt.workflows.fleet",
    "run_demo": "adt.workflows.demo",
    "run_evaluation": "adt.workflows.evaluation_run",
    "run_sweep": "adt.workflows.sweep",
    "site_alias": "adt.workflows.retrain",
    "site_failure": "adt.workflows.fleet",
    "train_and_register": "adt.workflows.registration",
}

__all__ = [
    "EvaluationOutcome",
    "EvaluationRequest",
    "Feedback",
    "SiteRetrainTask",
    "data_by_site",
    "executor_for",
    "export_to_mlflow",
    "finish_retrain",
    "make_executor",
    "plan_sweep",
    "resolve_models",
    "retrain_site",
    "retrain_sites",
    "run_demo",
    "run_evaluation",
    "run_sweep",
    "site_alias",
    "site_failure",
    "train_and_register",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)

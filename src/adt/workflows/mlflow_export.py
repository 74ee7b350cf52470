"""``adt models export --mlflow``: a registry version into an MLflow Model Registry.

The version becomes an MLflow run (hyperparameters and settings as params, validation
metrics as metrics, dataset ids, site, adt version, git commit and artifact sha256s as tags)
with a pyfunc model (:mod:`adt.workflows.mlflow_pyfunc`, logged as code: nothing pickled)
whose artifacts are the kernel files, registered under ``name``. Needs the ``mlflow`` extra.
"""

from __future__ import annotations

import contextlib
import math
import tempfile
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from adt.errors import AdtError, ConfigError
from adt.registry import ModelVersion, Registry
from adt.sideslip import JSON_NAME, NPZ_NAME

#: Default name in the MLflow Model Registry.
DEFAULT_NAME = "adt-sideslip"
#: MLflow's limit on a param's value.
_PARAM_CHARS = 6000


class MlflowExport(BaseModel):
    """Where a version went in MLflow."""

    version: str
    name: str
    mlflow_version: str
    run_id: str
    model_uri: str
    tracking_uri: str


def _flat(prefix: str, value: Any, out: dict[str, str]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flat(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out[prefix] = str(value)[:_PARAM_CHARS]


def describe(version: ModelVersion, source: str) -> tuple[dict[str, str], dict[str, float],
                                                           dict[str, str]]:
    """(params, metrics, tags) of a version as MLflow records them."""
    meta = version.metadata
    params: dict[str, str] = {"method": meta.method, "labels": meta.labels}
    _flat("hyper", meta.hyperparameters, params)
    _flat("settings", meta.extra.get("settings", {}), params)
    metrics = {k: float(v) for k, v in meta.validation_metrics.items() if math.isfinite(v)}
    tags = {
        "adt.version": version.name,
        "adt.registry": source,
        "adt.package_version": meta.package_version,
        "adt.git_commit": meta.git_commit or "unknown",
        "adt.site": meta.site or "",
        "adt.created_at": meta.created_at.isoformat(),
        "adt.dataset_ids": ",".join(meta.dataset_ids),
        **{f"adt.dataset.{i}": d for i, d in enumerate(meta.dataset_ids)},
        **{f"adt.sha256.{name}": digest for name, digest in version.files.items()},
    }
    if meta.parent_version is not None:
        tags["adt.parent_version"] = f"v{meta.parent_version}"
    return params, metrics, tags


def export_to_mlflow(registry: Registry, ref: str, tracking_uri: str,
                     name: str = DEFAULT_NAME) -> MlflowExport:
    """Register version ``ref`` of ``registry`` in the MLflow Model Registry at
    ``tracking_uri`` under ``name``; the kernel bytes are sha256-checked on the way."""
    try:
        import mlflow
        import mlflow.pyfunc
    except ImportError:
        raise AdtError("the MLflow export needs mlflow: pip install 'adt[mlflow]'") from None
    if not name or len(name) > 200 or "\n" in name or "/" in name:
        raise ConfigError(f"invalid MLflow model name {name!r}")
    version = registry.resolve(ref)
    params, metrics, tags = describe(version, registry.location)
    code = Path(__file__).with_name("mlflow_pyfunc.py")
    previous = mlflow.get_tracking_uri()
    with tempfile.TemporaryDirectory(prefix="adt-mlflow-") as tmp:
        artifacts = {}
        for key, file_name in (("kernel_npz", NPZ_NAME), ("kernel_json", JSON_NAME)):
            path = Path(tmp) / file_name
            path.write_bytes(registry.read(version, file_name))
            artifacts[key] = str(path)
        try:
            mlflow.set_tracking_uri(tracking_uri)
            mlflow.set_experiment("adt")
            with mlflow.start_run(run_name=f"adt {version.name}") as run:
                mlflow.log_params(params)
                if metrics:
                    mlflow.log_metrics(metrics)
                mlflow.set_tags(tags)
                with contextlib.redirect_stdout(None):
                    info = mlflow.pyfunc.log_model(
                        name="model", python_model=str(code), artifacts=artifacts,
                        registered_model_name=name, tags=tags)
            run_id = run.info.run_id
        except mlflow.exceptions.MlflowException as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise AdtError(f"MLflow at {tracking_uri} refused the export: {first}") from None
        finally:
            mlflow.set_tracking_uri(previous)
    return MlflowExport(version=version.name, name=name,
                        mlflow_version=str(info.registered_model_version), run_id=run_id,
                        model_uri=f"models:/{name}/{info.registered_model_version}",
                        tracking_uri=tracking_uri)

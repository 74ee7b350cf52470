"""``adt models export --mlflow``: a registry version into an MLflow Model Registry.

The version becomes an MLflow run (hyperparameters and settings as params, validation
metrics as metrics, dataset ids, site, adt version, git commit and artifact sha256s as tags)
with a pyfunc model (:mod:`adt.workflows.mlflow_pyfunc`, logged as code: nothing pickled)
registered under ``name``. The model carries what it needs to run where adt is not
installed: the kernel files as artifacts, and a copy of the numpy runtime (``adt/sideslip/``
and the few modules it imports: :data:`RUNTIME_FILES`) in its ``code`` folder, which MLflow
puts on ``sys.path`` when it loads the model. Its requirements are what that code imports
(mlflow, numpy, pandas); its signature and input example name the columns with their units.

The export is idempotent: a version already exported under ``name`` (same adt version, same
kernel sha256s) is found by its tags and reused, not registered again. The adt aliases of the
version become MLflow aliases of its model version, and an MLflow alias named like an adt
alias that adt has since moved to another version is taken off it. Needs the ``mlflow`` extra.
"""

from __future__ import annotations

import contextlib
import math
import re
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from adt.errors import AdtError, ConfigError, first_line
from adt.registry import ModelVersion, Registry
from adt.sideslip import JSON_NAME, NPZ_NAME, SideslipRuntime

#: Default name in the MLflow Model Registry.
DEFAULT_NAME = "adt-sideslip"
#: What to install for the export.
INSTALL_HINT = "pip install 'adt-graybox[mlflow]'"
#: The model's input columns (phi [rad], omega [rad/s], vx [m/s]) and outputs (alpha and its
#: calibrated std [rad]): the same as :mod:`adt.workflows.mlflow_pyfunc`'s.
INPUTS = ("phi_rad", "omega_rad_s", "vx_m_s")
OUTPUTS = ("alpha_rad", "alpha_std_rad")
#: The requirements of the logged model besides mlflow itself: what its code imports.
REQUIREMENTS = ("numpy>=1.26", "pandas>=2")
#: The files of adt that travel with the model (relative to the ``adt`` package): the numpy
#: runtime and what it imports. ``tests/workflows/test_mlflow_export.py`` loads the model
#: where adt cannot be imported.
RUNTIME_FILES = ("__init__.py", "errors.py", "atomic.py", "numeric.py", "lazy.py",
                 "http_transport.py", "registry/__init__.py", "registry/layout.py",
                 "sideslip/*.py")
#: MLflow's limit on a param's value.
_PARAM_CHARS = 6000
#: What MLflow accepts as an alias (alphanumerics, '_', '-'; not 'latest', not v<N>).
_MLFLOW_ALIAS = re.compile(r"[A-Za-z0-9_\-]+")


class MlflowExport(BaseModel):
    """Where a version went in MLflow."""

    adt_version: str
    """the adt registry version exported (``v3``)"""
    registered_model: str
    """the registered model's name in MLflow"""
    model_version: int
    """the MLflow model version that holds it"""
    model_uri: str
    """``models:/<registered_model>/<model_version>``"""
    run_id: str
    """the MLflow run that logged it"""
    tracking_uri: str
    aliases: list[str]
    """the MLflow aliases on the model version after the export (sorted)"""
    aliases_not_set: dict[str, str]
    """adt aliases of the version that MLflow cannot name, and why"""
    aliases_removed: list[str]
    """MLflow aliases taken off the model version because adt moved them elsewhere"""
    reused: bool
    """True if the version was exported before and that model version was reused"""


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


def identity_tags(version: ModelVersion) -> dict[str, str]:
    """The tags of an MLflow model version that say which adt model it holds: the version and
    the sha256 of each kernel file (an export looks for them to reuse the model version)."""
    return {"adt.version": version.name,
            **{f"adt.sha256.{n}": version.files[n] for n in (NPZ_NAME, JSON_NAME)}}


def copy_runtime(dest: Path) -> Path:
    """Copy the numpy runtime (:data:`RUNTIME_FILES`) to ``dest/adt``; that folder."""
    package = Path(__file__).resolve().parents[1]
    out = dest / "adt"
    for pattern in RUNTIME_FILES:
        for src in sorted(package.glob(pattern)):
            target = out / src.relative_to(package)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, target)
    return out


def mlflow_alias_problem(alias: str) -> str | None:
    """Why MLflow cannot hold the adt alias ``alias`` as it is, or None if it can."""
    if _MLFLOW_ALIAS.fullmatch(alias) is None:
        return "MLflow aliases may hold only letters, digits, '_' and '-'"
    if alias.lower() == "latest":
        return "MLflow reserves the alias 'latest'"
    return None


def _input_example(runtime: SideslipRuntime) -> Any:
    """Two rows inside the kernel's training box, at a quarter and three quarters of it."""
    import pandas as pd

    lo, hi = runtime.box
    rows = [lo + f * (hi - lo) for f in (0.25, 0.75)]
    return pd.DataFrame([[float(x) for x in r] for r in rows], columns=list(INPUTS))


def export_to_mlflow(registry: Registry, ref: str, tracking_uri: str,
                     name: str = DEFAULT_NAME) -> MlflowExport:
    """Register version ``ref`` of ``registry`` in the MLflow Model Registry at
    ``tracking_uri`` under ``name`` (or reuse the model version an earlier export made) and
    set its adt aliases there; the kernel bytes are sha256-checked on the way."""
    try:
        import mlflow
        import mlflow.pyfunc
        from mlflow.exceptions import MlflowException
        from mlflow.models import ModelSignature
        from mlflow.types import ColSpec, Schema
    except ImportError:
        raise AdtError(f"the MLflow export needs mlflow: {INSTALL_HINT}") from None
    if not name or len(name) > 200 or any(c in name for c in "\n/'\"`"):
        raise ConfigError(f"invalid MLflow model name {name!r}: use at most 200 characters "
                          "without '/', quotes or line breaks")
    version = registry.resolve(ref)
    npz, meta = registry.read(version, NPZ_NAME), registry.read(version, JSON_NAME)
    runtime = SideslipRuntime.from_bytes(npz, meta)  # the format is checked before MLflow
    params, metrics, tags = describe(version, registry.location)
    ident = identity_tags(version)
    adt_aliases = registry.aliases()
    code = Path(__file__).with_name("mlflow_pyfunc.py")
    previous, saved_path = mlflow.get_tracking_uri(), list(sys.path)
    try:
        mlflow.set_tracking_uri(tracking_uri)
        client = mlflow.MlflowClient(tracking_uri=tracking_uri)
        found = _find_export(client, name, ident)
        if found is None:
            with tempfile.TemporaryDirectory(prefix="adt-mlflow-") as tmp:
                artifacts = {}
                for key, file_name, data in (("kernel_npz", NPZ_NAME, npz),
                                             ("kernel_json", JSON_NAME, meta)):
                    path = Path(tmp) / file_name
                    path.write_bytes(data)
                    artifacts[key] = str(path)
                signature = ModelSignature(
                    inputs=Schema([ColSpec("double", c) for c in INPUTS]),
                    outputs=Schema([ColSpec("double", c) for c in OUTPUTS]))
                mlflow.set_experiment("adt")
                with mlflow.start_run(run_name=f"adt {version.name}"), \
                        contextlib.redirect_stdout(None):
                    mlflow.log_params(params)
                    if metrics:
                        mlflow.log_metrics(metrics)
                    mlflow.set_tags(tags)
                    info = mlflow.pyfunc.log_model(
                        name="model", python_model=str(code), artifacts=artifacts,
                        code_paths=[str(copy_runtime(Path(tmp) / "code"))],
                        signature=signature, input_example=_input_example(runtime),
                        pip_requirements=[f"mlflow=={mlflow.__version__}", *REQUIREMENTS],
                        tags=tags)
                    found = mlflow.register_model(info.model_uri, name, tags={
                        **ident, "adt.registry": registry.location})
            reused = False
        else:
            reused = True
        number = str(found.version)
        wanted = {a: mlflow_alias_problem(a) for a in registry.aliases_of(version)}
        for alias, problem in wanted.items():
            if problem is None:
                client.set_registered_model_alias(name, alias, number)
        current = client.get_model_version(name, number)
        removed = sorted(a for a in current.aliases
                         if a in adt_aliases and adt_aliases[a] != version.number)
        for alias in removed:
            client.delete_registered_model_alias(name, alias)
        aliases = sorted(set(current.aliases) - set(removed))
    except MlflowException as exc:
        raise AdtError(f"MLflow at {tracking_uri} refused the export: "
                       f"{first_line(exc)}") from None
    finally:
        mlflow.set_tracking_uri(previous)
        sys.path[:] = saved_path  # loading the model to check the example put its code there
    return MlflowExport(
        adt_version=version.name, registered_model=name, model_version=int(number),
        model_uri=f"models:/{name}/{number}", run_id=str(found.run_id),
        tracking_uri=tracking_uri, aliases=aliases,
        aliases_not_set={a: p for a, p in wanted.items() if p is not None},
        aliases_removed=removed, reused=reused)


def _find_export(client: Any, name: str, ident: dict[str, str]) -> Any:
    """The model version of ``name`` whose tags are ``ident`` (an earlier export), or None."""
    found = None
    token = None
    while True:
        page = client.search_model_versions(
            f"name='{name}' and tags.`adt.version` = '{ident['adt.version']}'",
            page_token=token)
        for mv in page:
            if all(mv.tags.get(k) == v for k, v in ident.items()) and (
                    found is None or int(mv.version) < int(found.version)):
                found = mv
        token = page.token
        if not token:
            return found

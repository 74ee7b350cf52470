"""Put a trained sideslip model into the registry with its settings, data and metrics."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict

import adt
from adt.gp_training import GpSettings, SideslipData, TrainResult, train_model
from adt.registry import ModelMetadata, ModelVersion, Registry
from adt.workflows.trust import quality_failures, require_sane_validation


def training_key(dataset_ids: Sequence[str], settings: GpSettings, *, site: str | None,
                 validated_on: Any) -> str:
    """sha256 (hex) of what determines a trained model: data, settings, site, validation
    data and the adt version (not its lineage: a parent adds data only through its ids)."""
    doc = json.dumps({"datasets": list(dataset_ids), "settings": settings.model_dump(),
                      "site": site, "validated_on": validated_on,
                      "code": adt.__version__}, sort_keys=True, default=str)
    return hashlib.sha256(doc.encode("utf-8")).hexdigest()


class TrainedVersion(BaseModel):
    """A trained model ready to register, by value (a worker hands it to the process that
    registers): its files, its metadata and the key that finds it if already registered."""

    model_config = ConfigDict(frozen=True)

    files: dict[str, bytes]
    metadata: ModelMetadata
    training_key: str


def trained_version(
    result: TrainResult,
    settings: GpSettings,
    dataset_ids: Sequence[str],
    *,
    site: str | None = None,
    parent_version: int | None = None,
    extra: dict[str, Any] | None = None,
    description: str = "",
    tags: dict[str, str] | None = None,
) -> TrainedVersion:
    """The files and metadata :func:`register_version` stores for ``result``; a model whose
    held-out validation is absurd (see :func:`require_sane_validation`) is refused here."""
    require_sane_validation(result.test_metrics, "the trained model")
    key = training_key(dataset_ids, settings, site=site,
                       validated_on=(extra or {}).get("validated_on"))
    h = result.model.hyper_
    meta = ModelMetadata(
        dataset_ids=list(dataset_ids),
        site=site,
        method=settings.method,
        hyperparameters={
            "preset": settings.hyperparameters,
            "length_scales_standardised": [float(a) for a in h.length_scales],
            "signal_variance": float(h.signal_variance),
            "noise_variance": float(h.noise_variance),
        },
        labels=result.test_metrics.label_source,
        validation_metrics={
            k: v for k, v in result.test_metrics.headline().items() if v is not None
        },
        parent_version=parent_version, description=description, tags=dict(tags or {}),
        extra={"settings": settings.model_dump(), "training_key": key,
               **_calibration(result.kernel.metadata), **(extra or {})},
    )
    return TrainedVersion(files=result.kernel.to_bytes(), metadata=meta, training_key=key)


def register_version(registry: Registry, trained: TrainedVersion) -> ModelVersion:
    """Register ``trained``, or give back the version already registered with its key: the
    same datasets, settings, site, validation data and adt version (``extra.training_key``),
    so re-running a command never stores an identical model twice."""
    for existing in registry.list():
        if existing.metadata.extra.get("training_key") == trained.training_key:
            return existing
    return registry.register(trained.files, trained.metadata)


def _calibration(kernel_meta: dict[str, Any]) -> dict[str, Any]:
    """The kernel data's calibration record and stored domain, for ``models show``."""
    return {k: kernel_meta[k] for k in ("calibration", "domain", "std_calibration")
            if k in kernel_meta}


def train_and_register(
    registry: Registry,
    data: Sequence[SideslipData],
    settings: GpSettings,
    *,
    validate_on: Sequence[SideslipData] | None = None,
    plot_dir: Path | None = None,
    alias: str | None = None,
    site: str | None = None,
    accept_quality_warnings: bool = False,
    description: str = "",
    tags: dict[str, str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[ModelVersion, TrainResult]:
    """Fit and validate on ``data`` (or on ``validate_on``), register the model and point
    ``alias`` at it: what ``adt train`` does. Datasets whose quality failed are refused
    unless ``accept_quality_warnings`` (then recorded in the version's metadata)."""
    accepted = quality_failures([*data, *(validate_on or [])], accept=accept_quality_warnings)
    result = train_model(list(data), settings, validate_on=validate_on, plot_dir=plot_dir,
                         progress=progress)
    if progress:
        progress("registering")
    version = register_version(registry, trained_version(
        result, settings, [d.id for d in data], site=site,
        extra={"validated_on": [d.id for d in validate_on] if validate_on
               else "held-out segments", "plots": result.test_metrics.plots,
               **({"accepted_quality_warnings": accepted} if accepted else {})},
        description=description, tags=tags,
    ))
    if alias:
        registry.set_alias(version.name, alias)
    return version, result

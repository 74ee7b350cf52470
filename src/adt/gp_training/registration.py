"""Put a trained sideslip model into the registry, and take it out again."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from adt.gp_training.settings import GpSettings
from adt.gp_training.train import TrainResult
from adt.gp_training.validation import ValidationResult
from adt.registry import ModelMetadata, ModelVersion, Registry
from adt.sideslip import SideslipRuntime


def headline_metrics(result: ValidationResult) -> dict[str, float | None]:
    """The flat metric dict of a validation (degrees and percent as the keys say); a metric
    with no rows to compute it on (e.g. no |v_y| >= 0.3 m/s) is None."""
    m = result.model
    out = {
        "alpha_mae_deg": m.alpha.mean_deg,
        "alpha_median_deg": m.alpha.median_deg,
        "alpha_p95_deg": m.alpha.p95_deg,
        "alpha_max_deg": m.alpha.max_deg,
        "alpha_small_mae_deg": m.alpha_small.mean_deg,
        "vy_err_mean_pct": m.vy.err_mean_pct,
        "vy_err_max_pct": m.vy.err_max_pct,
        "calibration_95": m.calibration_95,
        "zero_alpha_mae_deg": result.zero.alpha.mean_deg,
        "zero_vy_err_mean_pct": result.zero.vy.err_mean_pct,
    }
    return {k: None if v is None else float(v) for k, v in out.items()}


def register_trained(
    registry: Registry,
    result: TrainResult,
    settings: GpSettings,
    dataset_ids: Sequence[str],
    *,
    site: str | None = None,
    parent_version: int | None = None,
    extra: dict[str, Any] | None = None,
) -> ModelVersion:
    """Register the kernel data of ``result`` with its settings, data and metrics."""
    files = result.kernel.to_bytes()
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
            k: v for k, v in headline_metrics(result.test_metrics).items() if v is not None
        },
        parent_version=parent_version,
        extra={"settings": settings.model_dump(), **(extra or {})},
    )
    return registry.register(files, meta)


def load_runtime(registry: Registry, ref: str) -> tuple[ModelVersion, SideslipRuntime]:
    """The version named by ``ref`` and its sha256-verified numpy runtime."""
    version = registry.resolve(ref)
    return version, SideslipRuntime.from_registry(registry, version.name)

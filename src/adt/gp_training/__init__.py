"""adt.gp_training: learn the sideslip angle alpha = g(phi, omega, vx) with a Gaussian process.

Data selection (k-center cover), exact GP (torch, float64) and sparse SGPR, paper or learned
hyperparameters, validation metrics and plots, kernel-data export for the numpy runtime in
:mod:`adt.sideslip`. The names below load on first use, so ``adt.gp_training.settings``
imports without torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.gp_training.calibration import calibrate_kernel
    from adt.gp_training.compact import compact_variance
    from adt.gp_training.data import ArrayDataset, SideslipData, SideslipSamples, gather
    from adt.gp_training.export import KernelData
    from adt.gp_training.model import SelectionRecord, SideslipGP
    from adt.gp_training.settings import GpSettings
    from adt.gp_training.train import TrainResult, train_model
    from adt.gp_training.validation import (
        Metrics,
        Split,
        ValidationResult,
        prequential_predictions,
        split_rows,
        validate_model,
        validate_prequential,
        validate_samples,
        validation_from_predictions,
    )

_EXPORTS = {
    "ArrayDataset": "adt.gp_training.data",
    "GpSettings": "adt.gp_training.settings",
    "KernelData": "adt.gp_training.export",
    "Metrics": "adt.gp_training.validation",
    "SelectionRecord": "adt.gp_training.model",
    "SideslipData": "adt.gp_training.data",
    "SideslipGP": "adt.gp_training.model",
    "SideslipSamples": "adt.gp_training.data",
    "Split": "adt.gp_training.validation",
    "TrainResult": "adt.gp_training.train",
    "ValidationResult": "adt.gp_training.validation",
    "calibrate_kernel": "adt.gp_training.calibration",
    "compact_variance": "adt.gp_training.compact",
    "gather": "adt.gp_training.data",
    "prequential_predictions": "adt.gp_training.validation",
    "split_rows": "adt.gp_training.validation",
    "train_model": "adt.gp_training.train",
    "validate_model": "adt.gp_training.validation",
    "validate_prequential": "adt.gp_training.validation",
    "validate_samples": "adt.gp_training.validation",
    "validation_from_predictions": "adt.gp_training.validation",
}

__all__ = [
    "ArrayDataset",
    "GpSettings",
    "KernelData",
    "Metrics",
    "SelectionRecord",
    "SideslipData",
    "SideslipGP",
    "SideslipSamples",
    "Split",
    "TrainResult",
    "ValidationResult",
    "calibrate_kernel",
    "compact_variance",
    "gather",
    "prequential_predictions",
    "split_rows",
    "train_model",
    "validate_model",
    "validate_prequential",
    "validate_samples",
    "validation_from_predictions",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)

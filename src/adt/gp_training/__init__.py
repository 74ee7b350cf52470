"""adt.gp_training: learn the sideslip angle alpha = g(phi, omega, vx) with a Gaussian process.

Data selection (k-center cover), exact GP (torch, float64) and sparse SGPR, paper or learned
hyperparameters, validation metrics and plots, kernel-data export for the numpy runtime in
:mod:`adt.sideslip`. The names below load on first use, so ``adt.gp_training.settings``
imports without torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from adt.gp_training.calibration import calibrate_kernel
    from adt.gp_training.data import ArrayDataset, SideslipData, SideslipSamples, gather
    from adt.gp_training.export import KernelData
    from adt.gp_training.model import SelectionRecord, SideslipGP
    from adt.gp_training.settings import GpSettings
    from adt.gp_training.train import TrainResult, train_model
    from adt.gp_training.validation import (
        Metrics,
        Split,
        ValidationResult,
        split_rows,
        validate_model,
        validate_samples,
    )

_HOMES = {
    "calibrate_kernel": "calibration",
    "ArrayDataset": "data", "SideslipData": "data", "SideslipSamples": "data", "gather": "data",
    "KernelData": "export", "SelectionRecord": "model", "SideslipGP": "model",
    "GpSettings": "settings", "TrainResult": "train", "train_model": "train",
    "Metrics": "validation", "Split": "validation", "ValidationResult": "validation",
    "split_rows": "validation", "validate_model": "validation", "validate_samples": "validation",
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
    "gather",
    "split_rows",
    "train_model",
    "validate_model",
    "validate_samples",
]


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module 'adt.gp_training' has no attribute {name!r}")
    return getattr(importlib.import_module(f"adt.gp_training.{_HOMES[name]}"), name)

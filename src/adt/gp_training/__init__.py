"""adt.gp_training: learn the sideslip angle alpha = g(phi, omega, vx) with a Gaussian process.

Data selection (k-center cover), exact GP (torch, float64) and sparse SGPR, paper or learned
hyperparameters, validation metrics and plots, kernel-data export for the numpy runtime in
``adt.sideslip``.
"""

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
    "gather",
    "split_rows",
    "train_model",
    "validate_model",
    "validate_samples",
]

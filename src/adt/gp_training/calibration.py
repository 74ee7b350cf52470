"""Calibrated uncertainty and the training domain, fitted on held-out rows at train time.

The raw std of the paper's hyperparameters is nearly constant in the domain (the noise
std, 1.8 deg) while the errors are ~0.1 deg and grow with |alpha| and the latent std; one
factor cannot follow that. :func:`fit_std_calibration` fits the spread's shape by least
squares of |error| on (1, |g|, sqrt(v)), then scales it so that 95 % of the held-out
errors lie inside +- 1.96 std after the lag filter. Why, with the figures:
``docs/decisions/0006-calibrated-uncertainty.md``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from adt.errors import DatasetError
from adt.gp_training.data import SideslipSamples
from adt.gp_training.export import KernelData
from adt.gp_training.validation import (
    Z95,
    outside_share,
    predicted_alpha,
    predicted_std,
    validate_samples,
)
from adt.numeric import FloatArray
from adt.sideslip import Domain, SideslipRuntime, StdCalibration

MIN_ROWS = 50
"""Fewer held-out rows than this: no calibration (the raw std stays)."""
STD0_MIN = math.radians(0.001)  # [rad]: keeps the calibrated std > 0


def _chunks(runtime: SideslipRuntime, z: FloatArray, chunk: int = 4096
            ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(g (n,) [rad], latent std (n,) [rad], support distance (n,) [-]) at z (n, 3)."""
    g, sv, d = np.empty(z.shape[0]), np.empty(z.shape[0]), np.empty(z.shape[0])
    for s in range(0, z.shape[0], chunk):
        zz = z[s:s + chunk]
        g[s:s + chunk] = runtime.mean(zz)
        sv[s:s + chunk] = np.sqrt(runtime.variance(zz))
        d[s:s + chunk] = runtime.support_distance(zz)
    return g, sv, d


def fit_std_calibration(runtime: SideslipRuntime, samples: SideslipSamples) -> StdCalibration:
    """The calibrated std's map from held-out ``samples`` (labels alpha [rad]): the shape by
    non-negative least squares of |alpha_pred - alpha| on (1, |g|, sqrt(v)), the scale the
    95 % quantile of |error| / std (the std through the lag filter, as validated)."""
    if len(samples) < MIN_ROWS:
        raise DatasetError(f"{len(samples)} held-out rows are too few to calibrate the std "
                           f"on (at least {MIN_ROWS})")
    g, sv, _ = _chunks(runtime, samples.z)
    err = np.abs(predicted_alpha(runtime, samples, g) - samples.alpha)
    a = np.column_stack([np.ones_like(g), np.abs(g), sv])
    coef = _nnls(a, err)
    coef[0] = max(coef[0], STD0_MIN)
    std = predicted_std(runtime, samples, a @ coef)
    q = float(np.quantile(err / std, 0.95)) / Z95
    c = coef * q
    return StdCalibration(std0=max(float(c[0]), STD0_MIN), per_abs_mean=float(c[1]),
                          per_latent_std=float(c[2]))


def _nnls(a: FloatArray, b: FloatArray) -> FloatArray:
    """Least squares with coefficients >= 0 (three columns: drop the negative ones)."""
    keep = np.ones(a.shape[1], dtype=bool)
    while True:
        coef = np.zeros(a.shape[1])
        coef[keep] = np.linalg.lstsq(a[:, keep], b, rcond=None)[0]
        neg = keep & (coef < 0.0)
        if not neg.any():
            return coef
        keep &= ~neg


def fit_domain(runtime: SideslipRuntime, samples: SideslipSamples) -> Domain:
    """The domain's radius: the largest distance of a held-out row (``samples``) from the
    nearest support point, in standardised inputs (the support covers the training rows)."""
    if len(samples) == 0:
        raise DatasetError("no held-out rows to measure the domain on")
    d = np.concatenate([np.atleast_1d(runtime.support_distance(samples.z[s:s + 4096]))
                        for s in range(0, len(samples), 4096)])
    return Domain(radius=float(d.max()))


def calibrate_kernel(kernel: KernelData, held_out: SideslipSamples,
                     train: SideslipSamples | None = None) -> KernelData:
    """``kernel`` with its ``std_calibration`` and ``domain`` fitted on ``held_out`` rows;
    ``kernel.json``'s ``calibration`` records the rows, the raw and calibrated 95 % coverage
    on them, and the share of the train and held-out rows outside the domain. With too few
    held-out rows it is returned unchanged but for ``calibration.skipped`` (the reason)."""
    meta = {k: v for k, v in kernel.metadata.items()
            if k not in ("std_calibration", "domain", "calibration")}
    raw_rt = KernelData(kernel.arrays, meta).runtime()
    try:
        cal = fit_std_calibration(raw_rt, held_out)
    except DatasetError as exc:
        return KernelData(kernel.arrays, {**meta, "calibration": {"skipped": str(exc)}})
    dom = fit_domain(raw_rt, held_out)
    out = KernelData(kernel.arrays, {**meta, "std_calibration": cal.as_json(),
                                     "domain": dom.as_json()})
    rt = out.runtime()
    record: dict[str, Any] = {
        "fitted_on": "held-out rows", "rows": len(held_out),
        "coverage_95_raw": validate_samples(raw_rt, held_out).model.calibration_95,
        "coverage_95": validate_samples(rt, held_out).model.calibration_95,
        "outside_share_held_out": outside_share(rt, held_out.z),
    }
    if train is not None:
        record["outside_share_train"] = outside_share(rt, train.z)
    return KernelData(kernel.arrays, {**out.metadata, "calibration": record})

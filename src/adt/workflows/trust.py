"""What training refuses: datasets whose quality failed, and models whose own validation is
absurd. A refusal is a one-line :class:`DatasetError` / :class:`FitError` (exit code 2)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from adt.errors import DatasetError, FitError
from adt.gp_training import SideslipData, ValidationResult
from adt.pipeline import Dataset


def quality_failures(data: Sequence[SideslipData], *, accept: bool) -> dict[str, list[str]]:
    """The failed-quality reasons per dataset id; raises :class:`DatasetError` for the first
    failed dataset unless ``accept`` (then the reasons are returned, to be recorded)."""
    found: dict[str, list[str]] = {}
    for d in data:
        if isinstance(d, Dataset) and d.metadata.quality.status == "fail":
            reasons = d.metadata.quality.reasons or ["quality check failed"]
            found[d.id] = reasons
            if not accept:
                more = f" (and {len(reasons) - 1} more)" if len(reasons) > 1 else ""
                raise DatasetError(
                    f"dataset {d.id} ({d.path}) failed its quality checks: {reasons[0]}{more}; "
                    "fix the site file or DBC and ingest again, or pass "
                    "--accept-quality-warnings")
    return found


MAX_MEAN_ALPHA_DEG = 15.0
"""A truck's mean |alpha| over a drive is a few degrees (haul-road: about 1.5); labels far
above it come from broken data, whatever the fit makes of them."""


def require_sane_validation(result: ValidationResult, what: str) -> None:
    """Refuse a model whose held-out alpha MAE is not finite or not below alpha = 0's, or
    whose held-out labels' mean |alpha| is beyond :data:`MAX_MEAN_ALPHA_DEG`."""
    mae, zero = result.alpha_mae_deg, result.zero.alpha.mean_deg
    if mae is None or zero is None:
        return
    if not math.isfinite(mae) or not math.isfinite(zero):
        raise FitError(f"{what}: held-out alpha MAE is {mae} deg (alpha = 0: {zero}): "
                       "not registered")
    if zero > MAX_MEAN_ALPHA_DEG:
        raise FitError(f"{what}: the held-out labels' mean |alpha| is {zero:.4g} deg, more "
                       f"than the {MAX_MEAN_ALPHA_DEG:g} deg any truck slides: the data cannot "
                       "be trusted; not registered")
    if mae >= zero:
        raise FitError(f"{what}: held-out alpha MAE {mae:.3g} deg is no better than alpha = 0 "
                       f"({zero:.3g} deg): the data cannot be trusted; not registered")

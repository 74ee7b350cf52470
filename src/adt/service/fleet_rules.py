"""The fleet's decisions as pure functions of the drives' figures: whether a site drifted
(its ``[retraining]`` policy's telemetry rules), and whether a canary beat the incumbent.

Both use medians over drives, so that one drive (one truck's report) moves the result at
most to its neighbour's value: a single report, however hostile, cannot trip a rule or
decide a canary alone when the rule looks at three drives or more.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from pydantic import BaseModel, ConfigDict

from adt.pipeline import RetrainingPolicy
from adt.service.telemetry import DriveFigures


def median(values: Sequence[float]) -> float:
    """The median of a non-empty sequence."""
    v = sorted(values)
    n = len(v)
    if n == 0:
        raise ValueError("median of no values")
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


class DriftFinding(BaseModel):
    """A telemetry rule that holds: which, the median it found, its threshold, the drives."""

    model_config = ConfigDict(frozen=True)

    rule: str
    """``discrepancy`` or ``outside_share``"""
    median: float
    threshold: float
    drives: list[str]
    """``truck/drive`` of each drive looked at, oldest first"""
    values: list[float]

    def summary(self) -> str:
        """One line: the rule, its figure and threshold."""
        unit = " rad" if self.rule == "discrepancy" else ""
        return (f"median {self.rule} over the last {len(self.drives)} drives "
                f"{self.median:.4g}{unit} > {self.threshold:.4g}{unit}")


def drift(policy: RetrainingPolicy, drives: Sequence[DriveFigures]) -> DriftFinding | None:
    """The first of the policy's telemetry rules that holds over ``drives`` (the site's
    ended drives on its model, oldest first), or None. A rule needs ``drift_drives``
    drives that can be measured by it (for the discrepancy: ``drift_min_labels`` labels)."""
    k = policy.drift_drives
    if k == 0:
        return None
    rules: list[tuple[str, float | None, str]] = [
        ("discrepancy", policy.drift_discrepancy_rad, "discrepancy_rms_rad"),
        ("outside_share", policy.drift_outside_share, "outside_share"),
    ]
    for rule, threshold, metric in rules:
        if threshold is None:
            continue
        usable = [d for d in drives if d.metric(metric) is not None
                  and (rule != "discrepancy" or d.labels >= policy.drift_min_labels)][-k:]
        if len(usable) < k:
            continue
        values = [float(d.metric(metric) or 0.0) for d in usable]
        m = median(values)
        if m > threshold:
            return DriftFinding(rule=rule, median=m, threshold=threshold,
                                drives=[f"{d.truck}/{d.drive}" for d in usable],
                                values=[round(v, 6) for v in values])
    return None


class CanaryVerdict(BaseModel):
    """The comparison of a canary's drives with the incumbent's: the medians of the
    metric, the change [%], and whether the canary is better by the margin."""

    model_config = ConfigDict(frozen=True)

    metric: str
    canary: float
    incumbent: float
    change_pct: float
    """(canary - incumbent) / incumbent [%]: negative is better"""
    margin_pct: float
    better: bool
    canary_drives: int
    incumbent_drives: int

    def summary(self) -> str:
        """One line with the deciding figures."""
        return (f"canary {self.metric} {self.canary:.4g} vs incumbent {self.incumbent:.4g} "
                f"({self.change_pct:+.1f} %, margin {self.margin_pct:g} %; "
                f"{self.canary_drives} vs {self.incumbent_drives} drives)")

    def figures(self) -> dict[str, Any]:
        """As JSON."""
        return self.model_dump()


def canary_verdict(metric: str, margin_pct: float, canary: Sequence[DriveFigures],
                   incumbent: Sequence[DriveFigures]) -> CanaryVerdict | None:
    """Compare the medians of ``metric`` (lower is better) over the canary's and the
    incumbent's drives: better when the canary's is lower by ``margin_pct`` percent. None
    when either side has no drive the metric can be read from."""
    c = [v for d in canary if (v := d.metric(metric)) is not None]
    i = [v for d in incumbent if (v := d.metric(metric)) is not None]
    if not c or not i:
        return None
    mc, mi = median(c), median(i)
    change = 100.0 * (mc - mi) / mi if mi > 0 else (0.0 if mc == mi else float("inf"))
    better = mc <= mi * (1.0 - margin_pct / 100.0) and mc < mi
    return CanaryVerdict(metric=metric, canary=mc, incumbent=mi,
                         change_pct=change if change != float("inf") else 1e9,
                         margin_pct=margin_pct, better=better, canary_drives=len(c),
                         incumbent_drives=len(i))

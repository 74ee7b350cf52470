"""Telemetry on the truck: per-drive figures of how the sideslip model does.

:class:`DriveTelemetry` keeps one drive's figures as it goes: the model version, the time
[s] and distance [m] driven, the share of samples outside the model's domain, the
discrepancy of the estimator's labels from the registered model (label minus model, RMS
[rad] and its trend within the drive), the labels the adaptation would learn, the
prequential alpha error of the model in use where labels exist (label minus the prediction
made before learning from it), and, when the MPC runs, the lateral error [m]. Each
:meth:`DriveTelemetry.report` is one segment of the drive: the figures since the previous
report, numbered by ``seq`` (a long drive reports every few minutes, a short one once), as
plain JSON for :mod:`adt.sideslip.telemetry_buffer` to keep and send.

:class:`ReportingAdaptation` is the adaptation (:class:`~adt.sideslip.adapt.AdaptiveSideslip`)
that tells a :class:`DriveTelemetry` about each label it is offered; run beside a model the
MPC drives with (a shadow, not steering) it counts what it would learn.

numpy, the standard library and :mod:`adt.errors` only: this runs on the truck.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from adt.errors import ConfigError
from adt.registry.layout import TRUCK_PATTERN
from adt.sideslip.adapt import AdaptiveSideslip, AdaptSettings
from adt.sideslip.runtime import SideslipRuntime

#: What a report says it is, and its layout's version.
REPORT_FORMAT = "adt.telemetry"
REPORT_VERSION = 1
#: A drive's id: 1 to 64 of ``A-Z a-z 0-9 - _ .`` (the truck names its drives).
DRIVE_PATTERN = TRUCK_PATTERN


def utc_now_iso() -> str:
    """Now, ISO 8601 in UTC (the truck's clock)."""
    return datetime.now(UTC).isoformat()


class _Sums:
    """Count, sum and sum of squares of a series [its unit], and its largest |value|."""

    __slots__ = ("n", "peak", "s1", "s2")

    def __init__(self) -> None:
        self.n, self.s1, self.s2, self.peak = 0, 0.0, 0.0, 0.0

    def add(self, values: np.ndarray) -> None:
        v = values[np.isfinite(values)]
        if v.size:
            self.n += int(v.size)
            self.s1 += float(v.sum())
            self.s2 += float(np.dot(v, v))
            self.peak = max(self.peak, float(np.max(np.abs(v))))

    def rms(self) -> float | None:
        return math.sqrt(self.s2 / self.n) if self.n else None


class DriveTelemetry:
    """One drive of ``truck`` at ``site`` on ``model_version`` (``v3``), resolved from
    ``model_ref`` (``site-quarry``); ``drive``: the drive's id (unique for the truck,
    :meth:`adt.sideslip.telemetry_buffer.TelemetryBuffer.new_drive`).

    Feed it while driving (:meth:`add_motion`, :meth:`add_samples`, :meth:`add_label`,
    :meth:`add_lateral_errors`); :meth:`report` gives the figures since the last report.
    """

    def __init__(self, truck: str, drive: str, site: str, model_version: str, *,
                 model_ref: str | None = None, canary: bool = False) -> None:
        for what, value in (("truck", truck), ("drive", drive)):
            if not isinstance(value, str) or not TRUCK_PATTERN.fullmatch(value):
                raise ConfigError(f"invalid {what} id {value!r}: use 1-64 of A-Z a-z 0-9 "
                                  "- _ .")
        self.truck, self.drive, self.site = truck, drive, site
        self.model_version, self.model_ref, self.canary = model_version, model_ref, canary
        self.seq = 0
        """the number the next report gets"""
        self._reset()

    def _reset(self) -> None:
        self._started = utc_now_iso()
        self._time_s = 0.0
        self._distance_m = 0.0
        self._samples = 0
        self._outside = 0
        self._disc: list[float] = []
        self._preq = _Sums()
        self._refused = 0
        self._learnable = 0
        self._lat = _Sums()
        self._lat_abs = 0.0

    # -- feeding ----------------------------------------------------------------------

    def add_motion(self, time_s: float, distance_m: float) -> None:
        """Driving of ``time_s`` [s] over ``distance_m`` [m] (non-finite or negative: none)."""
        if math.isfinite(time_s) and time_s > 0.0:
            self._time_s += float(time_s)
        if math.isfinite(distance_m) and distance_m > 0.0:
            self._distance_m += float(distance_m)

    def add_samples(self, outside: ArrayLike) -> None:
        """Samples of (phi, omega, vx), each True where it lay outside the model's domain
        (:meth:`SideslipRuntime.outside`)."""
        o = np.asarray(outside, dtype=bool).reshape(-1)
        self._samples += int(o.size)
        self._outside += int(o.sum())

    def add_label(self, discrepancy: float | None, *, prequential: float | None = None,
                  refused: bool = False, learnt: int = 0) -> None:
        """One label of the estimator: its ``discrepancy`` from the registered model
        (label - g0) [rad], its ``prequential`` error against the model in use before it
        learnt from it [rad], whether the adaptation ``refused`` it, and how many labels
        the adaptation took into its support with it (``learnt``: waiting ones too)."""
        if refused:
            self._refused += 1
            return
        if discrepancy is not None and math.isfinite(discrepancy):
            self._disc.append(float(discrepancy))
        if prequential is not None:
            self._preq.add(np.asarray([prequential], dtype=float))
        self._learnable += max(0, int(learnt))

    def add_lateral_errors(self, errors_m: ArrayLike) -> None:
        """The MPC's lateral errors [m] (front axle to the path, signed)."""
        e = np.asarray(errors_m, dtype=float).reshape(-1)
        self._lat.add(e)
        finite = e[np.isfinite(e)]
        self._lat_abs += float(np.abs(finite).sum())

    # -- reporting --------------------------------------------------------------------

    @property
    def labels(self) -> int:
        """Labels taken into the figures since the last report (refused ones not)."""
        return len(self._disc)

    def report(self, *, final: bool) -> dict[str, Any]:
        """The figures since the last report as one JSON-ready report (``final``: the drive
        has ended); the next report starts afresh with ``seq`` one higher."""
        d = np.asarray(self._disc, dtype=float)
        rms = math.sqrt(float(np.dot(d, d)) / d.size) if d.size else None
        trend = None
        if d.size >= 4:
            half = d.size // 2
            first, second = d[:half], d[half:]
            trend = (math.sqrt(float(np.dot(second, second)) / second.size)
                     - math.sqrt(float(np.dot(first, first)) / first.size))
        out: dict[str, Any] = {
            "format": REPORT_FORMAT, "format_version": REPORT_VERSION,
            "truck": self.truck, "drive": self.drive, "seq": self.seq, "final": final,
            "site": self.site, "model_version": self.model_version,
            "model_ref": self.model_ref, "canary": self.canary,
            "started_at": self._started, "ended_at": utc_now_iso(),
            "time_s": round(self._time_s, 3), "distance_m": round(self._distance_m, 3),
            "samples": self._samples,
            "outside_share": (self._outside / self._samples) if self._samples else None,
            "labels": int(d.size), "labels_refused": self._refused,
            "labels_learnable": self._learnable,
            "discrepancy_rms_rad": rms, "discrepancy_trend_rad": trend,
            "prequential_rms_rad": self._preq.rms(),
            "lateral_samples": self._lat.n, "lat_err_rms_m": self._lat.rms(),
            "lat_err_mean_m": self._lat_abs / self._lat.n if self._lat.n else None,
            "lat_err_max_m": self._lat.peak if self._lat.n else None,
        }
        self.seq += 1
        self._reset()
        return out


class ReportingAdaptation(AdaptiveSideslip):
    """The adaptation of ``base`` (:class:`AdaptiveSideslip`, the same arguments) that
    tells ``telemetry`` about every label it is offered: its discrepancy from ``base``, the
    prequential error of the adapted model, whether it was refused and what it learnt.

    As the MPC's model it adapts while driving; beside a model the MPC uses as registered,
    it only counts what it would learn (a shadow)."""

    def __init__(self, base: SideslipRuntime, telemetry: DriveTelemetry,
                 settings: AdaptSettings | None = None) -> None:
        super().__init__(base, settings)
        self.telemetry = telemetry

    def observe(self, z: ArrayLike, target: float, rate: float | None = None) -> bool:
        """:meth:`AdaptiveSideslip.observe`, reported to the telemetry."""
        try:
            zz = np.asarray(z, dtype=np.float64).reshape(3)
            y = float(target)
            r = None if rate is None else float(rate)
        except (TypeError, ValueError):
            self.telemetry.add_label(None, refused=True)
            return super().observe(z, target, rate)
        if self.refusal(zz, y, r) is not None:
            self.telemetry.add_label(None, refused=True)
            return super().observe(zz, y, r)
        g0 = float(self.base.mean(zz))
        g = float(self.mean(zz))
        before = self.labels_taken
        taken = super().observe(zz, y, r)
        self.telemetry.add_label(y - g0, prequential=y - g, learnt=self.labels_taken - before)
        return taken

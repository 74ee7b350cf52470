"""adt.sideslip: what runs on the truck. The kernel-data format (:mod:`~adt.sideslip.kernel_format`:
``encode`` and ``decode``, its names and keys), the numpy runtime of the learned sideslip
alpha = g(phi, omega, vx) (mean, variance, gradient), the lag filter, online adaptation, the
fetch into a verified cache and the truck's telemetry.

Imports numpy, the standard library and the small shared modules of ``adt`` only (tested):
no scipy, numba, torch or pydantic. Public names are loaded on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.sideslip.adapt import AdaptiveSideslip, AdaptSettings, LagLabeller
    from adt.sideslip.kernel_format import (
        ARRAYS,
        JSON_NAME,
        KERNEL_FORMAT,
        KERNEL_FORMAT_VERSION,
        NPZ_NAME,
        VARIANCE_FACTOR_KIND,
        Domain,
        StdCalibration,
        decode,
        encode,
        with_header,
    )
    from adt.sideslip.lag import follow_lag, follow_lag_std
    from adt.sideslip.runtime import KernelTerms, SideslipRuntime
    from adt.sideslip.telemetry import DriveTelemetry, ReportingAdaptation
    from adt.sideslip.telemetry_buffer import TelemetryBuffer, TelemetrySender

_EXPORTS = {
    "ARRAYS": "adt.sideslip.kernel_format",
    "AdaptSettings": "adt.sideslip.adapt",
    "AdaptiveSideslip": "adt.sideslip.adapt",
    "Domain": "adt.sideslip.kernel_format",
    "DriveTelemetry": "adt.sideslip.telemetry",
    "JSON_NAME": "adt.sideslip.kernel_format",
    "KERNEL_FORMAT": "adt.sideslip.kernel_format",
    "KERNEL_FORMAT_VERSION": "adt.sideslip.kernel_format",
    "KernelTerms": "adt.sideslip.runtime",
    "LagLabeller": "adt.sideslip.adapt",
    "NPZ_NAME": "adt.sideslip.kernel_format",
    "ReportingAdaptation": "adt.sideslip.telemetry",
    "SideslipRuntime": "adt.sideslip.runtime",
    "StdCalibration": "adt.sideslip.kernel_format",
    "TelemetryBuffer": "adt.sideslip.telemetry_buffer",
    "TelemetrySender": "adt.sideslip.telemetry_buffer",
    "VARIANCE_FACTOR_KIND": "adt.sideslip.kernel_format",
    "decode": "adt.sideslip.kernel_format",
    "encode": "adt.sideslip.kernel_format",
    "follow_lag": "adt.sideslip.lag",
    "follow_lag_std": "adt.sideslip.lag",
    "with_header": "adt.sideslip.kernel_format",
}

__all__ = [
    "ARRAYS",
    "JSON_NAME",
    "KERNEL_FORMAT",
    "KERNEL_FORMAT_VERSION",
    "NPZ_NAME",
    "VARIANCE_FACTOR_KIND",
    "AdaptSettings",
    "AdaptiveSideslip",
    "Domain",
    "DriveTelemetry",
    "KernelTerms",
    "LagLabeller",
    "ReportingAdaptation",
    "SideslipRuntime",
    "StdCalibration",
    "TelemetryBuffer",
    "TelemetrySender",
    "decode",
    "encode",
    "follow_lag",
    "follow_lag_std",
    "with_header",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)

"""adt.sideslip: what runs on the truck. The kernel-data format, the numpy runtime of the
learned sideslip alpha = g(phi, omega, vx) (mean, variance, gradient) and the lag filter.

Imports numpy, the standard library, :mod:`adt.errors` and :mod:`adt.atomic` only (tested):
no scipy, numba, torch or pydantic.
"""

from adt.sideslip.kernel_format import JSON_NAME, KERNEL_FORMAT, KERNEL_FORMAT_VERSION, NPZ_NAME
from adt.sideslip.lag import follow_lag, follow_lag_std
from adt.sideslip.runtime import SideslipRuntime

__all__ = [
    "JSON_NAME",
    "KERNEL_FORMAT",
    "KERNEL_FORMAT_VERSION",
    "NPZ_NAME",
    "SideslipRuntime",
    "follow_lag",
    "follow_lag_std",
]

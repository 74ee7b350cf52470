"""The float64 array type of adt's numerics and the angle wrap: one home for both.

numpy only: every package (the truck-side ``sideslip`` included) may use it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
"""A float64 array; the unit is in the name or docstring of what holds it (SI)."""


def wrap_angle(a: FloatArray | float) -> FloatArray:
    """``a`` [rad] wrapped into [-pi, pi).

    >>> float(wrap_angle(3.5 * np.pi))
    -1.5707963267948966
    """
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi

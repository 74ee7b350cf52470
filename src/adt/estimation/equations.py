"""The EKF's predict and update equations in numpy: the reference of the compiled loop.

:func:`predict` is one Euler step of :mod:`adt.estimation.models` (``F = I + A dt``,
``Q = diag(q) dt``); :func:`gated_update` one chi-square gated update of a sensor sample.
The online filter (:mod:`adt.estimation.online`) and the segment EKF's ``numpy`` backend
use these; :mod:`adt.estimation.compiled` holds their compiled twins (tested equal).
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from adt.estimation.models import process_rhs, transition
from adt.estimation.settings import EkfSettings
from adt.numeric import FloatArray
from adt.vehicle import KinematicParams


def gates(st: EkfSettings) -> tuple[float, float]:
    """Chi-square gates [-] on the squared Mahalanobis innovation, for 1-D and 2-D samples."""
    return float(chi2.ppf(st.gate_probability, 1)), float(chi2.ppf(st.gate_probability, 2))


def predict(
    p: KinematicParams, x: FloatArray, P: FloatArray, q: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """State (7,) and covariance (7, 7) after ``dt`` [s]; ``q`` (7,) the noise densities."""
    F = transition(p, x, dt)
    xn = x + process_rhs(p, x) * dt
    Pn = F @ P @ F.T
    Pn = 0.5 * (Pn + Pn.T)
    Pn[np.diag_indices_from(Pn)] += q * dt
    return xn, Pn


def gated_update(
    x: FloatArray, P: FloatArray, y: FloatArray, H: FloatArray, r: float, gate: float,
    force: bool = False,
) -> tuple[FloatArray, FloatArray, bool]:
    """One update with innovation ``y`` (m,), ``H`` (m, 7) and noise variance ``r`` on
    every row (SI squared).

    The sample is gated out (state unchanged, False) when ``y^T S^-1 y > gate`` unless
    ``force``. Covariance update ``P - K S K^T`` (the compiled loop's form, not Joseph's).
    """
    PHt = P @ H.T
    S = H @ PHt + r * np.eye(H.shape[0])
    d2 = float(y @ np.linalg.solve(S, y))
    if d2 > gate and not force:
        return x, P, False
    K = np.linalg.solve(S, PHt.T).T
    return x + K @ y, P - K @ PHt.T, True

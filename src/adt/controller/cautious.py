"""Cautious gray-box prediction (``--cautious``): g corrected by half of what the estimator
measures it to get wrong.

Each MPC call compares the estimator's alpha with the model's own alpha (g along the
measured states, lagged like the model) and fits their difference r [rad] to the lagged
articulation phi over the last ``fit_s`` seconds: c = <phi r> / (<phi^2> + phi_eps^2)
[rad/rad] (a model on the wrong ground errs in proportion to phi; phi_eps keeps c at 0 on
straights). The prediction follows g + trust c phi over the horizon: ``trust`` < 1 is the
caution, a measured discrepancy is believed only in part, as the kinematic-slip prediction's
ratio hold (alpha = rho phi) is blended into the gray box. Candidates, measurements and the
choice: docs/decisions/0005-cautious-mpc.md.
"""

from __future__ import annotations

import math

import numpy as np

from adt.controller.models import GrayBoxPrediction, SideslipModel
from adt.controller.settings import MpcSettings
from adt.numeric import FloatArray


class CautiousGrayBoxPrediction(GrayBoxPrediction):
    """The gray-box prediction (eq. 6) plus the trusted share of the measured error.

    ``Ts`` [s]: time between :meth:`measure` calls; ``fit_s`` [s]: the fit's memory;
    ``trust`` (0..1): the share of the fitted correction used; ``phi_eps`` [rad]: the fit's
    regularisation; ``gain_max`` [rad/rad]: bound of the used slope. The model's name stays
    ``graybox`` (the reports compare it with the plain gray box by the run's settings).

    >>> import numpy as np
    >>> class Zero:
    ...     def mean_and_gradient(self, z):
    ...         return np.zeros(len(z)), np.zeros((len(z), 3))
    >>> m = CautiousGrayBoxPrediction(Zero(), Ts=0.3, trust=0.5)
    >>> for k in range(200):  # the truck slips alpha = -0.1 phi; the model says 0
    ...     phi = 0.3 * np.sin(0.1 * k)
    ...     m.measure(np.array([0, 0, 0, phi, 0, 4.0]), -0.1 * phi)
    >>> round(m.gain, 3)  # rad/rad: half of -0.1, less the regularisation
    -0.047
    """

    def __init__(self, model: SideslipModel, Ts: float, fit_s: float = 15.0,
                 trust: float = 0.5, phi_eps: float = 0.05, gain_max: float = 0.2,
                 lag_s: float | None = None) -> None:
        super().__init__(model, lag_s=lag_s)
        if not (Ts > 0.0 and fit_s > 0.0 and phi_eps > 0.0 and gain_max >= 0.0):
            raise ValueError("Ts, fit_s, phi_eps must be > 0 and gain_max >= 0")
        if not 0.0 <= trust <= 1.0:
            raise ValueError(f"trust must be in [0, 1], got {trust}")
        self.trust = trust
        self.gain_max = gain_max
        self._k_fit = -math.expm1(-Ts / fit_s)
        self._k_lag = 1.0 if self.lag_s == 0.0 else -math.expm1(-Ts / self.lag_s)
        self._eps2 = phi_eps * phi_eps
        self._a_model: float | None = None  # g along the measured states, lagged [rad]
        self._phi_lag = 0.0
        self._sxy = 0.0
        self._sxx = 0.0
        self.gain = 0.0
        """the used slope trust c [rad/rad] (alpha = g + gain phi), as of the last call"""

    @classmethod
    def from_settings(cls, model: SideslipModel, settings: MpcSettings
                      ) -> CautiousGrayBoxPrediction:
        """The cautious prediction of ``settings`` (``Ts``, ``cautious_fit_s``,
        ``cautious_trust``)."""
        return cls(model, settings.Ts, settings.cautious_fit_s, settings.cautious_trust)

    def reset(self) -> None:
        """A new run: the fit starts afresh (no correction until it has measured)."""
        super().reset()
        self._a_model = None
        self._phi_lag = 0.0
        self._sxy = 0.0
        self._sxx = 0.0
        self.gain = 0.0

    def measure(self, x: FloatArray, alpha: float) -> None:
        """Update the fit from the measured state x (6,) and alpha [rad]; a non-finite
        alpha or (phi, omega, vx) leaves it as it was."""
        super().measure(x, alpha)
        xx = np.asarray(x, dtype=float)
        if not (math.isfinite(alpha) and np.all(np.isfinite(xx[3:6]))):
            return
        g = float(self._static(xx[None, :]).alpha[0])
        phi = float(xx[3])
        if self._a_model is None:
            self._a_model, self._phi_lag = g, phi
        else:
            self._a_model += self._k_lag * (g - self._a_model)
            self._phi_lag += self._k_lag * (phi - self._phi_lag)
        r = float(alpha) - self._a_model
        self._sxy += self._k_fit * (self._phi_lag * r - self._sxy)
        self._sxx += self._k_fit * (self._phi_lag * self._phi_lag - self._sxx)
        c = self.trust * self._sxy / (self._sxx + self._eps2)
        self.gain = min(max(c, -self.gain_max), self.gain_max)

    def _target(self, g: FloatArray, grad: FloatArray, z: FloatArray, tau: FloatArray
                ) -> tuple[FloatArray, FloatArray]:
        """g + gain phi (n,) [rad] and its gradient (n, 3)."""
        if self.gain == 0.0:
            return g, grad
        out = grad.copy()
        out[:, 0] += self.gain
        return g + self.gain * z[:, 0], out

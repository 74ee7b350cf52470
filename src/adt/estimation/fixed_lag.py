"""A fixed-lag smoother on the online EKF: the last seconds re-estimated with what followed.

:class:`FixedLagEkf` is an :class:`~adt.estimation.online.OnlineEkf` that keeps its last
``window_s`` seconds of steps (prior and posterior of each predict step) and runs the
compiled RTS backward pass for the means (:func:`adt.estimation.kernel.rts_means`) over them
on request: ~0.1 ms for 2 s at 100 Hz. A state
``d`` seconds old is then estimated from ``d`` seconds of later measurements too, so its
sideslip is no longer the filter's lagging, noisy alpha: on the closed loop's sensors the
error of the lag-model labels drops from ~0.86 deg (filtered) to ~0.23 deg at 1.5 s
(``docs/decisions/0004-online-adaptation.md``). Memory is fixed by the window.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adt.errors import ConfigError
from adt.estimation.kernel import rts_means
from adt.estimation.models import NS
from adt.estimation.online import OnlineEkf
from adt.estimation.settings import EkfSettings
from adt.vehicle.params import KinematicParams

FloatArray = NDArray[np.float64]


class FixedLagEkf(OnlineEkf):
    """The online EKF with its last ``window_s`` [s] of steps kept for smoothing.

    ``max_steps`` bounds the memory (the ring holds at most that many predict steps; the
    window is the shorter of the two). Use it exactly like :class:`OnlineEkf`: a step is
    one :meth:`predict` and the fusions that follow it.
    """

    def __init__(
        self, params: KinematicParams, settings: EkfSettings, lever_arm: tuple[float, float],
        x0: ArrayLike, window_s: float = 2.0, max_steps: int = 1000,
    ) -> None:
        super().__init__(params, settings, lever_arm, x0)
        if not 0.0 < window_s <= 60.0 or max_steps < 2:
            raise ConfigError("a fixed-lag window needs 0 < window_s <= 60 s and >= 2 steps")
        self.window_s = float(window_s)
        self.time = 0.0
        """seconds since the start (the sum of the predict steps) [s]"""
        m = int(max_steps)
        self._t = np.zeros(m)
        self._x_prior = np.zeros((m, NS))
        self._P_prior = np.zeros((m, NS, NS))
        self._x_post = np.zeros((m, NS))
        self._P_post = np.zeros((m, NS, NS))
        self._head = 0  # slot of the newest step
        self._count = 0  # steps held (their posteriors: all but the newest, which is self.x)

    def predict(self, dt: float) -> None:
        """Close the current step (its posterior is the present state), then predict."""
        if not dt > 0.0:
            return
        m = self._t.shape[0]
        if self._count:
            self._x_post[self._head] = self.x
            self._P_post[self._head] = self.P
        super().predict(dt)
        self.time += float(dt)
        self._head = (self._head + 1) % m if self._count else 0
        self._count = min(self._count + 1, m)
        h = self._head
        self._t[h] = self.time
        self._x_prior[h] = self.x
        self._P_prior[h] = self.P

    def smoothed(self) -> tuple[FloatArray, FloatArray]:
        """(t (n,) [s], states (n, 7)), SI, of the steps in the last ``window_s`` seconds,
        oldest first, smoothed with everything fused since; the newest row is the filter's
        present estimate."""
        m = self._t.shape[0]
        n = self._count
        if n == 0:
            return np.zeros(0), np.zeros((0, NS))
        idx = (self._head - np.arange(n)[::-1]) % m
        idx = idx[self._t[idx] >= self.time - self.window_s - 1e-9]
        x_post = self._x_post[idx]
        P_post = self._P_post[idx]
        x_post[-1], P_post[-1] = self.x, self.P
        t = self._t[idx]
        xs = np.empty_like(x_post)
        rts_means(t, self._x_prior[idx], self._P_prior[idx], x_post, P_post, self.params.l1,
                  self.params.l2, xs)
        return t, xs

"""A fixed-lag smoother on the online EKF: the last seconds re-estimated with what followed.

:class:`FixedLagEkf` is an :class:`~adt.estimation.online.OnlineEkf` that keeps its last
``window_s`` seconds of steps (prior and posterior of each predict step) and runs the
compiled RTS backward pass for the means (:func:`adt.estimation.compiled.rts_means`) over them
on request (~0.1 ms for 2 s at 100 Hz on a 2-core machine). A state ``d`` seconds old is
then estimated from ``d`` seconds of later measurements too, so its sideslip is no longer
the filter's lagging, noisy alpha: on the closed loop's sensors the error of the lag-model
labels drops from ~0.86 deg (filtered) to ~0.23 deg at 1.5 s
(``docs/decisions/0004-online-adaptation.md``). Memory is fixed by the window.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from adt.errors import ConfigError
from adt.estimation.compiled import rts_means
from adt.estimation.models import NS
from adt.estimation.online import OnlineEkf
from adt.estimation.settings import EkfSettings
from adt.numeric import FloatArray
from adt.vehicle import KinematicParams


class FixedLagEkf(OnlineEkf):
    """The online EKF with its last ``window_s`` [s] of steps kept for smoothing.

    ``max_steps`` bounds the memory (at most that many predict steps are kept, in buffers
    of twice that length; the window is the shorter of the two). Use it exactly like
    :class:`OnlineEkf`: a step is one :meth:`predict` and the fusions that follow it.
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
        self._m = m
        # linear buffers of twice the capacity: the window is always one contiguous slice
        # (no copy per smoothing); when full, the newest m - 1 steps move to the front
        self._t = np.zeros(2 * m)
        self._x_prior = np.zeros((2 * m, NS))
        self._P_prior = np.zeros((2 * m, NS, NS))
        self._x_post = np.zeros((2 * m, NS))
        self._P_post = np.zeros((2 * m, NS, NS))
        self._end = 0  # one past the newest step
        self._start = 0  # the oldest step held

    def predict(self, dt: float) -> None:
        """Close the current step (its posterior is the present state), then predict."""
        if not dt > 0.0:
            return
        if self._end:
            self._x_post[self._end - 1] = self.x
            self._P_post[self._end - 1] = self.P
        super().predict(dt)
        self.time += float(dt)
        if self._end == self._t.shape[0]:
            keep = self._m - 1
            for a in (self._t, self._x_prior, self._P_prior, self._x_post, self._P_post):
                a[:keep] = a[self._end - keep:self._end]
            self._start, self._end = 0, keep
        h = self._end
        self._t[h] = self.time
        self._x_prior[h] = self.x
        self._P_prior[h] = self.P
        self._end = h + 1
        self._start = max(self._start, self._end - self._m)

    def smoothed(self) -> tuple[FloatArray, FloatArray]:
        """(t (n,) [s], states (n, 7)), SI, of the steps in the last ``window_s`` seconds,
        oldest first, smoothed with everything fused since; the newest row is the filter's
        present estimate."""
        end = self._end
        if end == 0:
            return np.zeros(0), np.zeros((0, NS))
        # the newest step's posterior so far is the present state (overwritten when the
        # step is closed)
        self._x_post[end - 1] = self.x
        self._P_post[end - 1] = self.P
        t_all = self._t[self._start:end]
        lo = self._start + int(np.searchsorted(t_all, self.time - self.window_s - 1e-9))
        t = self._t[lo:end].copy()
        xs = np.empty((end - lo, NS))
        rts_means(t, self._x_prior[lo:end], self._P_prior[lo:end], self._x_post[lo:end],
                  self._P_post[lo:end], self.params.l1, self.params.l2, xs)
        return t, xs

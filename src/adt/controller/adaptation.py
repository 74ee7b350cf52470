"""The closed loop with online adaptation: the estimator's alpha teaches the gray-box model.

:class:`AdaptingFeedback` wraps the loop's :class:`~adt.controller.closed_loop.StateEstimator`
(the onboard EKF for ``--feedback ekf``): it samples the estimate at 10 Hz, turns it into
fixed-lag labels (:class:`adt.sideslip.adapt.LagLabeller`) and offers them to the
:class:`adt.sideslip.adapt.AdaptiveSideslip` that the gray-box MPC predicts with, so the
next MPC call already uses what was learnt. The time spent learning is measured.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from adt.controller.closed_loop import StateEstimator
from adt.controller.plant import Plant
from adt.sideslip.adapt import AdaptiveSideslip, LagLabeller

FloatArray = NDArray[np.float64]


@dataclass
class AdaptationStats:
    """What one run learnt: labels offered and taken, support points held, points replaced,
    and the wall time spent learning ``learn_s`` [s]."""

    labels_seen: int = 0
    labels_taken: int = 0
    support_points: int = 0
    replaced: int = 0
    learn_s: float = 0.0


class AdaptingFeedback:
    """A StateEstimator that passes ``inner``'s estimate through and teaches ``model``.

    ``sample_every``: plant steps between samples of the estimate (10 at 10 ms: 10 Hz);
    ``warmup_s`` [s]: no label from the estimator's first seconds (it starts at alpha = 0).
    """

    def __init__(self, inner: StateEstimator, model: AdaptiveSideslip,
                 labeller: LagLabeller | None = None, sample_every: int = 10,
                 warmup_s: float = 5.0) -> None:
        self.inner = inner
        self.model = model
        self.labeller = labeller or model.labeller()
        self.sample_every = sample_every
        self.warmup_s = warmup_s
        self.stats = AdaptationStats()
        self._steps = 0
        self._t = 0.0

    def reset(self, plant: Plant) -> None:
        """A new run: the inner estimator restarts (the model keeps what it learnt)."""
        self.inner.reset(plant)
        self._steps = 0
        self._t = 0.0

    def update(self, plant: Plant) -> None:
        """The inner update; every ``sample_every`` steps, label and learn."""
        self.inner.update(plant)
        self._steps += 1
        self._t += float(plant.dt)
        if self._steps % self.sample_every:
            return
        t0 = time.perf_counter()
        x, alpha = self.inner.estimate()
        if self._t >= self.warmup_s and np.all(np.isfinite(x)):
            for z, target in self.labeller.push(self._t, x[3:6], alpha):
                self.model.observe(z, target)
        m = self.model
        self.stats = AdaptationStats(m.labels_seen, m.labels_taken, m.n, m.replaced,
                                     self.stats.learn_s + time.perf_counter() - t0)

    def estimate(self) -> tuple[FloatArray, float]:
        """The inner estimator's state (6,) and alpha [rad]."""
        return self.inner.estimate()

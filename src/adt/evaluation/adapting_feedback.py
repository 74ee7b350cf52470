"""The closed loop with online adaptation: the estimator's alpha teaches the gray-box model.

:class:`AdaptingFeedback` wraps the loop's :class:`~adt.evaluation.closed_loop.StateEstimator`
(the onboard EKF for ``--feedback ekf``). When the estimator has a fixed-lag smoother
(:class:`SmoothingEstimator`, as :class:`~adt.evaluation.ekf_feedback.EkfFeedback` has), each
label comes from the smoothed recent past; otherwise the estimate is sampled at 10 Hz (exact
for truth feedback). The labels (:class:`adt.sideslip.adapt.LagLabeller`) go to the
:class:`adt.sideslip.adapt.AdaptiveSideslip` that the gray-box MPC predicts with, so the
next MPC call already uses what was learnt. The time spent learning is measured.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from adt.errors import ConfigError
from adt.evaluation.closed_loop import StateEstimator
from adt.evaluation.plant import Plant
from adt.numeric import FloatArray
from adt.sideslip import AdaptiveSideslip, LagLabeller


@runtime_checkable
class SmoothingEstimator(StateEstimator, Protocol):
    """A state estimator that can also re-estimate its recent past (a fixed-lag smoother)
    over its last ``smoother_window_s`` [s]."""

    smoother_window_s: float

    def smoothed(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(t (n,) [s] since the run's start, states (n, 6) SI, alpha (n,) [rad])."""
        ...


@dataclass
class AdaptationStats:
    """What one run learnt: labels offered and taken, support points held, points replaced,
    the wall time spent learning ``learn_s`` [s]; labels refused by reason, labels whose
    innovation was clipped, the longest run of refused labels and whether the estimator is
    suspect at the end (:attr:`adt.sideslip.adapt.AdaptiveSideslip.estimator_suspect`)."""

    labels_seen: int = 0
    labels_taken: int = 0
    support_points: int = 0
    replaced: int = 0
    learn_s: float = 0.0
    labels_refused: dict[str, int] = field(default_factory=dict)
    labels_clipped: int = 0
    longest_refused_run: int = 0
    estimator_suspect: bool = False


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
        self._smoother = inner if isinstance(inner, SmoothingEstimator) else None
        lab = self.labeller
        if (self._smoother is not None
                and lab.delay_s + lab.half > self._smoother.smoother_window_s + 1e-9):
            raise ConfigError(
                f"labels {lab.delay_s:g} s old with a +- {lab.half:g} s window need "
                f"{lab.delay_s + lab.half:g} s of smoothed past; the estimator keeps "
                f"{self._smoother.smoother_window_s:g} s")
        self._steps = 0
        self._t = 0.0

    def reset(self, plant: Plant) -> None:
        """A new run: the inner estimator and the labeller restart (time starts at 0
        again); the model keeps what it learnt, its discrepancy gate included."""
        self.inner.reset(plant)
        self.labeller = self.model.labeller()
        self._steps = 0
        self._t = 0.0

    def update(self, plant: Plant) -> None:
        """The inner update; when a label is due, label and learn."""
        self.inner.update(plant)
        self._steps += 1
        self._t += float(plant.dt)
        if self._smoother is not None:
            # smooth only when a label falls due (once per label period)
            if (self._t < self.warmup_s + self.labeller.delay_s
                    or not self.labeller.due(self._t)):
                return
            t0 = time.perf_counter()
            t, xs, alpha_s = self._smoother.smoothed()
            k = int(np.searchsorted(t, self.warmup_s))  # t increases: no label from warm-up
            for label in self.labeller.push_window(t[k:], xs[k:, 3:6], alpha_s[k:]):
                self.model.observe(label.z, label.target, label.rate)
        else:
            if self._steps % self.sample_every:
                return
            t0 = time.perf_counter()
            x, alpha = self.inner.estimate()
            if self._t >= self.warmup_s and np.all(np.isfinite(x)):
                for label in self.labeller.push(self._t, x[3:6], alpha):
                    self.model.observe(label.z, label.target, label.rate)
        m = self.model
        self.stats = AdaptationStats(m.labels_seen, m.labels_taken, m.n, m.replaced,
                                     self.stats.learn_s + time.perf_counter() - t0,
                                     dict(m.labels_refused), m.labels_clipped,
                                     m.longest_refused_run, m.estimator_suspect)

    def estimate(self) -> tuple[FloatArray, float]:
        """The inner estimator's state (6,) and alpha [rad]."""
        return self.inner.estimate()

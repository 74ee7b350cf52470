"""Online adaptation of the sideslip model on the truck: a residual GP under a fixed budget.

The registered model g0 (:class:`~adt.sideslip.runtime.SideslipRuntime`) stays as it is and
becomes the prior mean of a second, small exact GP r on the residuals of new labels:
g(z) = g0(z) + r(z). Where the truck has driven, r's labels override g0; elsewhere g is g0.
Learning starts only where the model is shown wrong: the labels wait until the RMS of the
last ``gate_window`` innovations (label - g, each taken before learning from it) exceeds
``discrepancy_rms``, the spread that label error plus the base model's own error give on its
training road; then the waiting labels and the following ones are learnt. On the training
road the model thus stayed as registered in the measured runs (not a guarantee: a stretch
of 30 labels above the threshold opens the gate). r holds at most ``budget`` support points. A label
is taken when it is informative (r's posterior variance there is high, or the label
disagrees with g by more than its noise); it
replaces the nearest held point when one lies within ``replace_radius`` (dense data: the
newest wins), else the oldest point once the budget is full. r's inverse Gram matrix
(K + s^2 I)^-1 is updated in place with O(n^2) block formulas (no refit); it is recomputed
from scratch every ``refresh_every`` updates to bound rounding drift. Deterministic: no
randomness at all.

Every label is hostile until shown otherwise (it comes from an estimator that can diverge):
one whose target lies beyond ``alpha_bound``, whose rate lies beyond ``rate_bound`` or whose
input lies beyond ``domain_margin`` of the base model's box is refused and counted by
reason (:attr:`AdaptiveSideslip.labels_refused`); a run of ``refused_run_alarm`` refused
labels in a row sets :attr:`AdaptiveSideslip.estimator_suspect` (the estimator has failed,
which the controller should know). A taken label's innovation (label - g) is clipped to
``max_innovation``, which bounds what one label moves the mean at its own point, and what it
adds to the discrepancy gate; the mean is held within +- ``alpha_bound`` everywhere, so no
sequence of labels makes it non-finite or larger than the training bound.

Labels come from the onboard estimator through :class:`LagLabeller`, a fixed-lag smoother:
a local linear fit of alpha over +- ``half_window_s`` around a time ``delay_s`` in the past
gives alpha and dalpha/dt there, and the target of the static map is alpha + T dalpha/dt
(T = the model's lag, :mod:`adt.sideslip.lag`).

numpy and :mod:`adt.errors` only: this runs on the truck.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adt.errors import ConfigError
from adt.numeric import FloatArray
from adt.sideslip.runtime import SideslipRuntime

BoolArray = NDArray[np.bool_]

Z95 = 1.959963984540054

REFUSAL_REASONS = ("non_finite", "alpha_bound", "rate_bound", "domain")
"""Why a label is refused: a non-finite input or target, |target| > ``alpha_bound``,
|dalpha/dt| > ``rate_bound``, an input beyond ``domain_margin`` of the box."""


class Label(NamedTuple):
    """One label of the static map: input z (3,) (phi [rad], omega [rad/s], vx [m/s]), the
    target [rad] and the estimate's rate dalpha/dt there [rad/s] (None when unknown)."""

    z: FloatArray
    target: float
    rate: float | None = None


@dataclass(frozen=True)
class AdaptSettings:
    """How the residual GP learns.

    ``budget``: most support points; ``signal_std`` [rad]: prior std of the residual r;
    ``noise_std`` [rad]: std of a label's error; ``length_scale_factor``: r's length scales
    relative to the base model's; ``replace_radius``: in the base model's standardised
    input units, a held point this close to a new one is replaced by it; ``min_std`` [rad]:
    a label is skipped when r's latent std there is below this and the label agrees with g
    within ``agree_sigmas`` noise stds; ``refresh_every``: updates between exact
    recomputations of the inverse; ``calibration_window``: prequential errors kept for the
    online recalibration of the predictive std (:meth:`AdaptiveSideslip.predictive_std`);
    ``discrepancy_rms`` [rad] and ``gate_window`` (labels): learning opens while the RMS of
    the last ``gate_window`` innovations exceeds ``discrepancy_rms`` (0: always learn);
    ``label_*``: the :class:`LagLabeller`'s delay, half window and spacing [s].

    Bounds on hostile labels: ``alpha_bound`` [rad] (labels beyond are refused, the mean is
    held within it; training's bound, 15 deg), ``rate_bound`` [rad/s] (labels whose
    estimated dalpha/dt is beyond are refused), ``domain_margin`` (labels whose input lies
    more than this share of the box's width outside the box are refused),
    ``max_innovation`` [rad] (a taken label's innovation is clipped to it),
    ``refused_run_alarm`` (refused labels in a row that mark the estimator as suspect).
    """

    budget: int = 400
    signal_std: float = 0.02
    noise_std: float = 0.01
    length_scale_factor: float = 1.0
    replace_radius: float = 0.1
    min_std: float = 0.002
    agree_sigmas: float = 1.0
    refresh_every: int = 200
    calibration_window: int = 300
    discrepancy_rms: float = 0.0095
    gate_window: int = 30
    label_delay_s: float = 1.7
    label_half_window_s: float = 0.3
    label_every_s: float = 0.3
    alpha_bound: float = math.radians(15.0)
    rate_bound: float = math.radians(40.0)
    domain_margin: float = 0.25
    max_innovation: float = math.radians(2.0)
    refused_run_alarm: int = 10

    def __post_init__(self) -> None:
        if (self.budget < 1 or self.refresh_every < 1 or self.calibration_window < 10
                or self.gate_window < 1):
            raise ConfigError("budget, refresh_every and gate_window must be >= 1, "
                              "calibration_window >= 10")
        for name in ("signal_std", "noise_std", "length_scale_factor"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if min(self.replace_radius, self.min_std, self.agree_sigmas, self.discrepancy_rms) < 0:
            raise ConfigError("replace_radius, min_std, agree_sigmas and discrepancy_rms "
                              "must be >= 0")
        if not 0.0 < self.alpha_bound <= math.pi / 2:
            raise ConfigError(f"alpha_bound must be in (0, pi/2] rad, got {self.alpha_bound}")
        for name in ("rate_bound", "max_innovation"):
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise ConfigError(f"{name} must be a finite number > 0, got {value}")
        if not 0.0 <= self.domain_margin <= 10.0 or self.refused_run_alarm < 1:
            raise ConfigError("domain_margin must be in [0, 10] and refused_run_alarm >= 1")

    def as_dict(self) -> dict[str, float | int]:
        """The settings as plain JSON values."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


class AdaptiveSideslip:
    """g(z) = g0(z) + r(z): the base runtime plus the residual GP learnt while driving.

    Same interface as :class:`SideslipRuntime` for the controller: ``mean``,
    ``mean_and_gradient``, ``variance``, ``clamp``, ``lag_s``; z is (3,) or (b, 3) of
    (phi [rad], omega [rad/s], vx [m/s]), alpha in rad. Memory is fixed by the budget.
    """

    def __init__(self, base: SideslipRuntime, settings: AdaptSettings | None = None) -> None:
        self.base = base
        self.settings = s = settings or AdaptSettings()
        self.lag_s = base.lag_s
        """the lag of the sideslip behind g [s] (the base model's)"""
        self.metadata: dict[str, Any] = dict(base.metadata)
        self._offset = base._offset
        self._std_scale = base.input_scale
        self._inv_cscale = 1.0 / (base._cscale * s.length_scale_factor)
        self._sf2 = s.signal_std ** 2
        self._s2 = s.noise_std ** 2
        m = s.budget
        self._z = np.zeros((m, 3))  # support inputs (SI)
        self._u = np.zeros((m, 3))  # scaled inputs of r's kernel
        self._y = np.zeros(m)  # residual labels [rad]
        self._age = np.zeros(m, dtype=np.int64)  # when each point came (label count)
        self._minv = np.zeros((m, m))  # (K + s^2 I)^-1 of the active block
        self._w = np.zeros(m)
        self.n = 0
        """support points held now"""
        self.labels_seen = 0
        self.labels_taken = 0
        self.replaced = 0
        self.labels_refused: dict[str, int] = dict.fromkeys(REFUSAL_REASONS, 0)
        """labels refused, by reason (:data:`REFUSAL_REASONS`)"""
        self.labels_clipped = 0
        """labels taken with their innovation clipped to ``max_innovation``"""
        self.refused_run = 0
        """refused labels in a row now"""
        self.longest_refused_run = 0
        self._updates = 0
        lo, hi = base.box
        self.box: tuple[FloatArray, FloatArray] = (lo.copy(), hi.copy())
        """the domain: the base model's box (g0 is not trusted beyond it)"""
        width = hi - lo
        self._accept_box = (lo - s.domain_margin * width, hi + s.domain_margin * width)
        self._zerr: deque[float] = deque(maxlen=s.calibration_window)
        self._innov2: deque[float] = deque(maxlen=s.gate_window)
        self._waiting: deque[tuple[FloatArray, float]] = deque(maxlen=s.gate_window)
        self.learning = s.discrepancy_rms == 0.0
        """whether the discrepancy gate is open now (labels are being learnt)"""

    # ---- the residual GP's kernel -----------------------------------------------------------
    def _scaled(self, z: FloatArray) -> FloatArray:
        return (z - self._offset) * self._inv_cscale

    def _k(self, u: FloatArray) -> FloatArray:
        """k_r(u, support) (b, n) for scaled points u (b, 3)."""
        n = self.n
        d2 = ((u[:, None, :] - self._u[None, :n, :]) ** 2).sum(axis=2)
        return self._sf2 * np.exp(-0.5 * d2)

    def residual(self, z: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(r(z) (b,) [rad], r's latent variance (b,) [rad^2]) for z (b, 3)."""
        zz = np.atleast_2d(np.asarray(z, dtype=np.float64))
        if self.n == 0:
            return np.zeros(zz.shape[0]), np.full(zz.shape[0], self._sf2)
        k = self._k(self._scaled(zz))
        n = self.n
        kb = k @ self._minv[:n, :n]
        var = np.maximum(self._sf2 - np.einsum("ij,ij->i", kb, k), 0.0)
        return k @ self._w[:n], var

    # ---- evaluation (the controller's interface) -------------------------------------------
    def mean(self, z: ArrayLike) -> FloatArray:
        """alpha [rad] = g0(z) + r(z), held within +- ``alpha_bound``: () for z (3,), (b,)
        for z (b, 3)."""
        zz = np.asarray(z, dtype=np.float64)
        g0 = np.asarray(self.base.mean(zz), dtype=np.float64)
        if self.n == 0:
            return self._bounded(g0)
        r = np.atleast_2d(zz)
        k = self._k(self._scaled(r))
        out = g0 + (k @ self._w[: self.n]).reshape(g0.shape)
        return self._bounded(out)

    def _bounded(self, alpha: FloatArray) -> FloatArray:
        """alpha held within +- ``alpha_bound`` (NaN stays NaN: an input that was NaN)."""
        b = self.settings.alpha_bound
        return np.asarray(np.clip(alpha, -b, b))

    def mean_and_gradient(self, z: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(alpha, d alpha / dz) [rad, per (phi, omega, vx)]: ((), (3,)) or ((b,), (b, 3));
        where the bound holds alpha (:meth:`mean`), its gradient is zero."""
        zz = np.asarray(z, dtype=np.float64)
        a0, g0 = self.base.mean_and_gradient(zz)
        if self.n == 0:
            return self._bounded_with_gradient(np.asarray(a0), np.asarray(g0))
        r = np.atleast_2d(zz)
        u = self._scaled(r)
        n = self.n
        kw = self._k(u) * self._w[:n]  # (b, n)
        a = kw.sum(axis=1)
        # d/dz sum_i w_i k_i = sum_i w_i k_i (u_i - u) / cscale
        grad = (kw @ self._u[:n] - u * a[:, None]) * self._inv_cscale
        if zz.ndim == 1:
            return self._bounded_with_gradient(np.asarray(a0 + a[0]), g0 + grad[0])
        return self._bounded_with_gradient(a0 + a, g0 + grad)

    def _bounded_with_gradient(self, alpha: FloatArray, grad: FloatArray
                               ) -> tuple[FloatArray, FloatArray]:
        """The bound of :meth:`mean` and its gradient (zero where the bound holds alpha)."""
        b = self.settings.alpha_bound
        held = np.abs(alpha) > b
        if not np.any(held):
            return alpha, grad
        return (np.asarray(np.clip(alpha, -b, b)),
                np.where(np.asarray(held)[..., None], 0.0, grad))

    def variance(self, z: ArrayLike) -> FloatArray:
        """Latent variance [rad^2]: the base model's, shrunk where r has learnt
        (by r's posterior share var_r / sf_r^2): () for (3,), (b,) for (b, 3)."""
        zz = np.asarray(z, dtype=np.float64)
        v0 = np.atleast_1d(self.base.variance(zz))
        _, vr = self.residual(np.atleast_2d(zz))
        v = v0 * (vr / self._sf2)
        return np.asarray(v[0]) if zz.ndim == 1 else v

    def predictive_std(self, z: ArrayLike) -> FloatArray:
        """Calibrated std [rad] of a prediction of g at z: sqrt(variance + s0^2), scaled by
        the factor that puts 95 % of the recent prequential errors inside +- 1.96 std
        (:meth:`calibration_scale`); until 20 such errors are known, the registered
        model's own calibrated std (:meth:`SideslipRuntime.predictive_std`)."""
        zz = np.asarray(z, dtype=np.float64)
        if len(self._zerr) < 20:
            return np.asarray(self.base.predictive_std(zz))
        raw = self.raw_std(np.atleast_2d(zz))
        return np.asarray(self.calibration_scale() * (raw[0] if zz.ndim == 1 else raw))

    def calibration_scale(self) -> float:
        """The online recalibration factor of the raw std (the base model's
        ``variance_scale``, square-rooted, until 20 prequential errors are known)."""
        if len(self._zerr) < 20:
            return math.sqrt(self.base.variance_scale)
        return float(np.quantile(np.asarray(self._zerr), 0.95)) / Z95

    def labeller(self) -> LagLabeller:
        """A fresh :class:`LagLabeller` with this model's lag and the settings' timing."""
        s = self.settings
        return LagLabeller(self.lag_s, s.label_delay_s, s.label_half_window_s, s.label_every_s)

    def clamp(self, z: ArrayLike) -> tuple[FloatArray, BoolArray]:
        """z clipped into the domain, and whether it was outside: ((3,), ()) or batched."""
        zz = np.asarray(z, dtype=np.float64)
        zc = np.clip(zz, self.box[0], self.box[1])
        return zc, np.asarray(np.any(zc != zz, axis=-1))

    def outside(self, z: ArrayLike) -> NDArray[np.bool_]:
        """Whether z lies outside the domain: the base model's (:meth:`SideslipRuntime.outside`)
        unless within its domain radius of a point learnt here: () or (b,)."""
        zz = np.asarray(z, dtype=np.float64)
        out = np.atleast_1d(np.asarray(self.base.outside(zz), dtype=bool))
        dom = self.base.domain
        if self.n and dom is not None and out.any():
            u = (np.atleast_2d(zz) - self._offset) / self._std_scale
            held = (self._z[: self.n] - self._offset) / self._std_scale
            d2 = ((u[:, None, :] - held[None, :, :]) ** 2).sum(axis=2).min(axis=1)
            inside_box = ~np.atleast_1d(np.asarray(self.clamp(zz)[1], dtype=bool))
            out &= ~(inside_box & (d2 <= dom.radius**2))
        return np.asarray(out[0]) if zz.ndim == 1 else out

    @property
    def n_support(self) -> int:
        """Support points of the base model and of r together."""
        return self.base.n_support + self.n

    # ---- learning --------------------------------------------------------------------------
    def record_error(self, error: float, raw_std: float) -> None:
        """Record one prequential error [rad] of a prediction whose uncalibrated std was
        ``raw_std`` [rad] (for :meth:`calibration_scale`)."""
        if raw_std > 0.0 and math.isfinite(error) and math.isfinite(raw_std):
            self._zerr.append(abs(error) / raw_std)

    def raw_std(self, z: ArrayLike, base_variance: ArrayLike | None = None) -> FloatArray:
        """Uncalibrated std [rad] (b,) at z (b, 3): sqrt(variance + s0^2); ``base_variance``
        [rad^2] (b,) the base's latent variance when already known (it costs O(n0^2))."""
        zz = np.atleast_2d(np.asarray(z, dtype=np.float64))
        v0 = (np.asarray(self.base.variance(zz)) if base_variance is None
              else np.asarray(base_variance, dtype=np.float64))
        vr = self.residual(zz)[1]
        return np.asarray(np.sqrt(v0 * (vr / self._sf2) + self.base.noise_variance))

    @property
    def estimator_suspect(self) -> bool:
        """Whether the last ``refused_run_alarm`` labels or more were all refused: the
        estimator that makes them has most likely failed."""
        return self.refused_run >= self.settings.refused_run_alarm

    def refusal(self, z: FloatArray, target: float, rate: float | None = None) -> str | None:
        """Why a label (z (3,) SI, target [rad], rate [rad/s] or None) would be refused
        (one of :data:`REFUSAL_REASONS`), or None when it is acceptable."""
        s = self.settings
        if not (np.all(np.isfinite(z)) and math.isfinite(target)
                and (rate is None or math.isfinite(rate))):
            return "non_finite"
        if abs(target) > s.alpha_bound:
            return "alpha_bound"
        if rate is not None and abs(rate) > s.rate_bound:
            return "rate_bound"
        if np.any(z < self._accept_box[0]) or np.any(z > self._accept_box[1]):
            return "domain"
        return None

    def observe(self, z: ArrayLike, target: float, rate: float | None = None) -> bool:
        """Offer one label: the static map's target g(z) [rad] at z (3,) (phi [rad], omega
        [rad/s], vx [m/s]), with the estimate's dalpha/dt [rad/s] there when known. Returns
        whether it (or a waiting one) was taken into the support: labels wait while the
        discrepancy gate is closed; a refused label (:meth:`refusal`) is counted in
        :attr:`labels_refused` and never learnt."""
        try:
            zz = np.asarray(z, dtype=np.float64).reshape(3)
            y_full = float(target)
        except (TypeError, ValueError):
            zz, y_full = np.full(3, np.nan), math.nan
        self.labels_seen += 1
        reason = self.refusal(zz, y_full, None if rate is None else float(rate))
        if reason is not None:
            self.labels_refused[reason] += 1
            self.refused_run += 1
            self.longest_refused_run = max(self.longest_refused_run, self.refused_run)
            return False
        self.refused_run = 0
        s = self.settings
        if s.discrepancy_rms > 0.0:
            innovation = y_full - float(self.mean(zz))
            innovation = max(-s.max_innovation, min(s.max_innovation, innovation))
            self._innov2.append(innovation * innovation)
            self._waiting.append((zz.copy(), y_full))
            rms = math.sqrt(sum(self._innov2) / len(self._innov2))
            self.learning = (len(self._innov2) == s.gate_window
                             and rms > s.discrepancy_rms)
            if not self.learning:
                return False
            taken = False
            while self._waiting:
                taken = self._learn(*self._waiting.popleft()) or taken
            return taken
        return self._learn(zz, y_full)

    def _learn(self, zz: FloatArray, y_full: float) -> bool:
        """Take one label into r unless r is already sure there and agrees."""
        s = self.settings
        g0 = float(self.base.mean(zz))
        r, vr = self.residual(zz[None, :])
        innovation = y_full - g0 - float(r[0])
        if (math.sqrt(float(vr[0])) < s.min_std
                and abs(innovation) < s.agree_sigmas * s.noise_std):
            return False
        if abs(innovation) > s.max_innovation:  # one label moves g here by at most this
            self.labels_clipped += 1
            y_full = g0 + float(r[0]) + math.copysign(s.max_innovation, innovation)
        u = self._scaled(zz[None, :])[0]
        y = y_full - g0
        slot = self._choose_slot(zz)
        if slot is not None:
            self._remove(slot)
            self.replaced += 1
        self._append(zz, u, y)
        self.labels_taken += 1
        self._updates += 1
        if self._updates % s.refresh_every == 0:
            self._refresh()
        self._w[: self.n] = self._minv[: self.n, : self.n] @ self._y[: self.n]
        self._hold_step(u, float(r[0]))
        return True

    def _hold_step(self, u: FloatArray, r_before: float) -> None:
        """Keep the step of r at the new point's own input within +- ``max_innovation`` of
        ``r_before`` [rad] (a replaced neighbour can move it further than the clipped label
        alone): r there is linear in the new label, with slope k(u)^T (K + s^2 I)^-1 e_new
        in (0, 1], so the new label is moved to give the bound exactly."""
        n, c = self.n, self.settings.max_innovation
        k = self._k(u[None, :])[0]
        step = float(k @ self._w[:n]) - r_before
        slope = float(k @ self._minv[:n, n - 1])
        if abs(step) <= c or not slope > 0.0:
            return
        self._y[n - 1] -= (step - math.copysign(c, step)) / slope
        self._w[:n] = self._minv[:n, :n] @ self._y[:n]

    def _choose_slot(self, z: FloatArray) -> int | None:
        """The held point a new one at z replaces: the nearest within the radius, else the
        oldest when the budget is full, else none."""
        n = self.n
        if n == 0:
            return None
        d = np.sqrt((((self._z[:n] - z) / self._std_scale) ** 2).sum(axis=1))
        i = int(np.argmin(d))
        if d[i] <= self.settings.replace_radius:
            return i
        if n >= self.settings.budget:
            return int(np.argmin(self._age[:n]))
        return None

    def _remove(self, i: int) -> None:
        """Drop point i: swap it to the end of the active block, then the Schur update."""
        n = self.n
        j = n - 1
        if i != j:
            for a in (self._z, self._u):
                a[[i, j]] = a[[j, i]]
            for v in (self._y, self._age):
                v[[i, j]] = v[[j, i]]
            m = self._minv
            m[[i, j], :n] = m[[j, i], :n]
            m[:n, [i, j]] = m[:n, [j, i]]
        m = self._minv
        b = m[:j, j].copy()
        blk = m[:j, :j]
        blk -= np.outer(b * (1.0 / m[j, j]), b)  # one n x n temporary (memory-bound)
        m[j, :n] = 0.0
        m[:n, j] = 0.0
        self.n = j

    def _append(self, z: FloatArray, u: FloatArray, y: float) -> None:
        """Add one point with the block-inverse formula."""
        n = self.n
        m = self._minv
        if n:
            k = self._k(u[None, :])[0]
            b = m[:n, :n] @ k
            d = self._sf2 + self._s2 - float(k @ b)
            d = max(d, 1e-12 * self._sf2)
            blk = m[:n, :n]
            blk += np.outer(b * (1.0 / d), b)
            m[:n, n] = -b / d
            m[n, :n] = -b / d
            m[n, n] = 1.0 / d
        else:
            m[0, 0] = 1.0 / (self._sf2 + self._s2)
        self._z[n], self._u[n], self._y[n] = z, u, y
        self._age[n] = self.labels_seen
        self.n = n + 1

    def _refresh(self) -> None:
        """Recompute the inverse exactly (Cholesky), bounding the updates' rounding drift."""
        n = self.n
        k = self._k(self._u[:n]) + self._s2 * np.eye(n)
        li = np.linalg.inv(np.linalg.cholesky(k))
        self._minv[:n, :n] = li.T @ li

    # ---- export ----------------------------------------------------------------------------
    def export(self, extra: Mapping[str, Any] | None = None
               ) -> tuple[dict[str, FloatArray], dict[str, Any]]:
        """(arrays, metadata) of the adapted model as ordinary kernel data
        (:mod:`adt.sideslip.kernel_format`): the support points of g0 and r together, r's
        weights rescaled to g0's kernel; the variance rows are g0's (``var_neg`` padded with
        zeros for r's points, a compact ``variance_factor`` too), the box is the base's. The
        metadata say how it was adapted (``adaptation``); its std is what
        :meth:`predictive_std` gives: with 20 or more prequential errors the raw std times
        the online factor (``variance_scale``, the base's ``std_calibration`` dropped), else
        the base's calibration as it is."""
        b = self.base
        n = self.n
        ls_b = b.length_scales.copy()
        if n and self.settings.length_scale_factor != 1.0:
            raise ConfigError("a residual GP with its own length scales is not one kernel: "
                              "export needs length_scale_factor = 1")
        self._check_export_bound()
        w_r = self._w[:n] * (self._sf2 / b.signal_variance)
        arrays: dict[str, FloatArray] = {
            "support": np.vstack([b.support, self._z[:n]]),
            "weights": np.concatenate([b._w, w_r]),
            "mean": np.asarray(b.prior_mean),
            "length_scales": ls_b,
            "signal_variance": np.asarray(b.signal_variance),
            "noise_variance": np.asarray(b.noise_variance),
            "input_offset": b._offset.copy(),
            "input_scale": b.input_scale.copy(),
            "var_neg": np.hstack([b._var_neg, np.zeros((b._var_neg.shape[0], n),
                                                       dtype=b._var_neg.dtype)]),
            "var_pos": np.hstack([b._var_pos, np.zeros((b._var_pos.shape[0], n),
                                                       dtype=b._var_pos.dtype)]),
            "box_min": self.box[0].copy(),
            "box_max": self.box[1].copy(),
        }
        meta = {k: v for k, v in b.metadata.items() if k not in ("format", "format_version")}
        if isinstance(meta.get("variance_factor"), dict):  # a compact factor, padded as above
            meta["variance_factor"] = {**meta["variance_factor"],
                                       "of": int(arrays["support"].shape[0])}
        if len(self._zerr) >= 20:
            # the online factor applies to the raw std, not to the base's calibration
            meta.pop("std_calibration", None)
            meta.pop("calibration", None)
            meta["variance_scale"] = self.calibration_scale() ** 2
        meta["adaptation"] = {
            "settings": self.settings.as_dict(), "support_points_added": n,
            "labels_seen": self.labels_seen, "labels_taken": self.labels_taken,
            "replaced": self.replaced, **dict(extra or {}),
        }
        return arrays, meta


    def _check_export_bound(self) -> None:
        """The exported kernel has no output bound: refuse one whose mean leaves +-
        ``alpha_bound`` (or the base's own extreme, if that is larger) on a 9^3 grid of the
        box and at every support point."""
        if self.n == 0:
            return
        lo, hi = self.box
        axes = [np.linspace(lo[i], hi[i], 9) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        probe = np.vstack([grid, self.base.support, self._z[: self.n]])
        g0 = np.asarray(self.base.mean(probe), dtype=np.float64)
        g = g0 + self._k(self._scaled(probe)) @ self._w[: self.n]
        limit = max(self.settings.alpha_bound, float(np.max(np.abs(g0))))
        worst = int(np.argmax(np.abs(g)))
        if not (np.all(np.isfinite(g)) and abs(float(g[worst])) <= limit + 1e-12):
            phi, omega, vx = probe[worst]
            raise ConfigError(
                f"the adapted model's alpha reaches {math.degrees(float(g[worst])):.1f} deg at "
                f"phi {math.degrees(phi):.1f} deg, omega {math.degrees(omega):.1f} deg/s, vx "
                f"{vx:.2f} m/s, beyond its bound of {math.degrees(limit):.1f} deg: not exported")


class LagLabeller:
    """Fixed-lag labels of the static map from an estimate of alpha.

    Feed it either causal samples (t [s], z (3,), alpha [rad]) in time order with
    :meth:`push`, or, from a fixed-lag smoother, the whole re-estimated recent window with
    :meth:`push_window` (it replaces what was pushed before). It returns the labels
    (:class:`Label`: z, target [rad], rate dalpha/dt [rad/s]) for the times ``delay_s`` [s]
    in the past, one per ``every_s`` [s]: alpha and dalpha/dt there from a least-squares
    line over +- ``half_window_s`` [s], target = alpha + lag_s dalpha/dt (``lag_s`` = 0:
    alpha). ``half_window_s`` <= ``delay_s`` <= 2 s (labels at most 2 s old: the
    bound on the smoother's lag); a smoother's window must reach ``delay_s +
    half_window_s`` back, or the labels are skipped.
    """

    def __init__(self, lag_s: float, delay_s: float = 1.7, half_window_s: float = 0.3,
                 every_s: float = 0.3) -> None:
        if not 0.0 < half_window_s <= delay_s <= 2.0 or every_s <= 0.0 or lag_s < 0.0:
            raise ConfigError("LagLabeller needs 0 < half_window_s <= delay_s <= 2 s, "
                              "every_s > 0 and lag_s >= 0")
        self.lag_s, self.delay_s, self.half = lag_s, delay_s, half_window_s
        self.every_s = every_s
        self._buf: deque[tuple[float, FloatArray, float]] = deque()
        self._window: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self._next: float | None = None

    def due(self, t: float) -> bool:
        """Whether a label falls due by time ``t`` [s] (for a smoother: whether to smooth)."""
        return self._next is None or self._next <= t - self.delay_s

    def push(self, t: float, z: ArrayLike, alpha: float) -> list[Label]:
        """Add one sample; the labels that became due."""
        zz = np.array(z, dtype=np.float64).reshape(3)
        self._buf.append((float(t), zz, float(alpha)))
        self._window = None
        while self._buf and self._buf[0][0] < t - self.delay_s - self.half - 1.0:
            self._buf.popleft()
        return self._emit(float(t))

    def push_window(self, t: ArrayLike, z: ArrayLike, alpha: ArrayLike) -> list[Label]:
        """Replace the samples by a smoother's window: t (n,) [s] increasing, z (n, 3),
        alpha (n,) [rad]; the labels that became due."""
        tt = np.asarray(t, dtype=np.float64).reshape(-1)
        zz = np.asarray(z, dtype=np.float64).reshape(-1, 3)
        aa = np.asarray(alpha, dtype=np.float64).reshape(-1)
        if not tt.shape[0] == zz.shape[0] == aa.shape[0]:
            raise ValueError("t, z and alpha must have the same number of rows")
        if tt.shape[0] == 0:
            return []
        self._buf.clear()
        self._window = (tt, zz, aa)
        return self._emit(float(tt[-1]))

    def _emit(self, t: float) -> list[Label]:
        if self._next is None:
            start = self._window[0][0] if self._window is not None else self._buf[0][0]
            self._next = float(start) + self.half
        out: list[Label] = []
        while self._next <= t - self.delay_s:
            lab = self._label(self._next)
            if lab is not None:
                out.append(lab)
            self._next += self.every_s
        return out

    def _label(self, tc: float) -> Label | None:
        if self._window is not None:
            tt, zz, aa = self._window
        else:
            tt = np.array([r[0] for r in self._buf])
            zz = np.array([r[1] for r in self._buf]).reshape(-1, 3)
            aa = np.array([r[2] for r in self._buf])
        tol = 0.05 * self.half  # a window's edge may miss by a sample (rounding of t)
        if tt.shape[0] == 0 or tt[0] > tc - self.half + tol or tt[-1] < tc + self.half - tol:
            return None  # the samples must cover the window around tc
        lo, hi = np.searchsorted(tt, [tc - self.half - 1e-9, tc + self.half + 1e-9])
        if hi - lo < 3:
            return None
        dt, a = tt[lo:hi] - tc, aa[lo:hi]
        if not np.all(np.isfinite(a)):
            return None
        # the least-squares line a = icept + slope dt, in closed form (np.polyfit costs 10x)
        dm, am = float(dt.mean()), float(a.mean())
        sxx = float(np.dot(dt - dm, dt - dm))
        slope = float(np.dot(dt - dm, a - am)) / sxx if sxx > 0.0 else 0.0
        icept = am - slope * dm
        i = lo + int(np.argmin(np.abs(dt)))
        return Label(zz[i].copy(), float(icept + self.lag_s * slope), slope)

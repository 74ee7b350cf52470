"""``SideslipGP``: the estimator that learns alpha = g(phi, omega, vx) from datasets."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict

from adt.errors import FitError
from adt.gp_training.covariance import se_ard
from adt.gp_training.data import SideslipData, SideslipSamples, gather
from adt.gp_training.exact import DTYPE, Hyper, exact_posterior, learn_hyperparameters
from adt.gp_training.export import KernelData
from adt.gp_training.lag import lag_targets
from adt.gp_training.selection import cover, k_center
from adt.gp_training.settings import (
    PAPER_LENGTH_SCALE,
    PAPER_NOISE_VARIANCE,
    PAPER_SIGNAL_VARIANCE,
    GpSettings,
)
from adt.gp_training.sparse import sgpr_posterior
from adt.numeric import FloatArray


class SelectionRecord(BaseModel):
    """Which rows the fit used: support (exact) or inducing (sparse) points and all rows,
    counted per 'dataset-id/segment'. With ``mirrored`` the fit also saw each row's mirror
    image: ``n_rows`` and ``rows_per_segment`` count the rows given, the support counts
    include mirror images (under the segment of their row)."""

    model_config = ConfigDict(frozen=True)

    n_rows: int
    n_support: int
    support_per_segment: dict[str, int]
    rows_per_segment: dict[str, int]
    mirrored: bool | None = None
    """None: not recorded (versions registered before the field existed, whose counts
    included the mirror images)"""


def ladder_sizes(first: int, last: int, factor: float) -> list[int]:
    """Sizes of the nested covers the hyperparameters are learned on: ``first``, then times
    ``factor`` while that stays below ``last`` / 1.25, then ``last``."""
    sizes = [min(first, last)]
    while sizes[-1] * factor * 1.25 < last:
        sizes.append(round(sizes[-1] * factor))
    if sizes[-1] < last:
        sizes.append(last)
    return sizes


def paper_hyper(settings: GpSettings, input_scale: FloatArray) -> Hyper:
    """The paper's hyperparameters, with the length scale 6 read in the configured units,
    converted to standardised units."""
    six = np.full(3, PAPER_LENGTH_SCALE)
    if settings.paper_length_scale_units == "degrees":  # deg, deg/s, m/s
        raw = six * np.array([math.pi / 180, math.pi / 180, 1.0])
        ls = raw / input_scale
    elif settings.paper_length_scale_units == "si":
        ls = six / input_scale
    else:
        ls = six
    return Hyper(ls, PAPER_SIGNAL_VARIANCE, PAPER_NOISE_VARIANCE)


class SideslipGP:
    """GP regression of the sideslip angle alpha [rad] on z = (phi [rad], omega [rad/s], vx [m/s]).

    ``fit`` learns: ``input_offset_``, ``input_scale_`` (3,) (standardisation),
    ``support_`` (n, 3) raw support/inducing points, ``hyper_`` (length scales in standardised
    units), ``mean_`` [rad], ``weights_`` (n,), ``selection_`` and ``label_source_``.
    With ``settings.mirror`` (the default) every fit also sees the rows' mirror image
    (phi, omega, alpha negated), so the standardisation and ``box_`` are symmetric and
    ``support_index_`` indexes the rows followed by their mirror images.
    """

    def __init__(self, settings: GpSettings | None = None) -> None:
        self.settings = settings if settings is not None else GpSettings()

    # ---- fitting ---------------------------------------------------------------------------
    def fit(self, dataset: SideslipData | Sequence[SideslipData]) -> SideslipGP:
        """Fit on one or more datasets (inputs and labels from ``settings.labels``), plus
        their mirror image when ``settings.mirror`` is set (the default)."""
        return self.fit_samples(gather(dataset, self.settings.labels))

    def fit_arrays(self, z: ArrayLike, alpha: ArrayLike, t: ArrayLike | None = None
                   ) -> SideslipGP:
        """Fit on z (n, 3) [rad, rad/s, m/s] and alpha (n,) [rad] directly (one segment at
        times ``t`` (n,) [s], needed with ``settings.sideslip_lag_s`` > 0), plus their
        mirror image when ``settings.mirror`` is set (the default)."""
        zz = np.asarray(z, dtype=np.float64)
        a = np.asarray(alpha, dtype=np.float64)
        if zz.ndim != 2 or zz.shape[1] != 3 or a.shape != (zz.shape[0],):
            raise FitError(f"z must be (n, 3) and alpha (n,), got {zz.shape} and {a.shape}")
        n = a.shape[0]
        if t is None and self.settings.sideslip_lag_s > 0.0:
            raise FitError("a lagged sideslip model (sideslip_lag_s > 0) needs the times t")
        tt = np.arange(n, dtype=float) if t is None else np.asarray(t, dtype=np.float64)
        if tt.shape != (n,):
            raise FitError(f"t must be (n,) like alpha, got {tt.shape}")
        return self.fit_samples(SideslipSamples(
            z=zz, alpha=a, vy=None, t=tt, group=np.zeros(n, np.int64),
            groups=("arrays/0",), label_source="arrays", dataset_ids=("arrays",),
        ))

    def fit_samples(self, samples: SideslipSamples) -> SideslipGP:
        """Fit on gathered samples (see :func:`adt.gp_training.data.gather`), and on their
        mirror image too when ``settings.mirror`` is set. With ``settings.sideslip_lag_s``
        = T > 0 the fitted g is the static target alpha + T dalpha/dt (per segment)."""
        s = self.settings
        rng = np.random.default_rng(s.seed)
        if len(samples) < 3:
            raise FitError(f"need at least 3 rows to fit, got {len(samples)}")
        given = samples
        if s.sideslip_lag_s > 0.0:
            try:
                target = lag_targets(samples.alpha, samples.t, samples.group, s.sideslip_lag_s)
            except ValueError as exc:
                raise FitError(str(exc)) from exc
            samples = replace(samples, alpha=target)
        if s.mirror:
            samples = samples.mirrored()
        z, y = samples.z, samples.alpha
        offset = z.mean(axis=0)
        scale = z.std(axis=0)
        scale = np.where(scale > 1e-12, scale, 1.0)
        xs = (z - offset) / scale
        m = float(y.mean())
        yc = y - m
        idx = cover(xs, s.max_points, rng, s.candidate_cap)
        if s.hyperparameters == "paper":
            hyper = paper_hyper(s, scale)
        else:
            sub = xs[idx]
            # nested covers (greedy farthest-point orders are prefixes of each other),
            # growing geometrically from restart_points to refine_points
            order = k_center(sub, min(sub.shape[0], s.refine_points))
            ladder = [order[:k] for k in ladder_sizes(s.restart_points, order.shape[0],
                                                      s.ladder_factor)]
            iters = [s.refine_iter] * (len(ladder) - 1)
            hyper = learn_hyperparameters(
                sub, yc[idx], noise_std_min=s.noise_std_min, restarts=s.restarts,
                max_iter=s.max_iter, ladder=ladder, ladder_iter=iters, seed=s.seed,
                length_scale_min=s.length_scale_min,
            )
        self._chol: torch.Tensor | None = None
        if s.method == "exact":
            post = exact_posterior(xs[idx], yc[idx], hyper)
            support_idx = idx
            self._chol = post.chol
            weights = post.weights
            var_neg = None  # L^-1, computed at the first export (as sklearn defers K^-1)
            var_pos = torch.zeros((0, idx.shape[0]), dtype=DTYPE)
            jitter = post.jitter
        else:
            support_idx = cover(xs, s.inducing_points, rng, s.candidate_cap)
            sp = sgpr_posterior(xs, yc, xs[support_idx], hyper, s.chunk_rows)
            weights, var_neg, var_pos, jitter = sp.weights, sp.var_neg, sp.var_pos, 0.0
        self.input_offset_ = offset
        self.input_scale_ = scale
        self.hyper_ = hyper
        self.mean_ = m
        self.support_ = z[support_idx].copy()
        self.support_index_ = support_idx
        self.weights_ = weights.numpy().copy()
        self.jitter_ = jitter
        self.box_ = (z.min(axis=0), z.max(axis=0))
        self.label_source_ = samples.label_source
        self.dataset_ids_ = samples.dataset_ids
        self._xs_support = torch.as_tensor((self.support_ - offset) / scale, dtype=DTYPE)
        self._w = weights
        self._var_neg: torch.Tensor | None = var_neg
        self._var_pos = var_pos
        self.selection_ = SelectionRecord(
            n_rows=len(given), n_support=int(support_idx.shape[0]),
            support_per_segment=_counts(samples, support_idx),
            rows_per_segment=_counts(given, None), mirrored=s.mirror,
        )
        return self

    # ---- prediction ------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "weights_"):
            raise FitError("this SideslipGP is not fitted yet; call fit() first")

    def _kernel(self, z: ArrayLike) -> torch.Tensor:
        self._check_fitted()
        zz = np.atleast_2d(np.asarray(z, dtype=np.float64))
        if zz.ndim != 2 or zz.shape[1] != 3:
            raise ValueError(f"z must have shape (3,) or (b, 3), got {np.shape(z)}")
        zs = torch.as_tensor((zz - self.input_offset_) / self.input_scale_, dtype=DTYPE)
        return se_ard(zs, self._xs_support, torch.as_tensor(self.hyper_.length_scales),
                      torch.tensor(self.hyper_.signal_variance, dtype=DTYPE))

    def predict(self, z: ArrayLike) -> FloatArray:
        """Posterior mean alpha [rad], (b,) for z (b, 3) or (3,)."""
        with torch.no_grad():
            k = self._kernel(z)
            return (self.mean_ + k @ self._w).numpy()

    def predict_with_std(self, z: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(mean (b,) [rad], latent std (b,) [rad]); add ``noise_variance`` for observations."""
        with torch.no_grad():
            k = self._kernel(z)
            mean = self.mean_ + k @ self._w
            if self._chol is not None:
                v = torch.linalg.solve_triangular(self._chol, k.T, upper=False)
                var = self.hyper_.signal_variance - (v * v).sum(0)
            else:
                var = (self.hyper_.signal_variance - ((self._variance_factor() @ k.T) ** 2).sum(0)
                       + ((self._var_pos @ k.T) ** 2).sum(0))
            return mean.numpy(), var.clamp_min(0.0).sqrt().numpy()

    def _variance_factor(self) -> torch.Tensor:
        """var_neg: L^-1 (exact, computed once) or Lu^-1 (sparse)."""
        if self._var_neg is None:
            if self._chol is None:
                raise FitError("internal: an exact fit without its Cholesky factor")
            n = self._chol.shape[0]
            self._var_neg = torch.linalg.solve_triangular(
                self._chol, torch.eye(n, dtype=DTYPE), upper=False)
        return self._var_neg

    @property
    def noise_variance(self) -> float:
        """The fitted noise variance s^2 [rad^2]."""
        self._check_fitted()
        return self.hyper_.noise_variance

    # ---- export ----------------------------------------------------------------------------
    def export(self) -> KernelData:
        """Kernel data for the numpy runtime and the registry."""
        self._check_fitted()
        s = self.settings
        h = self.hyper_
        arrays = {
            "support": self.support_, "weights": self.weights_, "mean": np.array(self.mean_),
            "length_scales": h.length_scales, "signal_variance": np.array(h.signal_variance),
            "noise_variance": np.array(h.noise_variance), "input_offset": self.input_offset_,
            "input_scale": self.input_scale_, "var_neg": self._variance_factor().numpy(),
            "var_pos": self._var_pos.numpy(), "box_min": self.box_[0], "box_max": self.box_[1],
        }
        meta: dict[str, Any] = {
            "method": s.method,
            "hyperparameters": s.hyperparameters,
            "paper_length_scale_units": s.paper_length_scale_units,
            "label_source": self.label_source_,
            "dataset_ids": list(self.dataset_ids_),
            "inputs": ["phi [rad]", "omega [rad/s]", "vx [m/s]"],
            "output": "alpha [rad]",
            "sideslip_lag_s": s.sideslip_lag_s,
            "length_scales_standardised": h.length_scales.tolist(),
            "length_scales_si": (h.length_scales * self.input_scale_).tolist(),
            "signal_std_deg": math.degrees(math.sqrt(h.signal_variance)),
            "noise_std_deg": math.degrees(math.sqrt(h.noise_variance)),
            "jitter": self.jitter_,
            "selection": self.selection_.model_dump(),
            "settings": s.model_dump(),
        }
        return KernelData(arrays, meta)


def _counts(samples: SideslipSamples, idx: np.ndarray | None) -> dict[str, int]:
    g = samples.group if idx is None else samples.group[idx]
    ids, counts = np.unique(g, return_counts=True)
    return {samples.groups[i]: int(c) for i, c in zip(ids.tolist(), counts.tolist(), strict=True)}

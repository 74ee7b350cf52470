"""Open-loop validation of a sideslip model: splits, metrics in degrees and percent, plots.

Scores the numpy runtime (:class:`adt.sideslip.SideslipRuntime`, what the controller runs),
never the torch GP, so ``adt validate`` and the retrain gate load no torch; a caller holding a
fitted :class:`~adt.gp_training.model.SideslipGP` passes ``model.export().runtime()``.

Splits are by segment (or by time block when there is one segment), never by random rows:
neighbouring rows of a drive are nearly equal and would leak into the test set.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, computed_field

from adt.errors import DatasetError
from adt.gp_training.data import FloatArray, SideslipData, SideslipSamples, gather
from adt.gp_training.lag import follow_lag_by_group
from adt.sideslip import (
    AdaptiveSideslip,
    AdaptSettings,
    SideslipRuntime,
    follow_lag,
    follow_lag_std,
)

SMALL_ALPHA_DEG = 10.0  # the paper's "alpha < 10 deg" subset
VY_MIN = 0.3  # [m/s]: v_y error percentages only where |v_y| >= 0.3 m/s (the paper's rule)


def lateral_velocity(vx: FloatArray, alpha: FloatArray) -> FloatArray:
    """v_y [m/s] = vx tan(alpha) for the longitudinal velocity vx [m/s] and alpha [rad].

    alpha is atan2(v_y, v_x) at the front axle (``adt.vehicle.truck``), so tan, not sin: the
    "v_x sin(alpha)" of the paper holds for the speed |v|, and with v_x it would read a
    perfect alpha as up to 1.8 % off in v_y at 10 deg (measured on the test drive).
    """
    return np.asarray(vx * np.tan(alpha), dtype=np.float64)
Z95 = 1.959963984540054


class ErrorStats(BaseModel):
    """Absolute alpha error [deg] over ``n`` rows (None when n = 0)."""

    model_config = ConfigDict(frozen=True)

    n: int
    mean_deg: float | None
    median_deg: float | None
    p95_deg: float | None
    max_deg: float | None


class VyStats(BaseModel):
    """|v_y,pred - v_y| / |v_y| [%] over the ``n`` rows with |v_y| >= 0.3 m/s."""

    model_config = ConfigDict(frozen=True)

    n: int
    err_mean_pct: float | None
    err_max_pct: float | None


class Metrics(BaseModel):
    """One predictor's metrics on one set of rows."""

    model_config = ConfigDict(frozen=True)

    alpha: ErrorStats
    alpha_small: ErrorStats  # rows with |alpha| < 10 deg
    vy: VyStats
    calibration_95: float | None  # share of labels inside the 95 % interval (mean +- 1.96 std)


class ValidationResult(BaseModel):
    """The model's metrics next to those of alpha = 0 (the kinematic model's assumption)."""

    model_config = ConfigDict(frozen=True)

    dataset_ids: list[str]
    label_source: str
    n_rows: int
    model: Metrics
    zero: Metrics
    plots: list[str] = []
    outside_domain_share: float | None = None
    """share [0-1] of the rows outside the model's training domain (box, and the stored
    support-distance domain where there is one)"""

    def headline(self) -> dict[str, float | None]:
        """The flat metric dict (degrees and percent as the keys say); a metric with no rows
        to compute it on (e.g. no |v_y| >= 0.3 m/s) is None."""
        m = self.model
        out = {
            "alpha_mae_deg": m.alpha.mean_deg,
            "alpha_median_deg": m.alpha.median_deg,
            "alpha_p95_deg": m.alpha.p95_deg,
            "alpha_max_deg": m.alpha.max_deg,
            "alpha_small_mae_deg": m.alpha_small.mean_deg,
            "vy_err_mean_pct": m.vy.err_mean_pct,
            "vy_err_max_pct": m.vy.err_max_pct,
            "calibration_95": m.calibration_95,
            "outside_domain_share": self.outside_domain_share,
            "zero_alpha_mae_deg": self.zero.alpha.mean_deg,
            "zero_vy_err_mean_pct": self.zero.vy.err_mean_pct,
        }
        return {k: None if v is None else float(v) for k, v in out.items()}

    @computed_field  # type: ignore[prop-decorator]
    @property
    def alpha_mae_deg(self) -> float | None:
        return self.model.alpha.mean_deg

    @computed_field  # type: ignore[prop-decorator]
    @property
    def alpha_max_deg(self) -> float | None:
        return self.model.alpha.max_deg

    @computed_field  # type: ignore[prop-decorator]
    @property
    def vy_err_mean_pct(self) -> float | None:
        return self.model.vy.err_mean_pct

    @computed_field  # type: ignore[prop-decorator]
    @property
    def vy_err_max_pct(self) -> float | None:
        return self.model.vy.err_max_pct


@dataclass(frozen=True)
class Split:
    """Row indices of the train and test parts and how they were cut."""

    train: NDArray[np.int64]
    test: NDArray[np.int64]
    how: Literal["segment", "time-block"]
    test_groups: tuple[str, ...]


def split_rows(samples: SideslipSamples, test_fraction: float = 0.25, seed: int = 0) -> Split:
    """Hold out whole segments (random order, until ``test_fraction`` of the rows), or, with a
    single segment, the last time block of that fraction."""
    if not 0.0 < test_fraction < 1.0:
        raise DatasetError(f"test_fraction must be in (0, 1), got {test_fraction}")
    n = len(samples)
    groups, counts = np.unique(samples.group, return_counts=True)
    if groups.shape[0] >= 2:
        order = np.random.default_rng(seed).permutation(groups.shape[0])
        test_g: list[int] = []
        rows = 0
        for i in order[:-1]:  # keep at least one segment for training
            test_g.append(int(groups[i]))
            rows += int(counts[i])
            if rows >= test_fraction * n:
                break
        mask = np.isin(samples.group, test_g)
        names = tuple(samples.groups[g] for g in sorted(test_g))
        return Split(np.flatnonzero(~mask), np.flatnonzero(mask), "segment", names)
    if n < 10:
        raise DatasetError(f"{n} rows are too few to split into train and test")
    order = np.argsort(samples.t, kind="stable")
    cut = round(n * (1.0 - test_fraction))
    return Split(np.sort(order[:cut]), np.sort(order[cut:]), "time-block", samples.groups)


def _error_stats(err_deg: FloatArray) -> ErrorStats:
    if err_deg.size == 0:
        return ErrorStats(n=0, mean_deg=None, median_deg=None, p95_deg=None, max_deg=None)
    return ErrorStats(
        n=int(err_deg.size), mean_deg=float(err_deg.mean()), median_deg=float(np.median(err_deg)),
        p95_deg=float(np.percentile(err_deg, 95)), max_deg=float(err_deg.max()),
    )


def lateral_velocity_truth(samples: SideslipSamples) -> FloatArray:
    """v_y [m/s]: truth_vy when the samples carry it, else vx tan(alpha label)."""
    if samples.vy is not None:
        return samples.vy
    return lateral_velocity(samples.z[:, 2], samples.alpha)


def compute_metrics(
    alpha: FloatArray, pred: FloatArray, std: FloatArray | None, vx: FloatArray, vy: FloatArray
) -> Metrics:
    """Metrics of predictions ``pred`` (n,) [rad] with total std (n,) [rad] against labels
    ``alpha`` (n,) [rad]; v_y,pred = vx tan(pred) against ``vy`` (n,) [m/s].

    The calibration uses the rows where ``std`` is finite.
    """
    err = np.degrees(np.abs(pred - alpha))
    small = np.abs(alpha) < math.radians(SMALL_ALPHA_DEG)
    big = np.abs(vy) >= VY_MIN
    vy_err = 100.0 * np.abs(lateral_velocity(vx[big], pred[big]) - vy[big]) / np.abs(vy[big])
    vy_stats = VyStats(
        n=int(big.sum()),
        err_mean_pct=float(vy_err.mean()) if vy_err.size else None,
        err_max_pct=float(vy_err.max()) if vy_err.size else None,
    )
    calib = None
    if std is not None and np.isfinite(std).any():
        ok = np.isfinite(std)
        calib = float(np.mean(np.abs(pred[ok] - alpha[ok]) <= Z95 * std[ok]))
    return Metrics(alpha=_error_stats(err), alpha_small=_error_stats(err[small]), vy=vy_stats,
                   calibration_95=calib)


def predicted_alpha(runtime: SideslipRuntime, samples: SideslipSamples, g: FloatArray
                    ) -> FloatArray:
    """The model's alpha (n,) [rad] on ``samples`` from its static map's values ``g``: g itself,
    or for a lagged model the lag filter along each segment's rows, started at its first g."""
    return follow_lag_by_group(g, samples.t, samples.group, runtime.lag_s)


def predicted_std(runtime: SideslipRuntime, samples: SideslipSamples, std: FloatArray
                  ) -> FloatArray:
    """The std (n,) [rad] of :func:`predicted_alpha` from the static map's ``std``: through
    the lag filter (:func:`adt.sideslip.follow_lag_std`) along each segment, started at its
    first std; unchanged for a static model or when some rows have no std (NaN)."""
    if runtime.lag_s <= 0.0 or not np.all(np.isfinite(std)):
        return std
    out = np.empty_like(std)
    for idx in _time_runs(samples):
        dt = np.diff(samples.t[idx], prepend=samples.t[idx[0]])
        out[idx] = follow_lag_std(std[idx], dt, runtime.lag_s, float(std[idx[0]]))
    return out


def calibrate_variance_scale(runtime: SideslipRuntime, samples: SideslipSamples) -> float:
    """The factor of the predictive variance (``kernel.json``'s ``variance_scale``) that puts
    95 % of the errors on ``samples`` (held-out rows) inside +- 1.96 std: (q95(|e| / std) /
    1.96)^2 of the raw std (:meth:`~adt.sideslip.SideslipRuntime.raw_std`, without any
    calibration the model already has)."""
    pred = predict_samples(runtime, samples.z, max_std_rows=0)[0]
    std = np.concatenate([np.atleast_1d(runtime.raw_std(samples.z[s:s + 4096]))
                          for s in range(0, len(samples), 4096)])
    pred = predicted_alpha(runtime, samples, pred)
    std = predicted_std(runtime, samples, std)
    ok = np.isfinite(std) & (std > 0)
    if not ok.any():
        raise DatasetError("no rows with a finite std to calibrate on")
    q = float(np.quantile(np.abs(pred[ok] - samples.alpha[ok]) / std[ok], 0.95))
    return (q / Z95) ** 2


def predict_samples(
    runtime: SideslipRuntime, z: FloatArray, max_std_rows: int = 20_000,
    chunk: int = 4096,
) -> tuple[FloatArray, FloatArray]:
    """(mean (n,), std (n,)) [rad] from the numpy runtime (what the controller runs).

    The std is the runtime's :meth:`~adt.sideslip.SideslipRuntime.predictive_std` (calibrated
    where the model stores a calibration). It costs O(n_support^2) per row, so it is
    computed on at most ``max_std_rows`` evenly spaced rows and NaN elsewhere.
    """
    n = z.shape[0]
    mean = np.empty(n)
    for start in range(0, n, chunk):
        mean[start:start + chunk] = runtime.mean(z[start:start + chunk])
    std = np.full(n, np.nan)
    rows = (np.arange(n) if n <= max_std_rows
            else np.unique(np.linspace(0, n - 1, max_std_rows).astype(np.int64)))
    for start in range(0, rows.shape[0], chunk):
        r = rows[start:start + chunk]
        std[r] = runtime.predictive_std(z[r])
    return mean, std


def validate_samples(
    runtime: SideslipRuntime,
    samples: SideslipSamples,
    *,
    plot_dir: str | Path | None = None,
    train: SideslipSamples | None = None,
    max_std_rows: int = 20_000,
    plot_title: str = "",
) -> ValidationResult:
    """Metrics (and, with ``plot_dir``, the paper's Figs. 4-7 as PNG, titled ``plot_title``
    or the datasets' ids) of ``runtime`` on samples.

    ``train`` adds the training rows' errors to the box plot; the calibration uses at most
    ``max_std_rows`` rows (see :func:`predict_samples`). A lagged model (``lag_s`` > 0) is
    scored on its filtered prediction along each segment (:func:`predicted_alpha`); its std
    is the static map's through the lag filter (:func:`predicted_std`).
    """
    pred, std = predict_samples(runtime, samples.z, max_std_rows)
    pred = predicted_alpha(runtime, samples, pred)
    std = predicted_std(runtime, samples, std)
    vx = samples.z[:, 2]
    vy = lateral_velocity_truth(samples)
    zeros = np.zeros_like(pred)
    plots: list[str] = []
    if plot_dir is not None:
        from adt.gp_training.plots import write_validation_plots

        train_err = None
        if train is not None and len(train):
            g_train = predict_samples(runtime, train.z, max_std_rows=0)[0]
            train_err = np.degrees(np.abs(predicted_alpha(runtime, train, g_train) - train.alpha))
        title = plot_title or f"held-out rows of {', '.join(samples.dataset_ids)}"
        plots = [str(p) for p in write_validation_plots(
            Path(plot_dir), samples.t, samples.alpha, pred, std, vx, vy, train_err, title)]
    return ValidationResult(
        dataset_ids=list(samples.dataset_ids), label_source=samples.label_source,
        n_rows=len(samples), model=compute_metrics(samples.alpha, pred, std, vx, vy),
        zero=compute_metrics(samples.alpha, zeros, None, vx, vy), plots=plots,
        outside_domain_share=outside_share(runtime, samples.z),
    )


def outside_share(runtime: SideslipRuntime | AdaptiveSideslip, z: FloatArray) -> float | None:
    """Share [0-1] of the rows z (n, 3) outside ``runtime``'s domain (None for n = 0); for
    an adapted model, its domain at the end (with what it learnt)."""
    if z.shape[0] == 0:
        return None
    n_out = sum(int(np.count_nonzero(runtime.outside(z[s:s + 4096])))
                for s in range(0, z.shape[0], 4096))
    return n_out / z.shape[0]


def validate_model(
    runtime: SideslipRuntime,
    data: SideslipData | Sequence[SideslipData],
    *,
    labels: str | None = None,
    plot_dir: str | Path | None = None,
    plot_title: str = "",
) -> ValidationResult:
    """Validate a model's runtime (a fitted GP's ``export().runtime()``, or one loaded from a
    registry) on whole datasets.

    ``labels`` as in :class:`GpSettings` (None: truth where the data has it); ``plot_title``
    names model and data on the figures.
    """
    samples = gather(data, labels)
    return validate_samples(runtime, samples, plot_dir=plot_dir,
                            plot_title=plot_title or f"on {', '.join(samples.dataset_ids)}")


@dataclass(frozen=True)
class PrequentialResult:
    """Prequential scores of an adapted model beside the frozen one on the same rows.

    ``pred`` (n,) [rad] and ``std`` (n,) [rad] are the adapted model's predictions of each
    row, made before that row's label was seen (the model learnt only from labels at least
    the smoother's delay older); ``model`` is what it had learnt at the end.
    """

    adapted: ValidationResult
    frozen: ValidationResult
    pred: FloatArray
    std: FloatArray
    model: AdaptiveSideslip


def prequential_predictions(
    runtime: SideslipRuntime, samples: SideslipSamples, settings: AdaptSettings | None = None,
    learn_alpha: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, AdaptiveSideslip]:
    """(pred (n,) [rad], calibrated std (n,) [rad], the adapted model): each segment's rows in
    time order, each predicted (lag filter included) by the model as adapted so far, then its
    label (``learn_alpha`` (n,) [rad], default the samples' own) given to the fixed-lag
    labeller, whose labels (older by its delay) the model learns. The std is the raw std
    through the lag filter times the online calibration factor of the errors before it."""
    model = AdaptiveSideslip(runtime, settings)
    learn = samples.alpha if learn_alpha is None else np.asarray(learn_alpha, dtype=np.float64)
    n = len(samples)
    pred, std = np.empty(n), np.empty(n)
    v0 = np.empty(n)
    for start in range(0, n, 2048):
        v0[start:start + 2048] = runtime.variance(samples.z[start:start + 2048])
    lag = runtime.lag_s
    for idx in _time_runs(samples):
        labeller = model.labeller()
        a_prev = s_prev = None
        t_prev = float(samples.t[idx[0]])
        for i in idx.tolist():
            z = samples.z[i]
            g = float(model.mean(z))
            raw = float(model.raw_std(z[None, :], v0[i:i + 1])[0])
            dt = float(samples.t[i]) - t_prev
            t_prev = float(samples.t[i])
            if a_prev is None or s_prev is None:
                a_i, s_i = g, raw
            else:
                a_i = float(follow_lag([g], [dt], lag, a_prev)[0][0])
                s_i = float(follow_lag_std([raw], [dt], lag, s_prev)[0])
            a_prev, s_prev = a_i, s_i
            pred[i] = a_i
            std[i] = s_i * model.calibration_scale()
            model.record_error(a_i - float(samples.alpha[i]), s_i)
            for label in labeller.push(float(samples.t[i]), z, float(learn[i])):
                model.observe(label.z, label.target, label.rate)
    return pred, std, model


def _time_runs(samples: SideslipSamples) -> list[NDArray[np.int64]]:
    return [idx[np.argsort(samples.t[idx], kind="stable")]
            for idx in (np.flatnonzero(samples.group == g) for g in np.unique(samples.group))]


def validate_prequential(
    runtime: SideslipRuntime, samples: SideslipSamples, settings: AdaptSettings | None = None,
    learn_alpha: FloatArray | None = None,
) -> PrequentialResult:
    """The frozen model's metrics and the adapted model's prequential ones on ``samples``
    (see :func:`prequential_predictions`)."""
    frozen = validate_samples(runtime, samples)
    pred, std, model = prequential_predictions(runtime, samples, settings, learn_alpha)
    adapted = validation_from_predictions(samples, pred, std).model_copy(
        update={"outside_domain_share": outside_share(model, samples.z)})
    return PrequentialResult(adapted, frozen, pred, std, model)


def validation_from_predictions(samples: SideslipSamples, pred: FloatArray, std: FloatArray
                                ) -> ValidationResult:
    """Metrics of predictions ``pred`` (n,) [rad] with std (n,) [rad] on ``samples``."""
    vx = samples.z[:, 2]
    vy = lateral_velocity_truth(samples)
    return ValidationResult(
        dataset_ids=list(samples.dataset_ids), label_source=samples.label_source,
        n_rows=len(samples), model=compute_metrics(samples.alpha, pred, std, vx, vy),
        zero=compute_metrics(samples.alpha, np.zeros_like(pred), None, vx, vy))

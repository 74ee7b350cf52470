"""The data of a version's interactive plots: the model run along a drive of a dataset.

The registry keeps a version's kernel data and metrics, not its validation figures (``adt
train`` writes those as PNG files where it ran). So the plots are drawn anew: the version's
numpy runtime (what the truck runs) predicts alpha with its calibrated band along the rows of
a dataset this server holds, beside the dataset's labels, as ``adt validate`` scores it
(truth labels where the version was trained on truth and the dataset has them, else the
EKF's; a lagged model followed from its first prediction in each segment).
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from adt.errors import ConfigError
from adt.gp_training.data import SOURCES
from adt.numeric import FloatArray
from adt.registry import LocalRegistry, ModelVersion
from adt.sideslip import JSON_NAME, NPZ_NAME

#: Most points a plot is sent (rows are thinned evenly beyond).
MAX_POINTS = 20_000
#: The band drawn around the mean: 95 % of a normal (``adt train``'s figure too).
BAND_Z = 1.96
_LOCK = threading.Lock()  # one runtime instance must not be shared between threads


def has_kernel(version: ModelVersion) -> bool:
    """Whether ``version`` holds kernel data (what the plots run)."""
    return NPZ_NAME in version.files and JSON_NAME in version.files


@functools.lru_cache(maxsize=16)
def _dataset_columns(folder: Path) -> dict[str, FloatArray]:
    """The columns the plots read of the dataset at ``folder`` (its files checked on load)."""
    from adt.pipeline import load_dataset

    ds = load_dataset(folder)
    names = {c for pair in SOURCES.values() for c in pair} | {"t", "segment", "truth_vy"}
    return {c: np.asarray(ds.column(c), dtype=np.float64) for c in sorted(names) if ds.has(c)}


def _labels(columns: dict[str, FloatArray], labels: str) -> str:
    """``truth`` where the version learnt from truth and the dataset has it, else ``ekf``."""
    if labels == "truth" and all(c in columns for c in SOURCES["truth"]):
        return "truth"
    if all(c in columns for c in SOURCES["ekf"]):
        return "ekf"
    raise ConfigError("the dataset has neither truth nor EKF columns of (phi, omega, vx, alpha)")


def _gaps(t: FloatArray, segment: FloatArray, series: Sequence[FloatArray]
          ) -> tuple[list[float], list[list[float | None]]]:
    """``t`` and ``series`` as JSON lists with a gap (None) between segments."""
    cut = np.flatnonzero(np.diff(segment) != 0) + 1
    x = np.insert(t, cut, (t[cut - 1] + t[cut]) / 2.0)
    out = []
    for s in series:
        y = np.insert(s.astype(float), cut, np.nan)
        out.append([None if not np.isfinite(v) else round(float(v), 6) for v in y])
    return [round(float(v), 4) for v in x], out


@functools.lru_cache(maxsize=64)
def _trace(registry: LocalRegistry, number: int, folder: Path) -> dict[str, Any]:
    from adt.sideslip import SideslipRuntime, follow_lag

    version = registry.resolve(f"v{number}")
    if not has_kernel(version):
        raise ConfigError(f"{version.name} holds no kernel data ({NPZ_NAME}, {JSON_NAME}): "
                          "nothing to plot")
    runtime = SideslipRuntime.from_bytes(registry.read(version, NPZ_NAME),
                                         registry.read(version, JSON_NAME))
    cols = _dataset_columns(folder)
    source = _labels(cols, version.metadata.labels)
    names = SOURCES[source]
    z = np.column_stack([cols[c] for c in names[:3]])
    alpha = cols[names[3]]
    n = alpha.shape[0]
    t = cols.get("t", np.arange(n, dtype=float))
    segment = cols.get("segment", np.zeros(n))
    ok = np.isfinite(z).all(axis=1) & np.isfinite(alpha) & np.isfinite(t)
    z, alpha, t, segment = z[ok], alpha[ok], t[ok], segment[ok]
    if alpha.size == 0:
        raise ConfigError("the dataset has no row with finite inputs and labels")
    with _LOCK:
        g = runtime.mean(z)
        std = runtime.predictive_std(z)
    pred = np.empty_like(g)
    for s in np.unique(segment):  # the lag filter restarts in each segment
        idx = np.flatnonzero(segment == s)
        dt = np.diff(t[idx], prepend=t[idx[0]])
        pred[idx] = follow_lag(g[idx], dt, runtime.lag_s, float(g[idx[0]]))[0]
    vx = z[:, 2]
    vy = cols["truth_vy"][ok] if source == "truth" and "truth_vy" in cols else \
        vx * np.tan(alpha)
    step = max(1, int(np.ceil(alpha.size / MAX_POINTS)))
    sl = slice(None, None, step)
    deg = np.degrees
    x, (a, p, lo, hi, vy_m, vy_p) = _gaps(
        t[sl] - t[0], segment[sl],
        [deg(alpha[sl]), deg(pred[sl]), deg(pred[sl] - BAND_Z * std[sl]),
         deg(pred[sl] + BAND_Z * std[sl]), vy[sl], (vx * np.tan(pred))[sl]])
    err = np.abs(deg(pred - alpha))
    inside = np.abs(alpha - pred) <= BAND_Z * std
    return {
        "version": version.name, "labels": source, "rows": int(alpha.size),
        "thinned_every": step, "lag_s": runtime.lag_s,
        "t_s": x, "alpha_deg": a, "mean_deg": p, "lo_deg": lo, "hi_deg": hi,
        "vy_mps": vy_m, "vy_pred_mps": vy_p,
        "summary": {"alpha_mae_deg": round(float(err.mean()), 5),
                    "alpha_max_deg": round(float(err.max()), 5),
                    "inside_band_share": round(float(inside.mean()), 5)},
    }


def version_trace(registry: LocalRegistry, version: ModelVersion, folder: Path
                  ) -> dict[str, Any]:
    """``version`` run along the dataset at ``folder``: time [s from the first row], the
    labels and the model's alpha [deg] with its 95 % band, the lateral velocity v_y [m/s]
    and the model's vx tan(alpha); a gap (null) between segments, at most
    :data:`MAX_POINTS` points. Versions and datasets never change: computed once."""
    return _trace(registry, version.number, folder.resolve())

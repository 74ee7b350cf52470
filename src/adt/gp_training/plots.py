"""Validation plots as PNG (matplotlib, Agg backend): the paper's Figs. 4-7."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from adt.numeric import FloatArray

SMALL_ALPHA_DEG = 10.0
VY_MIN = 0.3


def _axis(t: FloatArray) -> tuple[FloatArray, str]:
    if t.size > 1 and np.all(np.diff(t) >= 0):
        return t - t[0], "time [s]"
    return np.arange(t.size, dtype=float), "sample"


def _gapped(x: FloatArray, *ys: FloatArray) -> list[FloatArray]:
    """x and ys with NaN inserted where x jumps (> 5 median steps: a new segment), so that
    lines break between drives."""
    if x.size < 3:
        return [x, *ys]
    dx = np.diff(x)
    cut = np.flatnonzero(dx > 5 * np.median(dx)) + 1
    return [np.insert(a.astype(float), cut, np.nan) for a in (x, *ys)]


_FLIERS = {"marker": ".", "markersize": 2, "alpha": 0.3, "markeredgecolor": "none",
           "markerfacecolor": "C0"}
"""Box-plot outliers as faint dots: thousands of them would merge into black bars."""


def _save(fig: Any, path: Path) -> Path:
    """``fig`` laid out, written to ``path`` (PNG, 120 dpi) and closed; ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _title(ax: Any, what: str, title: str) -> None:
    ax.set_title(f"{what}: {title}" if title else what, fontsize=10)


def plot_alpha_along_drive(path: Path, t: FloatArray, alpha: FloatArray, pred: FloatArray,
                           std: FloatArray, title: str = "") -> Path:
    """Fig. 4: measured vs predicted alpha [deg] along the drive, with the 95 % band."""
    x0, label = _axis(t)
    fig, ax = plt.subplots(figsize=(10, 3.5))
    x, a, p, s = _gapped(x0, np.degrees(alpha), np.degrees(pred), np.degrees(std))
    ax.fill_between(x, p - 1.96 * s, p + 1.96 * s, color="C1", alpha=0.25, lw=0,
                    label="GP 95 %")
    ax.plot(x, a, color="C0", lw=1.0, label="measured")
    ax.plot(x, p, color="C1", lw=1.0, ls="--", label="GP prediction")
    ax.set_xlabel(label)
    ax.set_ylabel("sideslip alpha [deg]")
    _title(ax, "Sideslip along the drive", title)
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_error_boxes(path: Path, errors_deg: dict[str, FloatArray], title: str = "") -> Path:
    """Fig. 5: box plots of |alpha error| [deg] per set (train, test, test |alpha| < 10 deg)."""
    names = [k for k, v in errors_deg.items() if v.size]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.boxplot([errors_deg[k] for k in names], showfliers=True, flierprops=_FLIERS)
    ax.set_xticks(range(1, len(names) + 1), names)
    ax.set_ylabel("|alpha error| [deg]")
    _title(ax, "Sideslip error", title)
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, path)


def plot_lateral_velocity(path: Path, t: FloatArray, vy: FloatArray, vy_pred: FloatArray,
                          title: str = "") -> Path:
    """Fig. 6: v_y [m/s] of the truth vs the gray-box model vx tan(g(z))."""
    x0, label = _axis(t)
    fig, ax = plt.subplots(figsize=(10, 3.5))
    x, v, vp = _gapped(x0, vy, vy_pred)
    ax.plot(x, v, lw=1.0, label="measured v_y")
    ax.plot(x, vp, lw=1.0, ls="--", label="gray-box v_x tan(alpha_GP)")
    ax.set_xlabel(label)
    ax.set_ylabel("lateral velocity [m/s]")
    _title(ax, "Lateral velocity of the front axle", title)
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_lateral_velocity_error(path: Path, t: FloatArray, vy: FloatArray,
                                vy_pred: FloatArray, title: str = "") -> Path:
    """Fig. 7: v_y error [m/s] and |error| [%] where |v_y| >= 0.3 m/s."""
    x, label = _axis(t)
    err = vy_pred - vy
    big = np.abs(vy) >= VY_MIN
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    a1.plot(*_gapped(x, err), lw=0.8)
    a1.set_ylabel("v_y error [m/s]")
    _title(a1, "Lateral velocity error", title)
    a1.grid(alpha=0.3)
    a2.plot(x[big], 100 * np.abs(err[big]) / np.abs(vy[big]), ".", ms=2)
    a2.set_ylabel("|v_y error| [%]\n(|v_y| >= 0.3 m/s)")
    a2.set_xlabel(label)
    a2.grid(alpha=0.3)
    return _save(fig, path)


def write_validation_plots(
    folder: Path, t: FloatArray, alpha: FloatArray, pred: FloatArray, std: FloatArray,
    vx: FloatArray, vy: FloatArray, train_err_deg: FloatArray | None = None, title: str = "",
) -> list[Path]:
    """All four figures into ``folder``, each titled with ``title`` (model and data);
    returns their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    err = np.degrees(np.abs(pred - alpha))
    small = np.abs(np.degrees(alpha)) < SMALL_ALPHA_DEG
    boxes = {"train": train_err_deg if train_err_deg is not None else np.zeros(0),
             "test": err, "test |alpha|<10 deg": err[small]}
    vy_pred = vx * np.tan(pred)
    return [
        plot_alpha_along_drive(folder / "alpha_along_drive.png", t, alpha, pred, std, title),
        plot_error_boxes(folder / "alpha_error_boxplot.png", boxes, title),
        plot_lateral_velocity(folder / "lateral_velocity.png", t, vy, vy_pred, title),
        plot_lateral_velocity_error(folder / "lateral_velocity_error.png", t, vy, vy_pred,
                                    title),
    ]

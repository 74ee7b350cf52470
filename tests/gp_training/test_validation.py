"""Splits, metrics, plots and train_model."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from adt.errors import DatasetError
from adt.gp_training import ArrayDataset, GpSettings, gather
from adt.gp_training.synthetic import synthetic_dataset
from adt.gp_training.train import train_model
from adt.gp_training.validation import compute_metrics, split_rows, validate_model
from numerics import FN, U, assert_within, gamma

FAST = {"restarts": 1, "restart_points": 100, "refine_points": 150, "max_iter": 30}


def test_split_by_segment_never_shares_a_segment() -> None:
    s = gather(synthetic_dataset(2000, seed=0, segments=8))
    sp = split_rows(s, 0.25, seed=1)
    assert sp.how == "segment"
    assert not set(s.group[sp.train].tolist()) & set(s.group[sp.test].tolist())
    assert 0.2 <= sp.test.size / 2000 <= 0.5
    assert sp.train.size + sp.test.size == 2000


def test_split_single_segment_by_time_block() -> None:
    s = gather(synthetic_dataset(1000, seed=0, segments=1))
    sp = split_rows(s, 0.2)
    assert sp.how == "time-block"
    assert s.t[sp.train].max() < s.t[sp.test].min()
    with pytest.raises(DatasetError):
        split_rows(s, 1.5)


@pytest.mark.numerics
def test_metrics_on_known_numbers() -> None:
    alpha = np.radians(np.array([1.0, 2.0, 12.0, -5.0]))
    pred = alpha + np.radians(np.array([0.5, -1.0, 2.0, 0.0]))
    vx = np.full(4, 5.0)
    vy = vx * np.tan(alpha)  # |vy| >= 0.3 m/s for 12 and -5 deg only
    m = compute_metrics(alpha, pred, np.full(4, math.radians(0.6)), vx, vy)
    assert m.alpha.n == 4
    assert m.alpha.mean_deg == pytest.approx(0.875)
    assert m.alpha.max_deg == pytest.approx(2.0)
    assert m.alpha_small.n == 3 and m.alpha_small.max_deg == pytest.approx(1.0)
    assert m.vy.n == 2
    assert m.calibration_95 == pytest.approx(0.75)  # 0.5, 1 and 0 deg inside 1.18 deg
    exact = compute_metrics(alpha, alpha, None, vx, vy)  # alpha = atan2(v_y, v_x): tan
    # vx tan(alpha) twice, perhaps by another SIMD lane: each within FN + U of |v_y|
    assert exact.vy.err_max_pct is not None
    assert_within(exact.vy.err_max_pct, 0.0, 100 * 2 * (FN + U) * (1 + gamma(3)), "v_y error")
    zero = compute_metrics(alpha, np.zeros(4), None, vx, vy)
    assert zero.vy.err_mean_pct == pytest.approx(100.0)
    assert zero.calibration_95 is None


def test_validate_model_on_ekf_labels_and_plots(tmp_path: Path) -> None:
    train = synthetic_dataset(3000, seed=1, segments=4)
    result = train_model(train, GpSettings(hyperparameters="learn", max_points=300, **FAST),
                         plot_dir=tmp_path)
    assert result.split is not None and result.split.how == "segment"
    tm = result.test_metrics
    assert tm.alpha_mae_deg is not None and tm.alpha_mae_deg < 0.3
    assert tm.zero.alpha.mean_deg is not None and tm.zero.alpha.mean_deg > 1.0
    assert tm.vy_err_mean_pct is not None and tm.vy_err_mean_pct < 10
    dumped = tm.model_dump()
    assert {"alpha_mae_deg", "alpha_max_deg", "vy_err_mean_pct", "vy_err_max_pct"} <= set(dumped)
    assert len(tm.plots) == 4 and all(Path(p).stat().st_size > 1000 for p in tm.plots)
    assert result.kernel.metadata["validation"]["split"] == "segment"
    rt = result.kernel.runtime()
    other = synthetic_dataset(800, seed=7, segments=2)
    ekf = validate_model(rt, other, labels="ekf")
    assert ekf.label_source == "ekf" and ekf.n_rows == 800
    assert ekf.alpha_mae_deg is not None and ekf.alpha_mae_deg < 1.0
    assert 0.0 <= (ekf.model.calibration_95 or 0.0) <= 1.0


def test_train_with_separate_validation_data() -> None:
    train = synthetic_dataset(1500, seed=2, segments=3)
    test = synthetic_dataset(500, seed=3, segments=1, dataset_id="other")
    res = train_model(train, GpSettings(hyperparameters="paper", max_points=200),
                      validate_on=[test])
    assert res.split is None
    assert res.test_metrics.dataset_ids == ["other"]
    assert res.train_metrics.n_rows == 1500


def test_unequal_columns_are_refused() -> None:
    with pytest.raises(DatasetError, match="unequal"):
        ArrayDataset({"a": np.zeros(3), "b": np.zeros(4)})

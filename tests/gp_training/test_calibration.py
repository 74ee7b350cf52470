"""Train-time std calibration and domain: stored, used by validation, honest on new rows."""

import numpy as np
import pytest

from adt.gp_training import GpSettings, gather, train_model, validate_samples
from adt.gp_training.calibration import calibrate_kernel
from adt.gp_training.export import KernelData
from adt.gp_training.synthetic import synthetic_dataset


@pytest.fixture(scope="module")
def trained():  # type: ignore[no-untyped-def]
    return train_model(synthetic_dataset(1200, seed=0), GpSettings(max_points=200))


def test_train_stores_calibration_and_domain(trained) -> None:  # type: ignore[no-untyped-def]
    meta = trained.kernel.metadata
    assert meta["std_calibration"]["kind"] == "abs-mean-latent"
    assert meta["domain"]["radius"] > 0
    cal = meta["calibration"]
    assert cal["rows"] == trained.test_metrics.n_rows
    assert cal["coverage_95"] == pytest.approx(0.95, abs=0.01)
    assert trained.test_metrics.model.calibration_95 == pytest.approx(cal["coverage_95"])
    assert 0.0 <= trained.test_metrics.outside_domain_share <= 0.01
    # the stored files give the same runtime
    rt = KernelData.from_bytes(trained.kernel.to_bytes()).runtime()
    assert rt.std_calibration is not None and rt.domain is not None


def test_calibration_narrows_the_band_on_new_drives(trained) -> None:  # type: ignore[no-untyped-def]
    rt = trained.kernel.runtime()
    raw = KernelData(trained.kernel.arrays, {k: v for k, v in trained.kernel.metadata.items()
                                             if k not in ("std_calibration", "domain")}).runtime()
    new = gather(synthetic_dataset(600, seed=5))
    cal_v, raw_v = validate_samples(rt, new), validate_samples(raw, new)
    assert raw_v.model.calibration_95 is not None and cal_v.model.calibration_95 is not None
    assert cal_v.model.calibration_95 <= raw_v.model.calibration_95
    assert 0.8 <= cal_v.model.calibration_95 <= 1.0
    z = new.z[:200]
    assert np.median(rt.predictive_std(z)) < np.median(raw.predictive_std(z))


def test_queries_far_from_the_data_are_outside_and_unsure(trained) -> None:  # type: ignore[no-untyped-def]
    rt = trained.kernel.runtime()
    lo, hi = rt.box
    inside = gather(synthetic_dataset(600, seed=5)).z[:50]
    corner = np.array([hi[0], lo[1], hi[2] + 3 * rt.input_scale[2]])  # beyond the box
    assert bool(rt.outside(corner)) and float(rt.support_distance(corner)) > rt.domain.radius
    assert float(rt.predictive_std(corner)) > 3 * float(np.median(rt.predictive_std(inside)))


def test_too_few_held_out_rows_leave_the_raw_std(trained) -> None:  # type: ignore[no-untyped-def]
    few = gather(synthetic_dataset(600, seed=5)).take(np.arange(10))
    k = calibrate_kernel(trained.kernel, few)
    assert "skipped" in k.metadata["calibration"]
    assert "std_calibration" not in k.metadata and k.runtime().std_calibration is None


def test_an_adapted_export_keeps_the_domain_not_the_base_std_calibration(trained) -> None:  # type: ignore[no-untyped-def]
    """With its own prequential errors the adapted model's std is its own (raw times the
    online factor): the base's train-time calibration, fitted to the base's errors, is not
    carried over."""
    from adt.sideslip import SideslipRuntime
    from adt.sideslip.adapt import AdaptiveSideslip, AdaptSettings

    base = trained.kernel.runtime()
    ad = AdaptiveSideslip(base, AdaptSettings(discrepancy_rms=0.0))
    z = gather(synthetic_dataset(300, seed=6)).z[:50]
    for zi in z:
        ad.observe(zi, float(base.mean(zi)) + 0.02)
    for _ in range(25):
        ad.record_error(0.003, 0.002)
    arrays, meta = ad.export()
    assert "std_calibration" not in meta and "calibration" not in meta
    assert meta["domain"] == trained.kernel.metadata["domain"]
    rt = SideslipRuntime(arrays, {"format": "adt.sideslip-kernel", "format_version": 1, **meta})
    assert rt.std_calibration is None and rt.domain is not None
    raw = np.sqrt(rt.variance(z) + rt.noise_variance)
    np.testing.assert_allclose(rt.predictive_std(z), raw * np.sqrt(meta["variance_scale"]))


def test_an_adapted_model_counts_what_it_learnt_as_its_domain(trained) -> None:  # type: ignore[no-untyped-def]
    from adt.sideslip.adapt import AdaptiveSideslip, AdaptSettings

    base = trained.kernel.runtime()
    lo, hi = base.box
    grid = lo + (hi - lo) * np.random.default_rng(1).random((4000, 3))
    far = grid[base.outside(grid) & ~base.clamp(grid)[1]]  # in the box, off the support
    assert far.shape[0] > 0
    ad = AdaptiveSideslip(base, AdaptSettings(discrepancy_rms=0.0, min_std=0.0))
    assert np.array_equal(ad.outside(far), base.outside(far))  # exact: nothing learnt yet
    ad.observe(far[0], 0.01)
    assert not ad.outside(far[0]) and base.outside(far[0])
    assert bool(ad.outside(hi + 1.0))  # outside the box stays outside


def test_an_adapted_model_starts_from_the_registered_models_calibrated_std(trained) -> None:  # type: ignore[no-untyped-def]
    from adt.sideslip.adapt import AdaptiveSideslip

    base = trained.kernel.runtime()
    ad = AdaptiveSideslip(base)
    z = gather(synthetic_dataset(100, seed=8)).z[:10]
    np.testing.assert_allclose(ad.predictive_std(z), base.predictive_std(z))
    for _ in range(30):  # errors of twice the raw std: the online factor takes over
        ad.record_error(0.004, 0.002)
    np.testing.assert_allclose(ad.predictive_std(z), 2.0 / 1.959963984540054 * ad.raw_std(z))


def test_an_adapted_export_without_its_own_errors_keeps_the_base_calibration(trained) -> None:  # type: ignore[no-untyped-def]
    """The closed loop records no prequential errors: the registered adapted model then keeps
    the parent's calibrated std (not the raw 1.8 deg one), as it had in memory."""
    from adt.sideslip import SideslipRuntime
    from adt.sideslip.adapt import AdaptiveSideslip, AdaptSettings

    base = trained.kernel.runtime()
    ad = AdaptiveSideslip(base, AdaptSettings(discrepancy_rms=0.0))
    z = gather(synthetic_dataset(300, seed=7)).z[:50]
    for zi in z:
        ad.observe(zi, float(base.mean(zi)) + 0.002)
    arrays, meta = ad.export()
    assert meta["std_calibration"] == trained.kernel.metadata["std_calibration"]
    rt = SideslipRuntime(arrays, {"format": "adt.sideslip-kernel", "format_version": 1, **meta})
    assert rt.std_calibration is not None
    # the same calibration; only |g| differs by what was learnt (0.002 rad here)
    np.testing.assert_allclose(rt.predictive_std(z), ad.predictive_std(z), rtol=0.05)
    assert np.all(rt.predictive_std(z) < 0.5 * rt.raw_std(z))

"""The truck's artifact: the default 2000-point model's download under 1 MB with the mean bit
for bit, the calibrated std within 5 % of the dense factor's and its coverage kept."""

from __future__ import annotations

import io
import json
import zipfile
from typing import Any

import numpy as np
import pytest

from adt.errors import KernelDataError
from adt.gp_training import GpSettings, SideslipGP, gather, train_model, validate_samples
from adt.gp_training.calibration import calibrate_kernel
from adt.gp_training.compact import VARIANCE_TOLERANCE, compact_variance
from adt.gp_training.export import KernelData
from adt.gp_training.synthetic import synthetic_dataset
from adt.sideslip import SideslipRuntime
from adt.sideslip.kernel_format import NPZ_NAME, decode, encode

RADIO_BYTES = 1_000_000


@pytest.fixture(scope="module")
def default_model() -> dict[str, Any]:
    """The default settings (2000 support points, paper hyperparameters) on synthetic rows:
    the compact kernel as ``train_model`` stores it, and the dense one calibrated alike."""
    data = synthetic_dataset(4000, seed=0)
    result = train_model(data, GpSettings())
    assert result.split is not None
    samples = gather(data)
    train, test = samples.take(result.split.train), samples.take(result.split.test)
    dense = calibrate_kernel(result.model.export(), test, train)
    return {"compact": result.kernel, "dense": dense, "test": test,
            "new": gather(synthetic_dataset(1500, seed=7))}


def test_the_default_model_fits_a_radio_link(default_model: dict[str, Any]) -> None:
    compact, dense = default_model["compact"], default_model["dense"]
    assert compact.arrays["support"].shape == (2000, 3)
    files = compact.to_bytes()
    assert len(files[NPZ_NAME]) + len(files["kernel.json"]) <= RADIO_BYTES
    assert len(dense.to_bytes()[NPZ_NAME]) > 10 * RADIO_BYTES  # what it was
    vf = compact.metadata["variance_factor"]
    assert vf["rank"] == compact.arrays["var_neg"].shape[0] < 200
    assert vf["max_change"] <= 2 * VARIANCE_TOLERANCE


def test_the_mean_is_bit_for_bit_and_the_std_within_5_percent(
        default_model: dict[str, Any]) -> None:
    files = default_model["compact"].to_bytes()
    rt = SideslipRuntime.from_bytes(files[NPZ_NAME], files["kernel.json"])
    full = default_model["dense"].runtime()
    for rows in (default_model["test"], default_model["new"]):
        np.testing.assert_array_equal(rt.mean(rows.z), full.mean(rows.z))
        np.testing.assert_array_equal(rt.mean_and_gradient(rows.z)[1],
                                      full.mean_and_gradient(rows.z)[1])
        ratio = rt.predictive_std(rows.z) / full.predictive_std(rows.z)
        assert np.abs(ratio - 1.0).max() <= 0.05
        # the latent std itself: truncation and float32 together well inside 1 %
        lat = np.sqrt(rt.variance(rows.z)) / np.sqrt(full.variance(rows.z))
        assert np.abs(lat - 1.0).max() <= 0.01


def test_coverage_is_kept(default_model: dict[str, Any]) -> None:
    rt = default_model["compact"].runtime()
    full = default_model["dense"].runtime()
    held = validate_samples(rt, default_model["test"]).model.calibration_95
    assert held is not None and 0.92 <= held <= 0.98
    assert held == default_model["compact"].metadata["calibration"]["coverage_95"]
    new = validate_samples(rt, default_model["new"]).model.calibration_95
    new_full = validate_samples(full, default_model["new"]).model.calibration_95
    assert new is not None and new_full is not None and abs(new - new_full) <= 0.005


def test_far_from_the_data_the_compact_std_is_no_narrower(
        default_model: dict[str, Any]) -> None:
    """The truncated factor only drops variance reduction: away from the support the latent
    variance is at least the dense one's (but for float32's rounding, within the
    tolerance)."""
    rt = default_model["compact"].runtime()
    full = default_model["dense"].runtime()
    lo, hi = full.box
    z = np.random.default_rng(3).uniform(lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo), (500, 3))
    assert np.all(rt.variance(z) >= full.variance(z) * (1.0 - 2 * VARIANCE_TOLERANCE))


def test_a_sparse_model_is_made_compact_within_the_tolerance() -> None:
    data = synthetic_dataset(3000, seed=1)
    model = SideslipGP(GpSettings(method="sparse", inducing_points=300)).fit(data)
    dense = model.export()
    compact = compact_variance(dense, gather(data).z)
    vf = compact.metadata["variance_factor"]
    assert vf["rank"] < 150 and compact.arrays["var_pos"].shape == (0, 300)
    z = gather(synthetic_dataset(800, seed=2)).z
    v0, v1 = dense.runtime().variance(z), compact.runtime().variance(z)
    assert np.abs(np.sqrt(v1) / np.sqrt(v0) - 1.0).max() <= 0.01


def test_format_1_files_still_load_and_a_wrong_rank_is_refused(
        default_model: dict[str, Any]) -> None:
    dense = default_model["dense"]
    files = dense.to_bytes()
    meta = json.loads(files["kernel.json"])
    meta["format_version"] = 1  # what every artifact before the compact factor says
    arrays, got = decode(files[NPZ_NAME], json.dumps(meta).encode())
    assert got["format_version"] == 1 and arrays["var_neg"].shape == (2000, 2000)
    compact = default_model["compact"]
    bad = {**compact.metadata, "variance_factor": {
        **compact.metadata["variance_factor"], "rank": 7}}
    with pytest.raises(KernelDataError, match="variance_factor"):
        encode(compact.arrays, bad)
    meta_bad = json.dumps({**compact.full_metadata(),
                           "variance_factor": bad["variance_factor"]}).encode()
    with pytest.raises(KernelDataError, match="variance_factor"):
        KernelData.from_bytes({NPZ_NAME: compact.to_bytes()[NPZ_NAME], "kernel.json": meta_bad})


def test_only_the_variance_factor_is_stored_in_float32(default_model: dict[str, Any]) -> None:
    """The mean's arrays are written in float64 whatever they were given in."""
    compact = default_model["compact"]
    arrays = {**compact.arrays, "weights": compact.arrays["weights"].astype(np.float32)}
    npz = encode(arrays, compact.metadata)[NPZ_NAME]
    with zipfile.ZipFile(io.BytesIO(npz)) as zf:
        dtypes = {}
        for name in zf.namelist():
            with zf.open(name) as f:
                np.lib.format.read_magic(f)
                dtypes[name.removesuffix(".npy")] = np.lib.format.read_array_header_1_0(f)[2]
    assert dtypes.pop("var_neg") == np.float32 and dtypes.pop("var_pos") == np.float32
    assert all(d == np.float64 for d in dtypes.values())

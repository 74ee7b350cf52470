"""SideslipGP: fitting, labels, selection record, presets, sparse vs exact, export."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from adt.errors import DatasetError, FitError, KernelDataError
from adt.gp_training import ArrayDataset, GpSettings, KernelData, SideslipGP, gather
from adt.gp_training.model import ladder_sizes, paper_hyper
from adt.gp_training.synthetic import sideslip, synthetic_dataset

FAST = {"restarts": 1, "restart_points": 100, "refine_points": 200, "max_iter": 40}


@pytest.fixture(scope="module")
def data() -> ArrayDataset:
    return synthetic_dataset(4000, seed=3, segments=6)


@pytest.fixture(scope="module")
def gp(data: ArrayDataset) -> SideslipGP:
    return SideslipGP(GpSettings(hyperparameters="learn", max_points=400, **FAST)).fit(data)


def test_fit_predicts_held_out_drives(gp: SideslipGP) -> None:
    test = gather(synthetic_dataset(1000, seed=9, segments=2))
    mean, std = gp.predict_with_std(test.z)
    assert mean.shape == std.shape == (1000,)
    err = np.degrees(np.abs(mean - test.alpha))
    assert err.mean() < 0.2
    assert np.all(std > 0)
    assert gp.predict(test.z[0]).shape == (1,)


def test_learned_state_and_selection_record(gp: SideslipGP, data: ArrayDataset) -> None:
    assert gp.support_.shape == (400, 3)
    assert gp.label_source_ == "truth"
    sel = gp.selection_
    assert sel.n_rows == 4000 and sel.n_support == 400 and sel.mirrored
    assert sum(sel.support_per_segment.values()) == 400
    assert set(sel.rows_per_segment) == {f"synthetic/{i}" for i in range(6)}
    assert math.sqrt(gp.noise_variance) >= math.radians(0.2) * (1 - 1e-9)  # exp(log): ulps
    # covers the space: the extremes of phi are among the support points
    phi = np.asarray(data.column("truth_phi"), dtype=np.float64)
    assert gp.support_[:, 0].max() > np.percentile(phi, 99)


def test_labels_choose_one_source_for_inputs_and_labels(data: ArrayDataset) -> None:
    ekf = gather(data, "ekf")
    np.testing.assert_array_equal(ekf.z[:, 0], data.column("phi"))
    np.testing.assert_array_equal(ekf.alpha, data.column("alpha"))
    no_truth = ArrayDataset({k: v for k, v in data.columns.items()
                             if not k.startswith("truth_")}, "real")
    assert gather(no_truth).label_source == "ekf"
    with pytest.raises(DatasetError, match="truth_alpha"):
        gather(no_truth, "truth")


def test_unfitted_and_bad_input_raise() -> None:
    with pytest.raises(FitError, match="not fitted"):
        SideslipGP().predict(np.zeros((1, 3)))
    with pytest.raises(FitError, match=r"must be \(n, 3\)"):
        SideslipGP().fit_arrays(np.zeros((5, 2)), np.zeros(5))


def test_paper_preset_units() -> None:
    scale = np.array([0.3, 0.05, 0.3])
    std = paper_hyper(GpSettings(hyperparameters="paper"), scale)
    assert std.length_scales.tolist() == [6.0, 6.0, 6.0]
    assert std.signal_variance == 1.0 and std.noise_variance == 1e-3
    deg = paper_hyper(GpSettings(hyperparameters="paper", paper_length_scale_units="degrees"),
                      scale)
    np.testing.assert_allclose(deg.length_scales * scale, [math.radians(6), math.radians(6), 6])
    si = paper_hyper(GpSettings(hyperparameters="paper", paper_length_scale_units="si"), scale)
    np.testing.assert_allclose(si.length_scales * scale, 6.0)


def test_sparse_with_every_point_inducing_equals_exact() -> None:
    rng = np.random.default_rng(0)
    z = np.column_stack([rng.uniform(-0.7, 0.7, 150), rng.uniform(-0.2, 0.2, 150),
                         rng.uniform(4, 5, 150)])
    y = sideslip(z[:, 0], z[:, 1], z[:, 2])
    common = {"hyperparameters": "paper", "max_points": 150, "mirror": False,
              "sideslip_lag_s": 0.0}
    exact = SideslipGP(GpSettings(**common)).fit_arrays(z, y)
    sparse = SideslipGP(GpSettings(method="sparse", inducing_points=150, **common)
                        ).fit_arrays(z, y)
    zq = z[::7] + 0.01
    np.testing.assert_allclose(sparse.predict(zq), exact.predict(zq), atol=1e-6)


def test_sparse_trains_on_many_rows() -> None:
    data = synthetic_dataset(60_000, seed=5, segments=10)
    gp = SideslipGP(GpSettings(method="sparse", hyperparameters="learn", inducing_points=128,
                                max_points=300, **FAST)
                    ).fit(data)
    assert gp.support_.shape == (128, 3)
    test = gather(synthetic_dataset(2000, seed=6, segments=2))
    assert np.degrees(np.abs(gp.predict(test.z) - test.alpha)).mean() < 0.2


def test_export_metadata_and_roundtrip(gp: SideslipGP) -> None:
    kd = gp.export()
    meta = kd.full_metadata()
    assert meta["format"] == "adt.sideslip-kernel" and meta["label_source"] == "truth"
    assert meta["selection"]["n_support"] == 400
    assert meta["settings"]["max_points"] == 400
    files = kd.to_bytes()
    assert set(files) == {"kernel.npz", "kernel.json"}
    back = KernelData.from_bytes(files)
    np.testing.assert_array_equal(back.arrays["weights"], gp.weights_)  # exact: npz keeps bits
    with pytest.raises(KernelDataError):
        KernelData.from_bytes({"kernel.npz": files["kernel.npz"]})


class _PipelineLike:
    """Shaped like adt.pipeline's Dataset: column() raising KeyError, metadata.id, no has()."""

    def __init__(self, ds: ArrayDataset) -> None:
        self._ds = ds
        self.metadata = SimpleNamespace(id="ds-7")

    def column(self, name: str) -> np.ndarray:
        if not self._ds.has(name):
            raise KeyError(name)
        return self._ds.column(name)


def test_reads_a_pipeline_shaped_dataset(data: ArrayDataset) -> None:
    s = gather(_PipelineLike(data))  # type: ignore[arg-type]
    assert s.dataset_ids == ("ds-7",) and s.label_source == "truth"
    assert s.groups[0] == "ds-7/0"


def test_ladder_grows_geometrically_to_the_last_cover() -> None:
    assert ladder_sizes(200, 2000, 2.5) == [200, 500, 1250, 2000]
    assert ladder_sizes(200, 1000, 2.5) == [200, 500, 1000]
    assert ladder_sizes(200, 220, 2.5) == [200, 220]
    assert ladder_sizes(300, 150, 2.5) == [150]


def test_fit_honours_the_mirror_setting() -> None:
    # left turns only: with the mirror image a right turn is predicted as the mirror of the
    # left one; without it the model knows nothing about right turns
    rng = np.random.default_rng(4)
    z = np.column_stack([rng.uniform(0.05, 0.6, 300), rng.uniform(-0.1, 0.1, 300),
                         rng.uniform(4, 5, 300)])
    y = sideslip(z[:, 0], z[:, 1], z[:, 2])
    right = z[:20] * np.array([-1.0, -1.0, 1.0])
    for mirror in (True, False):
        gp = SideslipGP(GpSettings(hyperparameters="paper", max_points=200, mirror=mirror,
                                   sideslip_lag_s=0.0)
                        ).fit_arrays(z, y)
        err = np.degrees(np.abs(gp.predict(right) + gp.predict(z[:20])))
        assert (err.max() < 0.1) == mirror
        assert gp.selection_.n_rows == 300 and gp.selection_.mirrored == mirror

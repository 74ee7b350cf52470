"""The numpy sideslip runtime against the torch posterior, finite differences and bad files."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from adt.errors import KernelDataError
from adt.gp_training import GpSettings, SideslipGP
from adt.gp_training.synthetic import synthetic_dataset
from adt.sideslip import SideslipRuntime
from numerics import assert_within, runtime_bounds

pytestmark = pytest.mark.numerics


@pytest.fixture(scope="module", params=[("exact", "learn"), ("sparse", "learn"),
                                        ("exact", "paper")], ids=lambda p: "-".join(p))
def fitted(request: pytest.FixtureRequest) -> SideslipGP:
    method, preset = request.param
    settings = GpSettings(method=method, hyperparameters=preset, max_points=300,
                          inducing_points=64, restarts=1, restart_points=100, refine_points=150)
    return SideslipGP(settings).fit(synthetic_dataset(3000, seed=4))


def _points(rt: SideslipRuntime, n: int, seed: int = 0) -> np.ndarray:
    lo, hi = rt.box
    span = hi - lo
    return np.random.default_rng(seed).uniform(lo - 0.2 * span, hi + 0.2 * span, (n, 3))


def _bounds(fitted: SideslipGP, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One evaluation path's (runtime batch or one-point, or torch) rounding bounds on the
    mean (b,), gradient (b, 3) and variance (b,) at z (b, 3): numerics.runtime_bounds (torch
    solves with the Cholesky factor where the runtime multiplies by its inverse)."""
    return runtime_bounds(fitted.export().arrays, z, fitted.settings.method == "exact")


def test_equals_torch_posterior(fitted: SideslipGP) -> None:
    rt = fitted.export().runtime()
    z = _points(rt, 200)
    mean, std = fitted.predict_with_std(z)
    # two paths, each within _bounds of the exact value: 2 x each
    bm, _, bv = _bounds(fitted, z)
    assert_within(rt.mean(z), mean, 2 * bm, "mean")
    assert_within(rt.variance(z), std**2, 2 * bv, "variance")
    assert_within(rt.mean_and_gradient(z)[0], mean, 2 * bm, "mean_and_gradient")
    lo, hi = rt.box
    far = np.stack([hi + 50 * (hi - lo), lo - 3 * (hi - lo)])  # no overflow far outside
    mf, sf = fitted.predict_with_std(far)
    bmf, _, bvf = _bounds(fitted, far)
    assert_within(rt.mean(far), mf, 2 * bmf, "mean far")
    assert_within(rt.variance(far), sf**2, 2 * bvf, "variance far")
    assert_within(rt.mean_and_gradient(far)[0], mf, 2 * bmf, "mean_and_gradient far")
    assert_within(rt.mean(far[0]), mf[0], 2 * bmf[0], "one-point mean far")
    assert_within(rt.mean_and_gradient(far[0])[0], mf[0], 2 * bmf[0], "one-point far")
    for i, (zi, mi, si) in enumerate(zip(z[:5], mean[:5], std[:5], strict=True)):
        assert_within(rt.mean(zi), mi, 2 * bm[i], "one-point mean")
        assert_within(rt.variance(zi), si**2, 2 * bv[i], "one-point variance")
        assert_within(rt.mean_and_gradient(zi)[0], mi, 2 * bm[i], "one-point m_and_g")


def test_gradient_matches_central_differences(fitted: SideslipGP) -> None:
    rt = fitted.export().runtime()
    z = _points(rt, 20, seed=1)
    _, grad = rt.mean_and_gradient(z)
    assert grad.shape == (20, 3)
    h = np.array([1e-5, 1e-5, 1e-4])
    fd = np.empty_like(grad)
    for j in range(3):
        e = np.zeros(3)
        e[j] = h[j]
        fd[:, j] = (rt.mean(z + e) - rt.mean(z - e)) / (2 * h[j])
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-8)
    # the one-point path (gemv) and the batch (gemm): each within _bounds, 2 x apart
    g1 = rt.mean_and_gradient(z[3])[1]
    assert_within(g1, grad[3], 2 * _bounds(fitted, z[3:4])[1][0], "one-point gradient")


def test_work_arrays_are_reused_safely(fitted: SideslipGP) -> None:
    from adt.sideslip.runtime import CACHED_ROWS

    rt = fitted.export().runtime()
    z = _points(rt, CACHED_ROWS + 10, seed=2)
    ref_m, ref_g = fitted.export().runtime().mean_and_gradient(z)  # a fresh instance
    # another batch size may take another BLAS kernel: each within _bounds, 2 x apart
    bm, bg, _ = _bounds(fitted, z)
    for rows in (20, 5, 20, CACHED_ROWS + 10, 1):  # grow, shrink, beyond the cache
        m, g = rt.mean_and_gradient(z[:rows])
        assert_within(m, ref_m[:rows], 2 * bm[:rows], f"mean, {rows} rows")
        assert_within(g, ref_g[:rows], 2 * bg[:rows], f"gradient, {rows} rows")
    _, g1 = rt.mean_and_gradient(z[0])
    k1 = rt.kernel_vector(z[0])
    g1_copy, k1_copy = g1.copy(), k1.copy()
    rt.mean_and_gradient(z[1])  # results are new arrays, not views of the work arrays
    rt.kernel_vector(z[1])
    # exact: nothing may write into a returned array
    np.testing.assert_array_equal(g1, g1_copy)
    np.testing.assert_array_equal(k1, k1_copy)
    m5, g5 = rt.mean_and_gradient(z[:5])
    rt.mean_and_gradient(z[5:10])
    assert_within(g5, ref_g[:5], 2 * bg[:5], "gradient, kept")
    assert_within(m5, ref_m[:5], 2 * bm[:5], "mean, kept")


def test_bytes_and_files_roundtrip(fitted: SideslipGP, tmp_path: object) -> None:
    kd = fitted.export()
    files = kd.to_bytes()
    rt = SideslipRuntime.from_bytes(files["kernel.npz"], files["kernel.json"])
    npz, js = kd.save(tmp_path)  # type: ignore[arg-type]
    rt2 = SideslipRuntime.from_files(npz, js)
    z = _points(rt, 10)
    # exact: the same arrays through the same arithmetic
    np.testing.assert_array_equal(rt.mean(z), rt2.mean(z))
    assert rt.metadata["method"] == fitted.settings.method
    assert rt.n_support == fitted.support_.shape[0]


def test_clamp_to_training_box(fitted: SideslipGP) -> None:
    rt = fitted.export().runtime()
    lo, hi = rt.box
    inside = 0.5 * (lo + hi)
    outside = hi + 1.0
    zc, mask = rt.clamp(np.stack([inside, outside]))
    # exact: clipping rounds nothing
    np.testing.assert_array_equal(zc[0], inside)
    np.testing.assert_array_equal(zc[1], hi)
    assert mask.tolist() == [False, True]
    assert not bool(rt.clamp(inside)[1])


def _npz(**arrays: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]
    return buf.getvalue()


def test_rejects_bad_kernel_data(fitted: SideslipGP) -> None:
    files = fitted.export().to_bytes()
    meta = json.loads(files["kernel.json"])
    with pytest.raises(KernelDataError, match="format"):
        SideslipRuntime.from_bytes(files["kernel.npz"], json.dumps({**meta, "format": "x"})
                                   .encode())
    with pytest.raises(KernelDataError, match="npz"):
        SideslipRuntime.from_bytes(b"not a zip", files["kernel.json"])
    with pytest.raises(KernelDataError, match="missing"):
        SideslipRuntime.from_bytes(_npz(support=np.zeros((2, 3))), files["kernel.json"])
    pickled = _npz(support=np.array([object()], dtype=object))
    with pytest.raises(KernelDataError):
        SideslipRuntime.from_bytes(pickled, files["kernel.json"])
    with pytest.raises(KernelDataError, match="JSON"):
        SideslipRuntime.from_bytes(files["kernel.npz"], b"{")

"""The compiled gray-box sideslip (adt.controller.graybox_compiled) against the numpy
reference (GrayBoxPrediction(..., compiled=False) on the SideslipRuntime): within the
rounding bounds of both paths, clamps and out-of-domain counts alike, NaN where the
reference has NaN."""

from __future__ import annotations

import numpy as np
import pytest

from adt.controller.graybox_compiled import CompiledGrayBox
from adt.controller.models import GrayBoxPrediction
from adt.sideslip import SideslipRuntime
from numerics import FN, assert_within, follow_lag_bound, gamma, poly_exp_bound, runtime_bounds


def _runtime(n: int, seed: int) -> tuple[SideslipRuntime, dict[str, np.ndarray]]:
    """A kernel with n support points and weights that cancel (sum |k w| >> |mean|), as a
    trained model's do."""
    rng = np.random.default_rng(seed)
    support = np.column_stack([rng.uniform(-0.7, 0.7, n), rng.uniform(-0.2, 0.2, n),
                               rng.uniform(1.0, 8.0, n)])
    arrays = {"support": support, "weights": rng.normal(0.0, 3.0, n),
              "mean": np.array(0.01), "length_scales": np.array([0.8, 1.5, 2.0]),
              "signal_variance": np.array(0.7), "noise_variance": np.array(1e-3),
              "input_offset": support.mean(axis=0), "input_scale": support.std(axis=0),
              "var_neg": np.eye(n)[:1], "var_pos": np.zeros((0, n)),
              "box_min": support.min(axis=0), "box_max": support.max(axis=0)}
    return SideslipRuntime(arrays, {"format": "adt.sideslip-kernel", "format_version": 1,
                                    "sideslip_lag_s": 0.3}), arrays


def _points(rt: SideslipRuntime, n: int, seed: int) -> np.ndarray:
    """n points (n, 6), a fifth outside the box, the first three equal (dead-time steps)."""
    rng = np.random.default_rng(seed)
    lo, hi = rt.box
    x = np.zeros((n, 6))
    x[:, 3:6] = lo - 0.1 * (hi - lo) + 1.2 * (hi - lo) * rng.random((n, 3))
    x[1:3] = x[0]
    return x


def _g_bounds(arrays: dict[str, np.ndarray], rt: SideslipRuntime, x: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Both paths' rounding bounds on g and its gradient at x's clamped points: the
    runtime's, and the compiled exp's own error on every term."""
    z = np.clip(x[:, 3:6], rt.box[0], rt.box[1])
    mean_b, grad_b, _ = runtime_bounds(arrays, z)
    c = arrays["input_scale"] * arrays["length_scales"]
    xu = (arrays["support"] - arrays["input_offset"]) / c
    u = (z - arrays["input_offset"]) / c
    sf2 = float(arrays["signal_variance"])
    e = np.log(sf2) - 0.5 * ((u[:, None, :] - xu[None, :, :]) ** 2).sum(-1)
    kw = np.abs(np.exp(e) * arrays["weights"])
    rel = poly_exp_bound(e)
    floor = np.where(e < -64.0, np.exp(-64.0) * np.abs(arrays["weights"]), 0.0)  # clamped
    extra = (rel * kw + floor).sum(1)
    extra_g = ((rel * kw + floor) @ np.abs(xu) + np.abs(u) * extra[:, None]) / c
    return 2 * mean_b + extra, 2 * grad_b + extra_g


@pytest.mark.numerics
@pytest.mark.parametrize("n_support", [2000, 4000])
def test_the_static_map_agrees_with_the_runtime(n_support: int) -> None:
    rt, arrays = _runtime(n_support, seed=n_support)
    x = _points(rt, 40, seed=1)
    fast = GrayBoxPrediction(rt, lag_s=0.0)
    ref = GrayBoxPrediction(rt, lag_s=0.0, compiled=False)
    assert fast._fast is not None and ref._fast is None
    tau = np.zeros(x.shape[0])
    a, b = fast.sideslip(x, tau), ref.sideslip(x, tau)
    mb, gb = _g_bounds(arrays, rt, x)
    assert_within(a.alpha, b.alpha, mb)
    assert_within(a.grad, b.grad, gb)
    np.testing.assert_array_equal(a.outside, b.outside)
    assert a.out_of_domain == b.out_of_domain == int(np.count_nonzero(b.outside)) > 0
    assert np.all(a.grad[np.clip(x[:, 3:6], *rt.box) != x[:, 3:6]] == 0.0)  # clamped: 0


@pytest.mark.numerics
def test_the_lagged_model_agrees_with_the_runtime() -> None:
    rt, arrays = _runtime(2000, seed=3)
    x = _points(rt, 23, seed=2)
    tau = np.r_[0.0, 0.25, 0.5, 0.5 + 0.3 * np.arange(1, 21)]
    fast, ref = GrayBoxPrediction(rt), GrayBoxPrediction(rt, compiled=False)
    assert fast.lag_s == 0.3 and fast.depends_on_tau
    for m in (fast, ref):
        m.measure(x[0], 0.05)
    a, b = fast.sideslip(x, tau), ref.sideslip(x, tau)
    mb, gb = _g_bounds(arrays, rt, x)
    g = ref._static(x).alpha
    dt = np.diff(tau, prepend=0.0)
    lag_b = (follow_lag_bound(g, dt, 0.3, 0.05) + follow_lag_bound(g, dt, 0.3, 0.05, False)
             + np.max(mb))  # the lag averages g's errors with weights summing to <= 1
    assert_within(a.alpha, b.alpha, lag_b)
    assert_within(a.grad, b.grad, gb + (gamma(2) + 2 * FN) * np.abs(b.grad))
    assert a.out_of_domain == b.out_of_domain
    np.testing.assert_array_equal(a.outside, b.outside)


def test_nan_points_give_nan_where_the_reference_does() -> None:
    rt, _ = _runtime(300, seed=4)
    x = _points(rt, 6, seed=5)
    x[4, 4] = np.nan
    fast, ref = GrayBoxPrediction(rt, lag_s=0.0), GrayBoxPrediction(rt, lag_s=0.0,
                                                                     compiled=False)
    a, b = fast.sideslip(x, np.zeros(6)), ref.sideslip(x, np.zeros(6))
    np.testing.assert_array_equal(np.isnan(a.alpha), np.isnan(b.alpha))
    np.testing.assert_array_equal(np.isnan(a.grad), np.isnan(b.grad))
    assert a.outside[4] and b.outside[4]


def test_only_a_plain_runtime_takes_the_compiled_path() -> None:
    rt, _ = _runtime(50, seed=6)

    class Shifted(SideslipRuntime):
        def mean_and_gradient(self, z):  # type: ignore[no-untyped-def]
            m, g = super().mean_and_gradient(z)
            return m + 0.1, g

    shifted = Shifted({k: v for k, v in _runtime(50, seed=6)[1].items()},
                      {"format": "adt.sideslip-kernel", "format_version": 1})
    assert CompiledGrayBox.of(rt) is not None
    assert CompiledGrayBox.of(shifted) is None
    x = _points(rt, 4, seed=7)
    m = GrayBoxPrediction(shifted, lag_s=0.0)
    np.testing.assert_allclose(m.sideslip(x, np.zeros(4)).alpha,
                               GrayBoxPrediction(rt, lag_s=0.0).sideslip(x, np.zeros(4)).alpha
                               + 0.1, atol=1e-9)

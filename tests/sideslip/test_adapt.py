"""The online residual GP: exact incremental algebra, learning, budget, export, labels."""

from __future__ import annotations

import numpy as np
import pytest

from adt.errors import ConfigError
from adt.gp_training import GpSettings, SideslipGP
from adt.gp_training.synthetic import sideslip, synthetic_dataset
from adt.gp_training.train import train_model
from adt.sideslip import SideslipRuntime
from adt.sideslip.adapt import AdaptiveSideslip, AdaptSettings, LagLabeller
from adt.sideslip.kernel_format import encode
from numerics import U, assert_within, gamma, runtime_bounds, solve_rel_bound


@pytest.fixture(scope="module")
def base() -> SideslipRuntime:
    settings = GpSettings(max_points=150, sideslip_lag_s=0.0)
    return SideslipGP(settings).fit(synthetic_dataset(1500, seed=3)).export().runtime()


def _points(rt: SideslipRuntime, n: int, seed: int) -> np.ndarray:
    lo, hi = rt.box
    return np.random.default_rng(seed).uniform(lo, hi, (n, 3))


def _shifted(z: np.ndarray) -> np.ndarray:
    """A new site's map: 30 % more sideslip than the synthetic truth."""
    return 1.3 * sideslip(z[:, 0], z[:, 1], z[:, 2])


@pytest.mark.numerics
def test_incremental_inverse_is_exact_after_replacements(base: SideslipRuntime) -> None:
    s = AdaptSettings(budget=25, replace_radius=0.3, min_std=0.0, refresh_every=10_000,
                      discrepancy_rms=0.0)
    ad = AdaptiveSideslip(base, s)
    z = _points(base, 200, 1)
    for zi, yi in zip(z, _shifted(z), strict=True):
        ad.observe(zi, float(yi))
    assert ad.n == 25 and ad.replaced > 0 and ad.labels_taken == 200
    n = ad.n
    k = ad._k(ad._u[:n]) + s.noise_std**2 * np.eye(n)
    np.testing.assert_allclose(ad._minv[:n, :n] @ k, np.eye(n), atol=1e-6)
    # the mean equals an exact GP on the held points (residual labels) over the base mean
    q = _points(base, 50, 2)
    w = np.linalg.solve(k, ad._y[:n])
    kq = ad._k(ad._scaled(q))
    exact = base.mean(q) + kq @ w
    # the same base mean and k(q) in both: they differ by k(q) . (w_ad - w), w_ad = minv y.
    # With the measured residual E = minv K - I, w_ad - K^-1 y = E K^-1 y; then the matvec's
    # and the solve's rounding, and the two final n-term sums
    minv = ad._minv[:n, :n]
    E = np.abs(minv @ k - np.eye(n)) + gamma(n) * np.abs(minv) @ np.abs(k)
    dw = (E @ np.abs(w) + gamma(n) * np.abs(minv) @ np.abs(ad._y[:n])
          + solve_rel_bound(k) * np.abs(w).max())
    bound = kq @ dw + 2 * gamma(n + 1) * (kq @ np.abs(w) + np.abs(base.mean(q)))
    assert_within(ad.mean(q), exact, bound, "incremental against exact")


@pytest.mark.numerics
def test_learns_a_new_site_deterministically(base: SideslipRuntime) -> None:
    def run() -> AdaptiveSideslip:
        ad = AdaptiveSideslip(base, AdaptSettings(budget=120))
        rng = np.random.default_rng(5)
        z = _points(base, 600, 6)
        for zi, yi in zip(z, _shifted(z) + rng.normal(0.0, 0.005, 600), strict=True):
            ad.observe(zi, float(yi))
        return ad

    a, b = run(), run()
    q = _points(base, 300, 7)
    np.testing.assert_array_equal(a.mean(q), b.mean(q))  # exact: the same run twice
    err_frozen = np.abs(base.mean(q) - _shifted(q)).mean()
    err_adapted = np.abs(a.mean(q) - _shifted(q)).mean()
    assert a.n <= 120  # the budget holds
    assert err_adapted < 0.5 * err_frozen
    # the model is surer where it learnt than the base model: v0 vr / sf^2 <= v0 up to the
    # rounding of vr = sf^2 - k^T minv k (gamma_{n+2} |k|^T |minv| |k|) and of the product
    kq = a._k(a._scaled(q))
    quad = np.einsum("ij,ij->i", kq @ np.abs(a._minv[: a.n, : a.n]), kq)
    v0 = base.variance(q)
    assert np.all(a.variance(q) <= v0 + v0 * (gamma(a.n + 2) * quad / a._sf2 + U))


@pytest.mark.numerics
def test_gradient_matches_finite_differences(base: SideslipRuntime) -> None:
    ad = AdaptiveSideslip(base)
    z = _points(base, 80, 8)
    for zi, yi in zip(z, _shifted(z), strict=True):
        ad.observe(zi, float(yi))
    q = _points(base, 6, 9)
    _, g = ad.mean_and_gradient(q)
    for j in range(3):
        d = np.zeros(3)
        d[j] = 1e-6
        fd = (ad.mean(q + d) - ad.mean(q - d)) / 2e-6
        np.testing.assert_allclose(g[:, j], fd, atol=1e-6)
    a1, g1 = ad.mean_and_gradient(q[0])
    # two paths over the base's and the residual's support points: each within the bound of
    # their union as one kernel (the export's; numerics.runtime_bounds)
    bm, bg, _ = runtime_bounds(ad.export({})[0], q[:1])
    assert_within(a1, ad.mean(q[0]), 2 * bm[0], "one-point mean")
    assert_within(g1, g[0], 2 * bg[0], "one-point gradient")


@pytest.mark.numerics
def test_export_is_ordinary_kernel_data(base: SideslipRuntime) -> None:
    ad = AdaptiveSideslip(base)
    z = _points(base, 60, 10)
    for zi, yi in zip(z, _shifted(z), strict=True):
        ad.observe(zi, float(yi))
    arrays, meta = ad.export({"parent": "v1", "drive": {"track": "t"}})
    rt = SideslipRuntime(arrays, {"format": "adt.sideslip-kernel", "format_version": 1, **meta})
    q = _points(base, 40, 11)
    # the exported runtime and the adaptive model sum the same terms (r's weights rescaled to
    # g0's kernel: U of each more): each path within numerics.runtime_bounds, 3 x covers all
    bm, bg, _ = runtime_bounds(arrays, q)
    assert_within(rt.mean(q), ad.mean(q), 3 * bm, "mean")
    assert_within(rt.mean_and_gradient(q)[1], ad.mean_and_gradient(q)[1], 3 * bg, "gradient")
    assert rt.n_support == base.n_support + ad.n
    assert meta["adaptation"]["parent"] == "v1"


def test_export_of_a_compact_base_is_stored_and_keeps_its_variance() -> None:
    # what adt train stores (a low-rank, float32 variance factor): the adapted model's factor
    # is padded for the new points and still says what it is, so it encodes and loads
    settings = GpSettings(max_points=400, sideslip_lag_s=0.0)
    base = train_model(synthetic_dataset(3000, seed=4), settings).kernel.runtime()
    assert base.metadata["variance_factor"]["of"] == base.n_support
    ad = AdaptiveSideslip(base)
    z = _points(base, 60, 12)
    for zi, yi in zip(z, _shifted(z), strict=True):
        ad.observe(zi, float(yi))
    assert ad.n > 0
    arrays, meta = ad.export({"parent": "v1"})
    files = encode(arrays, meta)
    rt = SideslipRuntime.from_bytes(files["kernel.npz"], files["kernel.json"])
    assert rt.n_support == base.n_support + ad.n
    assert rt.metadata["variance_factor"]["of"] == rt.n_support
    assert arrays["var_neg"].dtype == base._var_neg.dtype
    # the variance rows are the base's, zero on r's points: the latent variance is the base's
    q = _points(base, 30, 13)
    np.testing.assert_allclose(rt.variance(q), base.variance(q), rtol=1e-5,
                               atol=1e-6 * base.signal_variance)


def test_calibration_scale_follows_the_errors(base: SideslipRuntime) -> None:
    ad = AdaptiveSideslip(base)
    rng = np.random.default_rng(0)
    for e in rng.normal(0.0, 0.004, 300):
        ad.record_error(float(e), 0.002)
    assert ad.calibration_scale() == pytest.approx(2.0, rel=0.15)


@pytest.mark.numerics
def test_lag_labeller_recovers_the_static_target() -> None:
    lab = LagLabeller(lag_s=0.3, delay_s=1.0, half_window_s=1.0, every_s=0.3)
    out = []
    for i in range(100):  # alpha = 0.01 t at 10 Hz: target alpha + 0.3 * 0.01
        t = 0.1 * i
        out += lab.push(t, [t, 0.0, 4.0], 0.01 * t)
    assert len(out) > 20
    # the least-squares line over m = 21 samples (+- 1 s at 10 Hz) of |alpha| <= 0.1 rad:
    # slope within (gamma_{2m+2} + U) m 0.1 / sxx (sxx = sum dt^2 = 7.7 s^2, the data's own
    # rounding U included), intercept within gamma_{m+3} 0.1 + 1 s x that; the label's time
    # is a sample's to the times' sums (gamma_100 10 s), worth 0.01 rad/s of it
    m, amax = 21, 0.1
    slope_b = (gamma(2 * m + 2) + U) * m * amax / 7.7
    target_b = gamma(m + 3) * amax + (1.0 + 0.3) * slope_b + 0.01 * gamma(100) * 10.0
    for z, target, rate in out:
        assert_within(target, 0.01 * z[0] + 0.003, target_b + gamma(3) * 0.1, "target")
        assert_within(rate, 0.01, slope_b, "rate")
    with pytest.raises(ConfigError):
        LagLabeller(0.3, delay_s=3.0)


@pytest.mark.numerics
def test_the_gate_keeps_a_right_model_as_it_is(base: SideslipRuntime) -> None:
    """Labels that agree with the base model within the label noise teach nothing; labels
    of a new ground open the gate after ``gate_window`` labels, and the waiting ones are
    learnt too."""
    rng = np.random.default_rng(4)
    s = AdaptSettings(gate_window=20, discrepancy_rms=0.0095)
    right = AdaptiveSideslip(base, s)
    z = _points(base, 200, 12)
    for zi in z:  # label error 0.3 deg, about what the fixed-lag smoother gives
        right.observe(zi, float(base.mean(zi)) + rng.normal(0.0, np.radians(0.3)))
    assert right.labels_seen == 200 and right.labels_taken == 0 and right.n == 0
    assert not right.learning
    np.testing.assert_array_equal(right.mean(z), base.mean(z))  # exact: nothing learnt

    wrong = AdaptiveSideslip(base, s)
    taken, gate = [], []
    for zi in z[:40]:
        taken.append(wrong.observe(zi, float(base.mean(zi)) + np.radians(1.0)))
        gate.append(wrong.learning)
    assert not any(taken[:19]) and taken[19] and gate[19] and not any(gate[:19])
    assert wrong.labels_taken >= 20  # the 19 waiting labels came in with the 20th
    err = np.abs(wrong.mean(z[:40]) - base.mean(z[:40]) - np.radians(1.0)).mean()
    assert err < np.radians(0.3)


@pytest.mark.numerics
def test_lag_labeller_takes_a_smoothers_window() -> None:
    """push_window replaces the samples by the smoother's revised ones: the labels follow
    the window, not what was pushed before."""
    lab = LagLabeller(lag_s=0.3, delay_s=1.7, half_window_s=0.3, every_s=0.3)
    for i in range(150):  # a filtered estimate that is wrong by 0.05 rad
        lab.push(0.01 * i, [0.0, 0.0, 4.0], 0.05)
    t = np.arange(0.0, 3.0, 0.01)
    z = np.column_stack([t, np.zeros_like(t), np.full_like(t, 4.0)])
    w = t > 0.5
    out = lab.push_window(t[w], z[w], 0.02 * t[w])
    assert len(out) >= 2
    # as above: m = 61 samples (+- 0.3 s at 100 Hz), |alpha| <= 0.06 rad, sxx = 1.89 s^2;
    # the time column is np.arange's (k 0.01: U 3 s)
    m, amax = 61, 0.06
    slope_b = (gamma(2 * m + 2) + U) * m * amax / 1.89
    target_b = gamma(m + 3) * amax + (0.3 + 0.3) * slope_b + 0.02 * U * 3.0
    for zi, target, _ in out:  # alpha = 0.02 t: target 0.02 t + 0.3 * 0.02
        assert zi[0] <= 3.0 - 1.7 + 1e-9  # the labeller's window search has 1e-9 s slack
        assert_within(target, 0.02 * zi[0] + 0.006, target_b + gamma(3) * 0.06, "target")
    assert lab.push_window(t[:0], z[:0], t[:0]) == []
    with pytest.raises(ValueError):
        lab.push_window(t, z[:-1], t)

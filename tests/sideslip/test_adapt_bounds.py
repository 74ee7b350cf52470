"""The truck's learner under hostile labels: what it refuses, how far one label moves it, and
that no sequence of labels takes its mean beyond the training bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from adt.errors import ConfigError
from adt.gp_training import GpSettings, SideslipGP
from adt.gp_training.synthetic import synthetic_dataset
from adt.sideslip import SideslipRuntime
from adt.sideslip.adapt import AdaptiveSideslip, AdaptSettings
from numerics import assert_within, runtime_bounds


@pytest.fixture(scope="module")
def base() -> SideslipRuntime:
    settings = GpSettings(max_points=120, sideslip_lag_s=0.0)
    return SideslipGP(settings).fit(synthetic_dataset(1200, seed=3)).export().runtime()


def _grid(rt: SideslipRuntime, k: int = 7) -> np.ndarray:
    lo, hi = rt.box
    axes = [np.linspace(lo[i], hi[i], k) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _centre(rt: SideslipRuntime) -> np.ndarray:
    lo, hi = rt.box
    return 0.5 * (lo + hi)


def test_the_issues_probes_are_refused_and_counted(base: SideslipRuntime) -> None:
    """60 labels of 57 deg at one point, 40 of 1e300 rad: refused, the mean unchanged, and
    the run of refusals marks the estimator as suspect."""
    ad = AdaptiveSideslip(base, AdaptSettings(discrepancy_rms=0.0))
    z = _centre(base)
    before = float(ad.mean(z))
    for _ in range(60):
        assert not ad.observe(z, math.radians(57.0))
    for _ in range(40):
        assert not ad.observe(z, 1e300)
    assert ad.n == 0 and ad.labels_refused["alpha_bound"] == 100
    assert float(ad.mean(z)) == before
    assert ad.estimator_suspect and ad.longest_refused_run == 100
    assert ad.observe(z, before + 0.01)  # one good label ends the run of refusals
    assert not ad.estimator_suspect


def test_each_refusal_reason(base: SideslipRuntime) -> None:
    s = AdaptSettings(discrepancy_rms=0.0)
    ad = AdaptiveSideslip(base, s)
    z = _centre(base)
    lo, hi = base.box
    far = hi + (s.domain_margin + 0.01) * (hi - lo)
    near = hi + (s.domain_margin - 0.01) * (hi - lo)
    assert ad.refusal(z, math.nan) == "non_finite"
    assert ad.refusal(np.array([np.inf, 0.0, 4.0]), 0.0) == "non_finite"
    assert ad.refusal(z, 0.0, math.nan) == "non_finite"
    assert ad.refusal(z, s.alpha_bound * 1.001) == "alpha_bound"
    assert ad.refusal(z, s.alpha_bound * 0.999) is None
    assert ad.refusal(z, 0.0, s.rate_bound * 1.001) == "rate_bound"
    assert ad.refusal(z, 0.0, s.rate_bound * 0.999) is None
    assert ad.refusal(far, 0.0) == "domain"
    assert ad.refusal(near, 0.0) is None
    assert not ad.observe("not a point", 0.0)  # type: ignore[arg-type]
    assert ad.labels_refused["non_finite"] == 1 and ad.labels_seen == 1


def test_one_label_moves_the_mean_at_its_point_by_at_most_max_innovation(
        base: SideslipRuntime) -> None:
    """A label 14 deg away from the model (inside the bound) is learnt a step of at most
    ``max_innovation`` at a time: 60 such labels at one point climb, they do not jump."""
    s = AdaptSettings(discrepancy_rms=0.0)
    ad = AdaptiveSideslip(base, s)
    z = _centre(base)
    target = math.copysign(math.radians(14.0), -float(base.mean(z)) or 1.0)
    g = [float(ad.mean(z))]
    for _ in range(60):
        ad.observe(z, target)
        g.append(float(ad.mean(z)))
    steps = np.abs(np.diff(g))
    assert steps.max() <= s.max_innovation * (1 + 1e-9)
    assert ad.labels_clipped > 0
    assert abs(g[-1] - target) < abs(g[0] - target)  # it still learns, in bounded steps


def test_a_single_label_cannot_open_the_gate(base: SideslipRuntime) -> None:
    """With the gate on, one label at the bound among labels that agree leaves the gate
    closed: its innovation counts at most ``max_innovation``."""
    s = AdaptSettings()
    ad = AdaptiveSideslip(base, s)
    rng = np.random.default_rng(1)
    lo, hi = base.box
    z = rng.uniform(lo, hi, (s.gate_window, 3))
    ad.observe(z[0], s.alpha_bound * math.copysign(1.0, -float(base.mean(z[0])) or 1.0))
    for zi in z[1:]:
        ad.observe(zi, float(base.mean(zi)))
    assert not ad.learning and ad.n == 0


_label = st.tuples(
    st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-5.0, 25.0),  # z around the box
    st.one_of(st.floats(-0.5, 0.5), st.floats(allow_nan=True, allow_infinity=True)),
    st.one_of(st.none(), st.floats(-2.0, 2.0)),
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(labels=st.lists(_label, min_size=1, max_size=120), budget=st.integers(3, 40))
def test_no_sequence_of_labels_takes_the_mean_beyond_the_bound(
        base: SideslipRuntime, labels: list[tuple[float, float, float, float, float | None]],
        budget: int) -> None:
    s = AdaptSettings(budget=budget, discrepancy_rms=0.0, min_std=0.0, refresh_every=17)
    ad = AdaptiveSideslip(base, s)
    for phi, omega, vx, target, rate in labels:
        z = np.array([phi, omega, vx])
        before = float(ad.mean(z)) if np.all(np.isfinite(z)) else None
        taken = ad.observe(z, target, rate)
        if taken and before is not None and ad.settings.discrepancy_rms == 0.0:
            assert abs(float(ad.mean(z)) - before) <= s.max_innovation * (1 + 1e-6) + 1e-12
    q = np.vstack([_grid(base, 5), ad._z[: ad.n]])
    mean = ad.mean(q)
    a, grad = ad.mean_and_gradient(q)
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(grad))
    assert np.max(np.abs(mean)) <= s.alpha_bound
    # two paths over the base's and the learnt support points (where the base's weights
    # cancel): each within numerics.runtime_bounds of their union as one kernel, r's weights
    # rescaled to its kernel (U each more): 3 x that covers both
    n = ad.n
    union = {"support": np.vstack([base.support, ad._z[:n]]),
             "weights": np.concatenate([base._w, ad._w[:n] * (ad._sf2 / base.signal_variance)]),
             "mean": np.asarray(base.prior_mean), "length_scales": base.length_scales,
             "signal_variance": np.asarray(base.signal_variance),
             "input_offset": base._offset, "input_scale": base.input_scale}
    assert_within(a, mean, 3 * runtime_bounds(union, q)[0], "mean_and_gradient against mean")
    assert sum(ad.labels_refused.values()) + ad.labels_taken <= ad.labels_seen == len(labels)


def test_export_refuses_a_model_beyond_its_bound(base: SideslipRuntime) -> None:
    """The exported kernel has no output clip: a residual that would carry the mean beyond
    the bound (forced here into r's labels) is refused at export with the place named."""
    ad = AdaptiveSideslip(base, AdaptSettings(discrepancy_rms=0.0))
    z = _centre(base)
    assert ad.observe(z, float(base.mean(z)) + 0.01)
    ad.export()  # a sane model exports
    ad._y[0] = 10.0  # what no label can do: a residual of 10 rad
    ad._w[:1] = ad._minv[:1, :1] @ ad._y[:1]
    with pytest.raises(ConfigError, match="beyond its bound"):
        ad.export()


def test_settings_bounds_are_checked() -> None:
    with pytest.raises(ConfigError, match="alpha_bound"):
        AdaptSettings(alpha_bound=0.0)
    with pytest.raises(ConfigError, match="max_innovation"):
        AdaptSettings(max_innovation=math.inf)
    with pytest.raises(ConfigError, match="domain_margin"):
        AdaptSettings(domain_margin=-1.0)

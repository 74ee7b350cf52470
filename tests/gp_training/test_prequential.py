"""Prequential validation with online adaptation: no row is scored by its own label."""

from __future__ import annotations

import numpy as np
import pytest

from adt.gp_training import GpSettings, SideslipGP
from adt.gp_training.data import SideslipSamples
from adt.gp_training.synthetic import sideslip, synthetic_dataset
from adt.gp_training.validation import prequential_predictions, validate_prequential
from adt.sideslip import SideslipRuntime


@pytest.fixture(scope="module")
def runtime() -> SideslipRuntime:
    settings = GpSettings(max_points=150)
    return SideslipGP(settings).fit(synthetic_dataset(1500, seed=3)).export().runtime()


def _drive(n: int, seed: int, gain: float) -> SideslipSamples:
    rng = np.random.default_rng(seed)
    t = 0.1 * np.arange(n)
    phi = 0.5 * np.sin(0.15 * t) + 0.1 * np.sin(0.7 * t)
    omega = np.gradient(phi, t)
    vx = 4.5 + 0.3 * np.sin(0.05 * t)
    alpha = gain * sideslip(phi, omega, vx) + rng.normal(0.0, 0.001, n)
    return SideslipSamples(z=np.column_stack([phi, omega, vx]), alpha=alpha, vy=None, t=t,
                           group=np.zeros(n, dtype=np.int64), groups=("d/0",),
                           label_source="truth", dataset_ids=("d",))


def test_adaptation_beats_frozen_on_a_new_site(runtime: SideslipRuntime) -> None:
    samples = _drive(1200, 0, 1.4)
    res = validate_prequential(runtime, samples)
    frozen = res.frozen.model.alpha.mean_deg
    adapted = res.adapted.model.alpha.mean_deg
    assert frozen is not None and adapted is not None
    assert adapted < 0.7 * frozen
    assert res.model.n > 0
    assert np.all(np.isfinite(res.std)) and np.all(res.std > 0)
    share = res.adapted.outside_domain_share  # the adapted model's domain, grown or not
    assert share is not None and share <= res.frozen.outside_domain_share


@pytest.mark.numerics
def test_rows_are_scored_before_their_labels(runtime: SideslipRuntime) -> None:
    a = _drive(400, 1, 1.4)
    b = SideslipSamples(z=a.z, alpha=a.alpha.copy(), vy=None, t=a.t, group=a.group,
                        groups=a.groups, label_source="truth", dataset_ids=a.dataset_ids)
    b.alpha[300:] += 0.05  # changing later labels cannot change earlier predictions
    pa = prequential_predictions(runtime, a)[0]
    pb = prequential_predictions(runtime, b)[0]
    np.testing.assert_array_equal(pa[:300], pb[:300])
    # the first rows (before any label is due) are the frozen model's filtered prediction
    # exact: before any label the adaptive model's mean is its base's, the same one-point call
    assert pa[0] == float(runtime.mean(a.z[0]))

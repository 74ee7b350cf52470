"""The lagged sideslip model: alpha' = (g(phi, omega, vx) - alpha) / T."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adt.errors import FitError, KernelDataError
from adt.gp_training import GpSettings, SideslipGP
from adt.gp_training.lag import follow_lag_by_group, lag_targets
from adt.sideslip import SideslipRuntime, follow_lag
from adt.simulator.recording import simulate_drive
from adt.tracks.files import load_track
from numerics import FN, U, assert_within, follow_lag_bound, gamma


@pytest.mark.numerics
def test_follow_lag_is_the_exact_first_order_response() -> None:
    dt = np.full(50, 0.1)
    t = np.cumsum(dt)
    alpha, gain = follow_lag(np.ones(50), dt, 0.3, start=-1.0)  # a step
    # the closed form's rounding, and the reference's: 2 e^(-t / 0.3) within FN and the
    # exponent's gamma_2 t / 0.3 (t a 50-term cumsum, gamma_50 t), then 2 roundings
    s = t / 0.3
    ref = 1.0 - 2.0 * np.exp(-s)
    assert_within(alpha, ref, follow_lag_bound(np.ones(50), dt, 0.3, -1.0)
                  + 2 * np.exp(-s) * (FN + (gamma(2) + gamma(50)) * s) + gamma(2) * 1.0, "step")
    # 1 - exp against -expm1: (FN + U / 3) e^(-1/3) + U, and FN of the gain
    k = 1.0 - math.exp(-0.1 / 0.3)
    assert_within(gain, k, (FN + U / 3) * math.exp(-1 / 3) + U + FN * k, "gain")
    # the closed form (short inputs) and the loop (long ones) agree to their two bounds
    rng = np.random.default_rng(0)
    g, d = rng.normal(size=300), rng.uniform(0.0, 0.2, 300)
    assert_within(follow_lag(g[:200], d[:200], 0.3, 0.1)[0], follow_lag(g, d, 0.3, 0.1)[0][:200],
                  follow_lag_bound(g[:200], d[:200], 0.3, 0.1)
                  + follow_lag_bound(g[:200], d[:200], 0.3, 0.1, closed_form=False),
                  "closed form against the loop")
    same, ones = follow_lag(np.arange(3.0), np.zeros(3), 0.0, start=5.0)
    # exact: no lag returns the target itself
    np.testing.assert_array_equal(same, np.arange(3.0))
    np.testing.assert_array_equal(ones, 1.0)
    with pytest.raises(ValueError):
        follow_lag(np.ones(3), np.array([0.1, -0.1, 0.1]), 0.3, 0.0)


def test_lag_targets_invert_the_filter_per_segment() -> None:
    t = np.concatenate([np.arange(200) * 0.01, 100.0 + np.arange(200) * 0.01])
    group = np.repeat([0, 1], 200)
    g = np.sin(3.0 * t)  # the static map along the drive
    alpha = follow_lag_by_group(g, t, group, 0.3)
    target = lag_targets(alpha, t, group, 0.3)
    inner = np.r_[5:195, 205:395]  # the end points use one-sided differences
    assert np.abs(target - g)[inner].max() < 0.02
    # the filter of the target gives the labels back, once its start (at the target's first
    # value, not the label's) has died away
    settled = np.r_[150:195, 350:395]
    np.testing.assert_allclose(follow_lag_by_group(target, t, group, 0.3)[settled],
                               alpha[settled], atol=0.02)


def _drive(track: str, seconds: float, seed: int) -> tuple[np.ndarray, ...]:
    tr = simulate_drive(load_track(track, seed=seed, length=seconds * 5.6 + 100.0),
                        seconds, seed=seed).trace
    k = slice(None, None, 10)  # 10 Hz, like the datasets
    return np.column_stack([tr.phi[k], tr.omega[k], tr.vx[k]]), tr.alpha[k], tr.t[k]


def test_the_lagged_model_predicts_the_truck_better() -> None:
    """On the dynamic truck alpha trails the static map: a lag model of 0.3 s, fitted on
    haul-road, predicts an unseen drive of the `test` road better than the static one."""
    z, a, t = _drive("haul-road", 200.0, 0)
    zt, at, tt = _drive("test", 100.0, 1)
    group = np.zeros(at.shape[0], dtype=np.int64)
    errors = {}
    for lag in (0.0, 0.3):
        gp = SideslipGP(GpSettings(max_points=600, sideslip_lag_s=lag)).fit_arrays(z, a, t)
        runtime = gp.export().runtime()
        assert runtime.lag_s == lag
        pred = follow_lag_by_group(runtime.mean(zt), tt, group, runtime.lag_s)
        errors[lag] = float(np.degrees(np.abs(pred - at)).mean())
    assert errors[0.3] < 0.8 * errors[0.0], errors


def test_a_lagged_fit_needs_times_and_the_runtime_checks_the_lag() -> None:
    z = np.column_stack([np.linspace(-0.5, 0.5, 50), np.zeros(50), np.full(50, 4.0)])
    with pytest.raises(FitError, match="times"):
        SideslipGP(GpSettings(sideslip_lag_s=0.3)).fit_arrays(z, -0.1 * z[:, 0])
    kd = SideslipGP(GpSettings(max_points=50, sideslip_lag_s=0.0)).fit_arrays(
        z, -0.1 * z[:, 0]).export()
    for bad in (-0.1, "0.3", float("nan"), True):
        with pytest.raises(KernelDataError, match="sideslip_lag_s"):
            SideslipRuntime(kd.arrays, {**kd.full_metadata(), "sideslip_lag_s": bad})

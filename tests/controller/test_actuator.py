"""The articulation rate the MPC starts from: the actuator model's prediction corrected by the
estimate (adt.controller.actuator), and the commands that acted over an interval."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adt.controller.actuator import ArticulationRateObserver
from adt.controller.delay import CommandBuffer
from adt.vehicle.params import KinematicParams

P = KinematicParams()
TS = 0.3


def test_applied_gives_the_commands_that_acted_over_an_interval() -> None:
    buf = CommandBuffer(0.0, np.array([2.0, 0.0]))
    buf.push(0.0, np.array([3.0, 0.1]))
    buf.push(0.3, np.array([3.0, -0.2]))
    # with a dead time of 0.5 s: the first command acts on [0.5, 0.8), the second from 0.8
    segs = buf.applied(0.3, 1.0, 0.5)
    assert np.allclose(segs, [(0.2, 2.0, 0.0), (0.3, 3.0, 0.1), (0.2, 3.0, -0.2)])
    assert sum(h for h, _, _ in segs) == pytest.approx(0.7)
    # segments() is the same over the dead time ahead
    assert buf.segments(0.3, 0.5) == buf.applied(0.3, 0.8, 0.5)


def test_the_prediction_is_the_actuator_lag_after_the_dead_time() -> None:
    obs = ArticulationRateObserver(P, dead_time=0.5, gain=0.2, max_gap=4 * TS)
    buf = CommandBuffer(0.0, np.zeros(2))
    assert obs.update(0.0, 0.0, buf) == 0.0  # the first call takes the measurement
    buf.push(0.0, np.array([3.0, 0.2]))  # a step of omega_d sent at t = 0
    for j in range(1, 6):
        t = j * TS
        pred = obs.predict(t, buf)
        exact = 0.0 if t <= 0.5 else P.k_omega * 0.2 * (1 - math.exp(-(t - 0.5) / P.T_omega))
        assert pred == pytest.approx(exact, abs=1e-12)
        obs.update(t, exact, buf)  # a measurement that agrees keeps the estimate on it


def test_the_estimate_is_the_prediction_moved_by_the_gain_toward_the_measurement() -> None:
    obs = ArticulationRateObserver(P, dead_time=0.5, gain=0.25, max_gap=4 * TS)
    buf = CommandBuffer(0.0, np.zeros(2))
    obs.update(0.0, 0.1, buf)  # omega = 0.1 rad/s, decaying toward k omega_d = 0
    pred = 0.1 * math.exp(-TS / P.T_omega)
    assert obs.update(TS, 0.5, buf) == pytest.approx(pred + 0.25 * (0.5 - pred))


def test_white_noise_on_the_estimate_shrinks_as_the_filter_says() -> None:
    """Driving a sine of omega_d through the true actuator, the estimate's white noise (rms
    1.4 deg/s, as the EKF's on haul-road) comes out as K / sqrt(1 - (1 - K)^2 a^2) of it,
    a = exp(-Ts / T_omega) (the actuator forgets an error by itself)."""
    rng = np.random.default_rng(0)
    k, sigma = 0.2, math.radians(1.4)
    obs = ArticulationRateObserver(P, dead_time=0.5, gain=k, max_gap=4 * TS)
    buf = CommandBuffer(0.0, np.zeros(2))
    omega, errs = 0.0, []
    for j in range(3000):
        t = j * TS
        est = obs.update(t, omega + sigma * rng.standard_normal(), buf)
        if j > 50:
            errs.append(est - omega)
        wd = 0.2 * math.sin(0.4 * t)
        buf.push(t, np.array([4.0, wd]))
        # the true actuator over the next sample: the commands acting on [t, t + Ts]
        for h, _, w in buf.applied(t, t + TS, 0.5):
            omega = P.k_omega * w + (omega - P.k_omega * w) * math.exp(-h / P.T_omega)
    rms = float(np.sqrt(np.mean(np.square(errs))))
    a = math.exp(-TS / P.T_omega)
    assert rms == pytest.approx(sigma * k / math.sqrt(1 - (1 - k) ** 2 * a**2), rel=0.1)
    assert abs(float(np.mean(errs))) < 0.1 * sigma  # no bias from the model


def test_a_gain_of_one_a_gap_or_a_non_finite_reading_returns_the_measurement() -> None:
    buf = CommandBuffer(0.0, np.zeros(2))
    plain = ArticulationRateObserver(P, dead_time=0.5, gain=1.0, max_gap=4 * TS)
    plain.update(0.0, 0.3, buf)
    assert plain.update(TS, -0.1, buf) == -0.1
    obs = ArticulationRateObserver(P, dead_time=0.5, gain=0.2, max_gap=4 * TS)
    obs.update(0.0, 0.3, buf)
    assert obs.update(5 * TS, -0.1, buf) == -0.1  # beyond max_gap: start afresh
    assert math.isnan(obs.update(6 * TS, math.nan, buf))
    assert obs.update(7 * TS, 0.05, buf) == 0.05  # a NaN forgot the estimate
    obs.reset()
    assert obs.update(8 * TS, 0.2, buf) == 0.2
    with pytest.raises(ValueError, match="gain"):
        ArticulationRateObserver(P, dead_time=0.5, gain=0.0, max_gap=1.0)

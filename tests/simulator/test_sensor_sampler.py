"""The online sensor sampler: the recordings' sensor models, sample by sample."""

from __future__ import annotations

import numpy as np

from adt.simulator import sensors as sn
from adt.simulator.sensors import SensorSampler, SensorSettings

STATE = np.array([10.0, -4.0, 0.6, 0.2, 0.05, 5.0])


def test_rates_and_names() -> None:
    s = SensorSampler(SensorSettings(), seed=1)
    counts: dict[str, int] = {}
    for k in range(100):  # one second of 10 ms steps, the first at t = 0
        for name in s.sample(k * 0.01, STATE, 0.1, 0.05):
            counts[name] = counts.get(name, 0) + 1
    assert counts == {"yaw_rate": 100, "articulation": 50, "wheel_speed": 50,
                      "gnss_position": 10, "gnss_velocity": 10, "heading": 10}


def test_samples_use_the_recording_models() -> None:
    """Same seed, same draws: the sampler's first step equals the models called in order."""
    st = SensorSettings()
    got = SensorSampler(st, seed=4).sample(0.0, STATE, 0.1, 0.05)
    rng = np.random.default_rng(4)
    one = STATE.reshape(6, 1)
    r = np.array([0.05])
    assert got["yaw_rate"] == sn.yaw_rate_sample(r, st, rng)
    assert got["articulation"] == sn.articulation_sample(one[3], st, rng)
    assert got["wheel_speed"] == sn.wheel_speed_sample(one[5], st, rng)
    np.testing.assert_array_equal(
        got["gnss_position"], np.concatenate(sn.gnss_position_sample(one[0], one[1], one[2],
                                                                     st, rng)))
    np.testing.assert_array_equal(
        got["gnss_velocity"], np.concatenate(sn.gnss_velocity_sample(one[2], one[5],
                                                                     np.array([0.1]), r, st,
                                                                     rng)))
    assert got["heading"] == sn.heading_sample(one[2], st, rng)


def test_noise_statistics_and_dropout() -> None:
    st = SensorSettings(dropout=0.3)
    s = SensorSampler(st, seed=2)
    yaw = [s.sample(k * 0.01, STATE, 0.1, 0.05).get("yaw_rate") for k in range(20000)]
    kept = np.array([float(v[0]) for v in yaw if v is not None])
    assert abs(kept.size / 20000 - 0.7) < 0.02
    assert abs(kept.mean() - (0.05 + st.yaw_rate_bias)) < 4 * st.yaw_rate_std / np.sqrt(kept.size)
    assert abs(kept.std() / st.yaw_rate_std - 1.0) < 0.05

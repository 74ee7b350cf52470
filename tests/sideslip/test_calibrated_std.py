"""The stored std calibration and domain: reading, checks, the calibrated std, old files."""

import numpy as np
import pytest

from adt.errors import KernelDataError
from adt.sideslip import SideslipRuntime
from adt.sideslip.kernel_format import decode, encode

HEADER = {"format": "adt.sideslip-kernel", "format_version": 1}
CAL = {"kind": "abs-mean-latent", "std0": 0.001, "per_abs_mean": 0.02, "per_latent_std": 0.2}
DOM = {"kind": "support-distance", "radius": 0.5, "units": "standardised"}


def _arrays() -> dict[str, np.ndarray]:
    sup = np.array([[0.0, 0.0, 4.0], [0.1, 0.02, 5.0]])
    return {"support": sup, "weights": np.array([0.02, 0.03]), "mean": np.array(0.0),
            "length_scales": np.full(3, 6.0), "signal_variance": np.array(1.0),
            "noise_variance": np.array(1e-3), "input_offset": np.array([0.0, 0.0, 4.5]),
            "input_scale": np.array([0.1, 0.05, 0.5]), "var_neg": np.eye(2) * 0.9,
            "var_pos": np.zeros((0, 2)), "box_min": np.array([-0.2, -0.1, 3.5]),
            "box_max": np.array([0.2, 0.1, 5.5])}


def test_without_calibration_the_std_is_the_raw_one() -> None:
    rt = SideslipRuntime(_arrays(), HEADER)
    z = np.array([[0.05, 0.01, 4.5], [0.0, 0.0, 4.0]])
    assert rt.std_calibration is None and rt.domain is None
    np.testing.assert_allclose(rt.predictive_std(z), np.sqrt(rt.variance(z) + 1e-3))


def test_calibrated_std_follows_the_map_and_grows_outside_the_domain() -> None:
    rt = SideslipRuntime(_arrays(), {**HEADER, "std_calibration": CAL, "domain": DOM})
    z = np.array([0.0, 0.0, 4.0])  # on a support point: distance 0
    want = 0.001 + 0.02 * abs(float(rt.mean(z))) + 0.2 * np.sqrt(float(rt.variance(z)))
    assert float(rt.support_distance(z)) == pytest.approx(0.0, abs=1e-7)
    assert float(rt.predictive_std(z)) == pytest.approx(want)
    assert not bool(rt.outside(z))
    # inside the box but 2 radii from the nearest support point: 4x the std, and outside
    far = np.array([0.0, 0.0, 4.0 + 2 * 0.5 * 0.5])
    d = float(rt.support_distance(far))
    assert d == pytest.approx(1.0)
    assert not bool(rt.clamp(far)[1]) and bool(rt.outside(far))
    base = (0.001 + 0.02 * abs(float(rt.mean(far)))
            + 0.2 * np.sqrt(float(rt.variance(far))))
    assert float(rt.predictive_std(far)) == pytest.approx(base * (d / 0.5) ** 2)
    np.testing.assert_allclose(rt.predictive_std(np.stack([z, far])),
                               [float(rt.predictive_std(z)), float(rt.predictive_std(far))])


def test_calibration_round_trips_through_the_format() -> None:
    files = encode(_arrays(), {"std_calibration": CAL, "domain": DOM})
    arrays, meta = decode(files["kernel.npz"], files["kernel.json"])
    rt = SideslipRuntime(arrays, meta)
    assert rt.domain is not None and rt.domain.radius == 0.5
    assert rt.std_calibration is not None and rt.std_calibration.per_abs_mean == 0.02


@pytest.mark.parametrize("meta", [
    {"std_calibration": {**CAL, "std0": 0.0}},
    {"std_calibration": {**CAL, "per_abs_mean": -1.0}},
    {"std_calibration": {**CAL, "kind": "other"}},
    {"std_calibration": [1, 2]},
    {"domain": {**DOM, "radius": float("nan")}},
    {"domain": {**DOM, "radius": True}},
    {"domain": {**DOM, "radius": 10**400}},  # a 400-digit JSON integer: no OverflowError
    {"std_calibration": {**CAL, "std0": -10**400}},
    {"variance_scale": 10**400},
    {"variance_scale": float("nan")},
    {"variance_scale": 0},
])
def test_bad_calibration_is_refused(meta: dict) -> None:
    with pytest.raises(KernelDataError):
        SideslipRuntime(_arrays(), {**HEADER, **meta})
    with pytest.raises(KernelDataError):
        encode(_arrays(), meta)

"""The cautious gray-box prediction: the fit of the measured model error, its share in the
prediction, and the switch in the settings."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from adt.controller.cautious import CautiousGrayBoxPrediction
from adt.controller.models import GrayBoxPrediction
from adt.controller.mpc import make_model
from adt.controller.settings import MpcSettings
from adt.evaluation.comparison import evaluate
from adt.tracks.track import Track
from numerics import FN, U, assert_within, gamma


def _drive(model: CautiousGrayBoxPrediction, sideslip: object, slope: float,
           steps: int = 300) -> None:
    """Measure a truck whose alpha is g + slope phi [rad] along a weave of phi."""
    for k in range(steps):
        x = np.array([0.0, 0.0, 0.0, 0.3 * np.sin(0.1 * k), 0.02 * np.cos(0.1 * k), 4.0])
        g = float(sideslip.mean_and_gradient(x[None, 3:6])[0][0])  # type: ignore[attr-defined]
        model.measure(x, g + slope * x[3])


def _gain_bound(residual: float, phi_max: float = 0.3, trust: float = 0.5) -> float:
    """|gain| when every residual alpha - lagged g is at most ``residual`` [rad]: the fit's
    averages weigh their samples by <= 1 in all, so |sxy| <= phi_max residual (+ gamma_4 of
    it), and the gain is trust sxy / (sxx + phi_eps^2) with sxx >= 0 (phi_eps = 0.05)."""
    return trust * phi_max * residual * (1 + gamma(4)) / 0.05**2


_G_MAX = 0.01 * 0.3 * 4.0**2 + 0.02 * 0.02 * 4.0  # the analytic g's largest |value| on _drive


def _points(n: int = 8) -> tuple[np.ndarray, np.ndarray]:
    x = np.zeros((n, 6))
    x[:, 3] = np.linspace(-0.3, 0.4, n)
    x[:, 4] = 0.01
    x[:, 5] = 4.0
    return x, 0.6 + 0.3 * np.arange(n)


@pytest.mark.numerics
def test_fit_finds_the_trusted_share_of_a_gain_error(analytic_sideslip: object) -> None:
    m = CautiousGrayBoxPrediction(analytic_sideslip, Ts=0.3, trust=0.5)  # type: ignore[arg-type]
    _drive(m, analytic_sideslip, -0.08)
    # <phi^2> = 0.045 against phi_eps^2 = 0.0025: 95 % of the half of -0.08
    assert m.gain == pytest.approx(-0.04 * 0.045 / 0.0475, rel=0.05)
    full = CautiousGrayBoxPrediction(analytic_sideslip, Ts=0.3, trust=1.0)  # type: ignore[arg-type]
    _drive(full, analytic_sideslip, -0.08)
    # exact: the same fit, times trust 1 and 1/2 (a power of two)
    assert full.gain == 2 * m.gain


@pytest.mark.numerics
def test_right_model_gets_no_correction_and_predicts_as_the_plain_one(
    analytic_sideslip: object
) -> None:
    m = CautiousGrayBoxPrediction(analytic_sideslip, Ts=0.3)  # type: ignore[arg-type]
    _drive(m, analytic_sideslip, 0.0)
    # no lag: a_model = a + (g - a) is g to 2 roundings, so each residual <= gamma_2 2 |g|
    bound = _gain_bound(gamma(2) * 2 * _G_MAX)
    assert_within(m.gain, 0.0, bound, "gain")
    x, tau = _points()
    plain = GrayBoxPrediction(analytic_sideslip).sideslip(x, tau)  # type: ignore[arg-type]
    ss = m.sideslip(x, tau)
    # g + gain phi against the same g: |gain phi| plus the sum's rounding
    assert_within(ss.alpha, plain.alpha,
                  bound * np.abs(x[:, 3]) + U * np.abs(plain.alpha), "alpha")


@pytest.mark.numerics
def test_prediction_adds_gain_times_phi_and_its_gradient(analytic_sideslip: object) -> None:
    m = CautiousGrayBoxPrediction(analytic_sideslip, Ts=0.3)  # type: ignore[arg-type]
    _drive(m, analytic_sideslip, 0.1)
    assert m.gain > 0.03
    x, tau = _points()
    plain = GrayBoxPrediction(analytic_sideslip).sideslip(x, tau)  # type: ignore[arg-type]
    ss = m.sideslip(x, tau)
    assert plain.grad is not None and ss.grad is not None
    # (g + p) - g against p = gain phi, g the same in both: the sum's and the difference's
    # rounding, <= gamma_2 (|g| + 2 |p|); likewise for the gradient's phi column
    p = m.gain * x[:, 3]
    assert_within(ss.alpha - plain.alpha, p, gamma(2) * (np.abs(plain.alpha) + 2 * np.abs(p)),
                  "alpha")
    assert_within(ss.grad[:, 0] - plain.grad[:, 0], m.gain,
                  gamma(2) * (np.abs(plain.grad[:, 0]) + 2 * abs(m.gain)), "gradient")
    np.testing.assert_array_equal(ss.grad[:, 1:], plain.grad[:, 1:])  # exact: a copy


def test_gain_is_bounded_and_a_nan_alpha_keeps_the_fit(analytic_sideslip: object) -> None:
    m = CautiousGrayBoxPrediction(analytic_sideslip, Ts=0.3, trust=1.0,  # type: ignore[arg-type]
                                  gain_max=0.05)
    _drive(m, analytic_sideslip, -0.5)
    assert m.gain == -0.05
    m.measure(np.array([0.0, 0.0, 0.0, 0.2, 0.0, 4.0]), float("nan"))
    assert m.gain == -0.05
    with pytest.raises(ValueError, match="trust"):
        CautiousGrayBoxPrediction(analytic_sideslip, Ts=0.3, trust=1.5)  # type: ignore[arg-type]


@pytest.mark.numerics
def test_lagged_model_fits_against_its_lagged_alpha(analytic_sideslip: object) -> None:
    """A lagged model's own alpha lags g: a right lagged model gets no correction."""
    m = CautiousGrayBoxPrediction(analytic_sideslip, Ts=0.3, lag_s=0.3)  # type: ignore[arg-type]
    a = None
    k = 1.0 - np.exp(-1.0)
    for j in range(300):
        x = np.array([0.0, 0.0, 0.0, 0.3 * np.sin(0.1 * j), 0.0, 4.0])
        g = float(analytic_sideslip.mean_and_gradient(x[None, 3:6])[0][0])  # type: ignore[attr-defined]
        a = g if a is None else a + k * (g - a)
        m.measure(x, a)
    # the test's k (1 - exp) and the model's (-expm1) differ by dk <= 2 FN + 2 U; the two
    # lags a += k (g - a) then by <= (dk 2 |g| + gamma_3 2 |g|) / k (the lag's steady gain)
    residual = ((2 * FN + 2 * U) * 2 * _G_MAX + gamma(3) * 2 * _G_MAX) / k
    assert_within(m.gain, 0.0, _gain_bound(residual), "gain")


def test_settings_switch_the_graybox_to_cautious(analytic_sideslip: object) -> None:
    on = make_model("graybox", MpcSettings(cautious=True, cautious_trust=0.25),
                    analytic_sideslip)  # type: ignore[arg-type]
    assert isinstance(on, CautiousGrayBoxPrediction) and on.trust == 0.25
    off = make_model("graybox", MpcSettings(), analytic_sideslip)  # type: ignore[arg-type]
    assert type(off) is GrayBoxPrediction
    with pytest.raises(ValidationError):
        MpcSettings(cautious_trust=1.5)


def test_cautious_closed_loop_completes_and_differs_from_plain(
    s_track: Track, analytic_sideslip: object
) -> None:
    """The truck's ground is not the analytic model's: the cautious MPC corrects it."""
    plain = evaluate(s_track, ["graybox"], sideslip_model=analytic_sideslip)  # type: ignore[arg-type]
    cautious = evaluate(s_track, ["graybox"], sideslip_model=analytic_sideslip,  # type: ignore[arg-type]
                        settings=MpcSettings(cautious=True))
    m, p = cautious.metrics["graybox"], plain.metrics["graybox"]
    assert m.completed and not m.diverged and m.lat_err_max_m < 1.0
    assert cautious.settings.cautious
    assert not np.allclose(cautious.logs["graybox"].u, plain.logs["graybox"].u)
    assert m.lat_err_max_m < 1.5 * p.lat_err_max_m


def test_a_new_run_starts_the_fit_afresh(analytic_sideslip: object) -> None:
    """LtvMpc.reset (a new run) resets its prediction model: no correction carried over."""
    from adt.controller.mpc import LtvMpc
    from adt.vehicle.params import VehicleParams

    st = MpcSettings(cautious=True)
    model = make_model("graybox", st, analytic_sideslip)  # type: ignore[arg-type]
    assert isinstance(model, CautiousGrayBoxPrediction)
    _drive(model, analytic_sideslip, -0.08)
    assert model.gain < -0.01
    mpc = LtvMpc(VehicleParams().kinematic(), model, st)
    mpc.reset(0.0, np.zeros(2))
    assert model.gain == 0.0 and model._a_model is None and model._sxx == 0.0
    _drive(model, analytic_sideslip, -0.08)  # and it learns the same again
    fresh = make_model("graybox", st, analytic_sideslip)  # type: ignore[arg-type]
    _drive(fresh, analytic_sideslip, -0.08)  # type: ignore[arg-type]
    assert model.gain == fresh.gain  # type: ignore[attr-defined]

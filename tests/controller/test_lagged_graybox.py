"""The gray-box prediction with a lagged sideslip model (alpha' = (g - alpha) / T)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adt.controller.models import GrayBoxPrediction
from adt.evaluation.comparison import evaluate
from adt.sideslip import follow_lag
from adt.tracks.track import Track
from numerics import FN, U, assert_within, follow_lag_bound, gamma

pytestmark = pytest.mark.numerics
LAG = 0.3


def _lag_bound(g: np.ndarray, tau: np.ndarray, start: float) -> np.ndarray:
    """follow_lag's rounding bound at the points ``tau`` (numerics.follow_lag_bound)."""
    return follow_lag_bound(g, np.diff(tau, prepend=0.0), LAG, start)


def _analytic_bound(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The analytic sideslip's rounding bound on (alpha (n,), gradient (n, 3)): each element
    <= 6 roundings and one sin or cos (2) over its terms c1 |v|^2 + c2 |omega v| (and the
    gradient's: c1 v^2, c2 v, 2 c1 |v| + c2 |omega|)."""
    om, v = np.abs(x[:, 4]), np.abs(x[:, 5])
    c1, c2 = 0.01, 0.02
    a = gamma(8) * (c1 * v**2 + c2 * om * v)
    g = gamma(8) * np.column_stack([c1 * v**2, c2 * v, 2 * c1 * v + c2 * om])
    return a, g


def _points(n: int) -> np.ndarray:
    x = np.zeros((n, 6))
    x[:, 3] = np.linspace(0.1, 0.5, n)  # phi
    x[:, 4] = 0.05
    x[:, 5] = 4.5
    return x


def test_lagged_alpha_starts_at_the_measurement_and_follows_g(analytic_sideslip: object
                                                               ) -> None:
    x = _points(4)
    tau = np.array([0.0, 0.1, 0.2, 8.0])
    static = GrayBoxPrediction(analytic_sideslip)  # type: ignore[arg-type]
    assert static.lag_s == 0.0 and not static.depends_on_tau
    g = static.sideslip(x, tau)
    lagged = GrayBoxPrediction(analytic_sideslip, lag_s=0.3)  # type: ignore[arg-type]
    assert lagged.depends_on_tau
    lagged.measure(x[0], 0.02)
    ss = lagged.sideslip(x, tau)
    assert ss.grad is not None and g.grad is not None
    assert ss.alpha[0] == 0.02 and np.all(ss.grad[0] == 0.0)  # no time has passed yet
    k = 1.0 - math.exp(-0.1 / 0.3)
    # k (1 - exp) errs by dk <= (FN + U / 3) e^(-1/3) + U, follow_lag's gain (-expm1) by
    # FN gain + U / 3; then each path's own rounding (_lag_bound, 3 roundings here)
    dk = (FN + U / 3) * math.exp(-1 / 3) + U + FN * k + U / 3
    want = 0.02 + k * (g.alpha[1] - 0.02)
    assert_within(ss.alpha[1], want, dk * abs(g.alpha[1] - 0.02) + gamma(3) * (0.02 + abs(want))
                  + _lag_bound(g.alpha, tau, 0.02)[1], "alpha")
    assert_within(ss.grad[1], k * g.grad[1], (dk + gamma(2)) * np.abs(g.grad[1]), "gradient")
    # long after: the static map, within e^(-7.8 / 0.3) of the distance it had to go
    assert_within(ss.alpha[3], g.alpha[3], math.exp(-7.8 / LAG) * abs(ss.alpha[2] - g.alpha[3])
                  + _lag_bound(g.alpha, tau, 0.02)[3] + gamma(2) * abs(g.alpha[3]), "long after")
    # exact: the static model ignores the measurement, the same call gives the same numbers
    static.measure(x[0], 0.02)
    np.testing.assert_array_equal(static.sideslip(x, tau).alpha, g.alpha)


def test_no_points_and_no_dead_time_are_fine(analytic_sideslip: object) -> None:
    lagged = GrayBoxPrediction(analytic_sideslip, lag_s=0.3)  # type: ignore[arg-type]
    lagged.measure(_points(1)[0], 0.01)
    empty = lagged.sideslip(np.zeros((0, 6)), np.zeros(0))
    assert empty.alpha.shape == (0,) and empty.out_of_domain == 0
    # a NaN first point does not make the others look like repeats of it
    x = _points(3)
    x[0, 3] = np.nan
    tau = np.array([0.0, 0.3, 0.6])
    ss = lagged.sideslip(x, tau)
    static = GrayBoxPrediction(analytic_sideslip).sideslip(x, tau)  # type: ignore[arg-type]
    assert ss.grad is not None and static.grad is not None
    gain = follow_lag(np.zeros(3), np.diff(tau, prepend=0.0), 0.3, 0.0)[1]
    # exact: the same gradient (g queried once for all points, as the static model does)
    # times the same gain (follow_lag's, from the same steps)
    np.testing.assert_array_equal(ss.grad[1:], static.grad[1:] * gain[1:, None])


def test_the_lag_comes_from_the_model(analytic_sideslip: object, s_track: Track) -> None:
    analytic_sideslip.lag_s = 0.3  # type: ignore[attr-defined]
    assert GrayBoxPrediction(analytic_sideslip).lag_s == 0.3  # type: ignore[arg-type]
    result = evaluate(s_track, ["graybox"], sideslip_model=analytic_sideslip)  # type: ignore[arg-type]
    m = result.metrics["graybox"]
    assert m.completed and m.lat_err_max_m < 1.5 and m.fallback_steps == 0


def test_repeated_dead_time_points_give_the_same_as_one_query_each(analytic_sideslip: object
                                                                   ) -> None:
    x = np.vstack([np.repeat(_points(1), 4, axis=0), _points(5)])
    x[:4, 3] = 0.9  # the measured state, outside the box (counted once per point)
    tau = np.array([0.0, 0.1, 0.2, 0.3, 0.5, 0.8, 1.1, 1.4, 1.7])
    lagged = GrayBoxPrediction(analytic_sideslip, lag_s=0.3)  # type: ignore[arg-type]
    lagged.measure(x[0], -0.01)
    ss = lagged.sideslip(x, tau)
    static = GrayBoxPrediction(analytic_sideslip).sideslip(x, tau)  # type: ignore[arg-type]
    assert static.grad is not None and ss.grad is not None
    want, gain = follow_lag(static.alpha, np.diff(tau, prepend=0.0), 0.3, -0.01)
    # g is queried on fewer rows here than by the static model: the two g differ by the
    # analytic model's rounding (2 x _analytic_bound), which the lag carries on with gains
    # <= 1; then each path's own lag rounding
    ba, bg = _analytic_bound(x)
    assert_within(ss.alpha, want, 2 * ba.max() + 2 * _lag_bound(static.alpha, tau, -0.01),
                  "alpha")
    assert_within(ss.grad, static.grad * gain[:, None],
                  2 * bg * gain[:, None] + gamma(1) * np.abs(static.grad), "gradient")
    assert ss.out_of_domain == static.out_of_domain == 4

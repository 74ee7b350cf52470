"""The EKF and the RTS smoother: a hand-checked linear case, Jacobians, all backends."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter

from adt.estimation.filter import EkfTrace, Measurements, run_ekf
from adt.estimation.models import (
    gnss_position_model,
    gnss_velocity_model,
    process_jacobian,
    process_rhs,
    transition,
)
from adt.estimation.settings import EkfSettings
from adt.estimation.smoother import rts_backward, rts_smooth
from adt.geodetic import to_local_en
from adt.simulator.recording import Recording
from adt.vehicle.params import KinematicParams
from numerics import U, assert_within, gamma, rts_bound

pytestmark = pytest.mark.numerics
P = KinematicParams()
F_CV = np.array([[1.0, 1.0], [0.0, 1.0]])  # constant velocity, dt = 1 s
H_CV = np.array([[1.0, 0.0]])


def _cv_ekf() -> ExtendedKalmanFilter:
    ekf = ExtendedKalmanFilter(dim_x=2, dim_z=1)
    ekf.x = np.array([[0.0], [1.0]])
    ekf.P = np.eye(2)
    ekf.F = F_CV
    ekf.Q = np.zeros((2, 2))
    return ekf


def test_filterpy_matches_a_hand_checked_step() -> None:
    """x0 = (0, 1), P0 = I, no process noise, R = 1, z = 1.5 after one step:
    prior (1, 1), [[2, 1], [1, 1]]; S = 3, K = (2/3, 1/3);
    posterior (4/3, 7/6), [[2/3, 1/3], [1/3, 2/3]]."""
    ekf = _cv_ekf()
    ekf.predict()
    np.testing.assert_allclose(ekf.x_prior[:, 0], [1.0, 1.0])
    np.testing.assert_allclose(ekf.P_prior, [[2.0, 1.0], [1.0, 1.0]])
    ekf.update(np.array([[1.5]]), lambda x: H_CV, lambda x: H_CV @ x, R=np.array([[1.0]]))
    assert ekf.x.shape == (2, 1)
    np.testing.assert_allclose(ekf.x[:, 0], [4 / 3, 7 / 6])
    np.testing.assert_allclose(ekf.P, [[2 / 3, 1 / 3], [1 / 3, 2 / 3]])


def test_one_dimensional_z_is_the_shape_pitfall() -> None:
    """A 1-D z of two values broadcasts the state to a matrix: always pass columns."""
    ekf = ExtendedKalmanFilter(dim_x=2, dim_z=2)
    ekf.x = np.zeros((2, 1))
    H = np.eye(2)
    ekf.update(np.array([1.0, 2.0]), lambda x: H, lambda x: H @ x, R=np.eye(2))
    assert ekf.x.shape == (2, 2)  # silently wrong
    ekf.x = np.zeros((2, 1))
    ekf.update(np.array([[1.0], [2.0]]), lambda x: H, lambda x: H @ x, R=np.eye(2))
    assert ekf.x.shape == (2, 1)


def test_rts_matches_filterpy_linear_smoother() -> None:
    rng = np.random.default_rng(0)
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.x = np.array([[0.0], [1.0]])
    kf.P = np.eye(2)
    kf.F = F_CV
    kf.H = H_CV
    kf.R = np.array([[0.5]])
    kf.Q = np.array([[0.01, 0.0], [0.0, 0.02]])
    zs = np.arange(1, 31) + rng.normal(0, 0.7, 30)
    x_prior, p_prior, x_post, p_post = [], [], [], []
    for z in zs:
        kf.predict()
        x_prior.append(kf.x[:, 0].copy())
        p_prior.append(kf.P.copy())
        kf.update(np.array([[z]]))
        x_post.append(kf.x[:, 0].copy())
        p_post.append(kf.P.copy())
    xs, sd = rts_backward(np.array(x_prior), np.array(p_prior), np.array(x_post),
                          np.array(p_post), lambda lo, hi: np.broadcast_to(F_CV, (hi - lo, 2, 2)))
    ref_x, ref_p, _, _ = kf.rts_smoother(np.array(x_post)[:, :, None], np.array(p_post),
                                         Fs=[F_CV] * 30, Qs=[kf.Q] * 30)
    # two implementations of one recursion: numerics.rts_bound
    bx, bsd = rts_bound(np.array(x_prior), np.array(p_prior), np.array(x_post),
                        np.array(p_post), np.broadcast_to(F_CV, (29, 2, 2)))
    assert_within(xs, ref_x[:, :, 0], bx, "smoothed means")
    assert_within(sd, np.sqrt(np.diagonal(ref_p, axis1=1, axis2=2)), bsd, "smoothed sd")


def _fd(fun, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:  # type: ignore[no-untyped-def]
    cols = []
    for i in range(x.size):
        d = np.zeros_like(x)
        d[i] = eps
        cols.append((fun(x + d) - fun(x - d)) / (2 * eps))
    return np.stack(cols, axis=-1)


STATES = [np.array([3.0, -2.0, 0.7, 0.3, 0.1, 4.5, 0.05]),
          np.array([0.0, 1.0, -2.5, -0.6, -0.2, 2.0, -0.1])]


@pytest.mark.parametrize("x", STATES)
def test_jacobians_match_finite_differences(x: np.ndarray) -> None:
    np.testing.assert_allclose(process_jacobian(P, x), _fd(lambda s: process_rhs(P, s), x),
                               atol=1e-7)
    lever = (-0.8, 0.4)
    np.testing.assert_allclose(gnss_position_model(x, lever)[1],
                               _fd(lambda s: gnss_position_model(s, lever)[0], x), atol=1e-7)
    np.testing.assert_allclose(gnss_velocity_model(x, lever, 0.2)[1],
                               _fd(lambda s: gnss_velocity_model(s, lever, 0.2)[0], x),
                               atol=1e-6)
    np.testing.assert_allclose(transition(P, x, 0.01), np.eye(7) + 0.01 * process_jacobian(P, x))


def measurements(rec: Recording, seconds: float) -> Measurements:
    s = {st.topic: st for st in rec.streams}

    def cut(topic: str, *fields: str) -> tuple[np.ndarray, np.ndarray]:
        st = s[topic]
        k = st.t <= seconds
        v = np.column_stack([st.fields[f][k] for f in fields])
        return st.t[k], v[:, 0] if len(fields) == 1 else v

    t_fix, ll = cut("/gnss/fix", "latitude", "longitude")
    e, n = to_local_en(ll[:, 0], ll[:, 1], rec.origin)
    return Measurements(
        t0=0.0, yaw_rate=cut("/imu/yaw_rate", "yaw_rate"),
        articulation=cut("/articulation", "angle"), wheel_speed=cut("/wheel_speed", "speed"),
        heading=cut("/gnss/heading", "heading"), gnss_position=(t_fix, np.column_stack([e, n])),
        gnss_velocity=cut("/gnss/velocity", "v_east", "v_north"), lever_arm=rec.lever_arm,
    )


def _run_bounds(tr: EkfTrace, ref: EkfTrace) -> tuple[float, np.ndarray, np.ndarray]:
    """How far two backends' runs over the same events may differ: (x, P (7, 7), sd (7,))
    bounds. Each event (a predict or an update) is <= 40 roundings deep over terms no larger
    than the run's largest |x| (or, for P_ij, sqrt(P_ii P_jj) of the priors), and the filter
    is stable: a difference made at one step is not amplified by the later ones (its error
    dynamics (I - K H) F contract). So n events leave <= n 2 gamma_40 scale; the smoother
    (gain |C| <= 1 there) adds as much again."""
    n = tr.t.shape[0] + sum(tr.updates.values())
    assert ref.P_prior is not None
    diag = np.diagonal(ref.P_prior, axis1=1, axis2=2).max(0)
    bx = n * 2 * gamma(40) * float(np.abs(ref.x_post).max())
    bp = n * 2 * gamma(40) * np.sqrt(np.outer(diag, diag))
    sd = np.sqrt(np.diagonal(ref.P_post, axis1=1, axis2=2).min(0))
    dv = 2 * np.diag(bp)
    return bx, bp, np.minimum(np.sqrt(dv), dv / (2 * sd)) + U * sd


def test_fast_backend_equals_filterpy(test_recording: Recording) -> None:
    m = measurements(test_recording, 8.0)
    fast = run_ekf(P, m, EkfSettings(backend="fast"))
    ref = run_ekf(P, m, EkfSettings(backend="filterpy"))
    np.testing.assert_array_equal(fast.t, ref.t)  # exact: the same event times
    bx, bp, _ = _run_bounds(fast, ref)
    assert_within(fast.x_prior, ref.x_prior, bx, "x_prior")
    assert_within(fast.x_post, ref.x_post, bx, "x_post")
    assert_within(fast.P_post, ref.P_post, bp, "P_post")
    assert fast.updates == ref.updates
    assert fast.outliers == ref.outliers


@pytest.mark.parametrize("rec", ["test_recording", "haul_recording"])
def test_fast_backend_equals_the_numpy_reference(rec: str, request: pytest.FixtureRequest) -> None:
    """The compiled loop and the online filter's python update over the same events."""
    m = measurements(request.getfixturevalue(rec), 8.0)
    fast = run_ekf(P, m, EkfSettings(backend="fast"))
    ref = run_ekf(P, m, EkfSettings(backend="numpy"))
    np.testing.assert_array_equal(fast.t, ref.t)  # exact: the same event times
    bx, bp, bsd = _run_bounds(fast, ref)
    assert_within(fast.x_prior, ref.x_prior, bx, "x_prior")
    assert_within(fast.x_post, ref.x_post, bx, "x_post")
    assert_within(fast.P_post, ref.P_post, bp, "P_post")
    np.testing.assert_array_equal(fast.q, ref.q)  # exact: the same settings' noise densities
    assert fast.updates == ref.updates
    assert fast.outliers == ref.outliers
    xs_f, sd_f = rts_smooth(P, fast)
    xs_r, sd_r = rts_smooth(P, ref)
    assert_within(xs_f, xs_r, 2 * bx, "smoothed x")
    assert_within(sd_f, sd_r, 2 * bsd, "smoothed sd")


@pytest.mark.parametrize("backend", ["fast", "numpy"])
def test_gating_counts_an_outlier_and_smoother_ignores_it(
    haul_recording: Recording, backend: str
) -> None:
    m = measurements(haul_recording, 10.0)
    t, phi = m.articulation
    bad = phi.copy()
    bad[200] += 0.2  # an 11 deg spike
    spiked = Measurements(**{**m.__dict__, "articulation": (t, bad)})
    tr = run_ekf(P, spiked, EkfSettings(backend=backend))  # type: ignore[arg-type]
    assert tr.outliers["articulation"] == 1
    xs, _ = rts_smooth(P, tr)
    k = int(np.searchsorted(tr.t, t[200]))
    assert abs(xs[k, 3] - phi[200]) < np.radians(0.5)


def test_smoother_same_for_both_backends(test_recording: Recording) -> None:
    """The fast trace recomputes its prior covariances in the compiled RTS pass; the
    filterpy trace stores them and goes through the generic smoother."""
    m = measurements(test_recording, 8.0)
    fast = run_ekf(P, m, EkfSettings(backend="fast"))
    ref = run_ekf(P, m, EkfSettings(backend="filterpy"))
    assert fast.P_prior is None and ref.P_prior is not None
    xs_f, sd_f = rts_smooth(P, fast)
    xs_r, sd_r = rts_smooth(P, ref)
    bx, _, bsd = _run_bounds(fast, ref)  # the runs' difference, then the smoothers'
    assert_within(xs_f, xs_r, 2 * bx, "smoothed x")
    assert_within(sd_f, sd_r, 2 * bsd, "smoothed sd")

"""The fast path of the MPC step agrees with the numpy reference it replaces.

Compiled eq. (2) and its Jacobians (adt.vehicle.kinematic_kernels, the twin of
adt.vehicle.kinematic), compiled linearisation + discretisation + dead-time prediction
(adt.controller.kernels), the QP's structural pattern of Ad/Bd, the once-only sideslip query
of the dead-time steps and the closed loop's batched heading lookup: each gives the
reference's numbers to rounding.
"""

from __future__ import annotations

import numpy as np
import pytest

from adt.controller.closed_loop import run_closed_loop
from adt.controller.delay import predict_over_delay
from adt.controller.discretise import zoh_affine
from adt.controller.kernels import linearise_discretise
from adt.controller.metrics import compute_metrics
from adt.controller.models import GrayBoxPrediction, Sideslip, linearise
from adt.controller.mpc import LtvMpc, make_model
from adt.controller.qp import AD_PATTERN, BD_PATTERN, TrackingQp
from adt.controller.settings import ClosedLoopSettings, MpcSettings
from adt.vehicle.kinematic import slip_jacobians, slip_rhs
from adt.vehicle.kinematic_kernels import slip_linearise_batch, slip_rhs_batch
from adt.vehicle.params import KinematicParams, VehicleParams
from adt.vehicle.tracks import Track
from adt.vehicle.truck import DynamicTruck

P = KinematicParams()
VP = VehicleParams()


def _points(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    r = np.random.default_rng(seed)
    x = np.column_stack([r.normal(0, 80, n), r.normal(0, 80, n), r.normal(0, 4, n),
                         r.normal(0, 0.4, n), r.normal(0, 0.15, n), r.uniform(0, 8, n)])
    u = np.column_stack([r.uniform(0, 8, n), r.normal(0, 0.2, n)])
    return x, u


def _reference(ss: Sideslip, x: np.ndarray, u: np.ndarray, dt: float,
               origin: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f, A, B = linearise(P, ss, x, u)
    c = f - np.einsum("nij,nj->ni", A, x) - np.einsum("nij,nj->ni", B, u)
    Ad, Bd, cd = zoh_affine(A, B, c, dt)
    shift = np.zeros(6)
    shift[:2] = origin
    return Ad, Bd, cd - shift + np.einsum("nij,j->ni", Ad, shift)


def _sideslip(case: str, n: int) -> Sideslip:
    r = np.random.default_rng(1)
    a = r.normal(0, 0.08, n)
    if case in ("gradient", "one-point"):
        return Sideslip(a, a, r.normal(0, 0.2, (n, 3)), True)
    if case == "parameter":
        return Sideslip(a, a, None, True)
    return Sideslip(a, r.normal(0, 0.08, n), None, False)  # yaw-differs


CASES = ["gradient", "parameter", "yaw-differs", "one-point"]


@pytest.mark.parametrize("case", CASES)
def test_compiled_eq2_matches_the_numpy_reference(case: str) -> None:
    """The compiled twin of eq. (2): rhs and both Jacobians against slip_rhs/slip_jacobians."""
    n = 1 if case == "one-point" else 50
    x, u = _points(n, seed=2)
    ss = _sideslip(case, n)
    a_yaw = None if ss.yaw_same else ss.alpha_yaw
    f_ref = slip_rhs(P, x, u, ss.alpha, a_yaw)
    A_ref, B_ref = slip_jacobians(P, x, ss.alpha, ss.grad, a_yaw)
    pars = (P.l1, P.l2, P.k_omega, P.T_omega, P.k_v, P.T_v)
    yaw = ss.alpha if ss.yaw_same else ss.alpha_yaw
    np.testing.assert_allclose(slip_rhs_batch(x, u, ss.alpha, yaw, *pars), f_ref,
                               rtol=1e-14, atol=1e-14)
    grad = ss.grad if ss.grad is not None else np.zeros((1, 3))
    f, A, B = slip_linearise_batch(x, u, ss.alpha, ss.alpha_yaw, grad, ss.grad is not None,
                                   ss.yaw_same, *pars)
    np.testing.assert_allclose(f, f_ref, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(A, A_ref, rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(B, B_ref)


@pytest.mark.parametrize("case", CASES)
def test_compiled_linearise_discretise_matches_numpy(case: str) -> None:
    n = 1 if case == "one-point" else 20
    x, u = _points(n)
    ss = _sideslip(case, n)
    origin = x[0, :2].copy()
    ref = _reference(ss, x, u, 0.3, origin)
    grad = ss.grad if ss.grad is not None else np.zeros((1, 3))
    got = linearise_discretise(x, u, ss.alpha, ss.alpha_yaw, grad, ss.grad is not None,
                               ss.yaw_same, P.l1, P.l2, P.k_omega, P.T_omega, P.k_v, P.T_v,
                               0.3, float(origin[0]), float(origin[1]))
    for want, have in zip(ref, got, strict=True):
        np.testing.assert_allclose(have, want, rtol=1e-13, atol=1e-12)


def test_compiled_delay_prediction_matches_numpy() -> None:
    x, _ = _points(1, seed=3)
    steps = [(0.25, 4.0, 0.05, 0.0), (0.25, 4.3, -0.02, 0.25), (0.1, 4.1, 0.1, 0.5)]
    r = np.random.default_rng(4)
    a, ay = r.normal(0, 0.05, 3), r.normal(0, 0.05, 3)
    want = predict_over_delay(P, x[0], steps, a, ay, compiled=False)
    got = predict_over_delay(P, x[0], steps, a, ay)
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-12)
    assert not np.array_equal(got, x[0])
    np.testing.assert_array_equal(predict_over_delay(P, x[0], [], a[:0], ay[:0]), x[0])


def test_ad_bd_pattern_holds_every_nonzero() -> None:
    x, u = _points(50, seed=5)
    r = np.random.default_rng(6)
    a = r.normal(0, 0.1, 50)
    for ss in (Sideslip(a, a, r.normal(0, 0.5, (50, 3)), True),
               Sideslip(a, np.zeros(50), None, False)):
        A, _ = slip_jacobians(P, x, ss.alpha, ss.grad)
        Ad, Bd, _ = _reference(ss, x, u, 0.3, np.zeros(2))
        assert not np.any(Ad[:, ~AD_PATTERN]) and not np.any(Bd[:, ~BD_PATTERN])
        assert np.all(np.any(Ad != 0, axis=0)[AD_PATTERN])
        assert not np.any(A[:, ~AD_PATTERN])


def test_structural_pattern_gives_the_dense_qps_solution() -> None:
    st = MpcSettings()
    x, u = _points(st.N, seed=7)
    x[:, :3] = 0.0
    x[:, 5] = 4.0
    a = np.zeros(st.N)
    ss = Sideslip(a, a, np.zeros((st.N, 3)), True)
    Ad, Bd, cd = _reference(ss, x, u, st.Ts, np.zeros(2))
    ref = np.zeros((st.N, 6))
    ref[:, 0] = 4.0 * st.Ts * np.arange(1, st.N + 1)
    x0 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 4.0])
    sols = [TrackingQp(st, dense_blocks=d).solve(x0, Ad, Bd, cd, ref, u[0]) for d in (True,
                                                                                      False)]
    assert all(s.solved for s in sols)
    np.testing.assert_allclose(sols[1].U, sols[0].U, atol=1e-8)
    np.testing.assert_allclose(sols[1].X, sols[0].X, atol=1e-8)
    assert TrackingQp(st).constraint_matrix.nnz < TrackingQp(st, True).constraint_matrix.nnz


def test_fast_step_matches_the_reference_closed_loop(s_track: Track,
                                                      narrow_sideslip: object) -> None:
    """Compiled vs numpy MPC on the same closed loop, with a sideslip model whose box the
    route leaves (the once-only dead-time query must count out-of-domain queries as n)."""
    st = MpcSettings()
    cl = ClosedLoopSettings(duration=12.0)
    logs = []
    for compiled in (True, False):
        model = make_model("graybox", st, narrow_sideslip)  # type: ignore[arg-type]
        mpc = LtvMpc(VP.kinematic(), model, st, compiled=compiled)
        if not compiled:
            mpc._tau_dependent = True  # the reference: every dead-time step queried
        logs.append(run_closed_loop(s_track, mpc, DynamicTruck(VP), cl))
    fast, slow = logs
    assert sum(fast.out_of_domain) > 0
    assert fast.out_of_domain == slow.out_of_domain
    np.testing.assert_allclose(np.asarray(fast.u), np.asarray(slow.u), atol=1e-6)
    np.testing.assert_allclose(fast.lateral_error, slow.lateral_error, atol=1e-6)


def test_graybox_reports_which_points_were_outside(narrow_sideslip: object) -> None:
    model = GrayBoxPrediction(narrow_sideslip)  # type: ignore[arg-type]
    x = np.array([[0, 0, 0, 0.0, 0, 1.0], [0, 0, 0, 0.9, 0, 1.0]])
    ss = model.sideslip(x, np.zeros(2))
    assert ss.outside is not None and ss.outside.shape == (2,)
    assert ss.out_of_domain == int(np.count_nonzero(ss.outside))


class _Spinner:
    """A plant that turns on the spot after 2 s: the heading error passes 90 deg."""

    dt = 0.01

    def __init__(self) -> None:
        self.t = 0.0
        self.x = np.zeros(6)

    def reset(self, x1: float, y1: float, psi1: float, phi: float = 0.0,
              vx: float = 0.0) -> None:
        self.x = np.array([x1, y1, psi1, phi, 0.0, vx])
        self.t = 0.0

    def step(self, v_d: float, omega_d: float) -> None:
        self.x[0] += 4.0 * self.dt
        if self.t >= 2.0:
            self.x[2] += 1.0 * self.dt
        self.t = round(self.t + self.dt, 10)

    def kinematic_state(self) -> np.ndarray:
        return self.x.copy()

    @property
    def alpha(self) -> float:
        return 0.0


def test_heading_divergence_ends_the_run_at_its_sample(straight_track: Track) -> None:
    st = MpcSettings()
    mpc = LtvMpc(VP.kinematic(), make_model("kinematic", st), st)
    log = run_closed_loop(straight_track, mpc, _Spinner(), ClosedLoopSettings())
    m = compute_metrics(log, st)
    assert log.diverged and not log.completed
    he = np.abs(log.heading_error)
    # the last sample is the first one beyond 90 deg, and the run's time ends there
    assert he[-1] > np.radians(90.0) and np.all(he[:-1] <= np.radians(90.0))
    assert len(log.t) == len(log.s) == len(log.state) == len(log.heading_error)
    assert log.sim_s == log.t[-1] == m.sim_s

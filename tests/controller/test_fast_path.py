"""The fast path of the MPC step agrees with the numpy reference it replaces.

Compiled eq. (2) and its Jacobians (adt.vehicle.kinematic_compiled, the twin of
adt.vehicle.kinematic), compiled linearisation + discretisation + dead-time prediction
(adt.controller.compiled), the QP's structural pattern of Ad/Bd, the once-only sideslip query
of the dead-time steps and the closed loop's batched heading lookup: each gives the
reference's numbers to rounding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from adt.controller.compiled import linearise_discretise
from adt.controller.delay import predict_over_delay
from adt.controller.discretise import zoh_affine
from adt.controller.models import GrayBoxPrediction, Sideslip, linearise
from adt.controller.mpc import LtvMpc, make_model
from adt.controller.qp import AD_PATTERN, BD_PATTERN, TrackingQp
from adt.controller.settings import MpcSettings
from adt.evaluation.closed_loop import run_closed_loop
from adt.evaluation.metrics import compute_metrics
from adt.evaluation.settings import ClosedLoopSettings
from adt.tracks.track import Track
from adt.vehicle.kinematic import slip_jacobians, slip_rhs
from adt.vehicle.kinematic_compiled import slip_linearise_batch, slip_rhs_batch
from adt.vehicle.params import KinematicParams, VehicleParams
from adt.vehicle.truck import DynamicTruck
from numerics import assert_within, expm_bounds, gamma

P = KinematicParams()
VP = VehicleParams()

pytestmark = pytest.mark.numerics


def _eq2_scale(x: np.ndarray, u: np.ndarray, grad: np.ndarray | None) -> np.ndarray:
    """Per row of eq. (2)'s rhs and Jacobian (n, 6): the total size of the terms of every
    element of that row (the row's formulas evaluated on absolute values, cos/sin <= 1).
    Each element is <= 16 roundings deep (a sin or cos counts 2: numerics.FN), so one
    evaluation errs by <= gamma_16 times its row's scale, whatever the order or library."""
    g = np.zeros((x.shape[0], 3)) if grad is None else np.abs(grad)
    vx, om = np.abs(x[:, 5]), np.abs(x[:, 4])
    den = P.l2 + P.l1 * np.cos(x[:, 3])
    s = np.zeros((x.shape[0], 6))
    s[:, 0] = s[:, 1] = vx * (1.0 + g.sum(1)) + 1.0
    s[:, 2] = ((1.0 + g.sum(1)) * vx + 1.0 + P.l2 + (vx + P.l2 * om) * (1 + P.l1 / den)) / den
    s[:, 3] = np.abs(om)
    s[:, 4] = (om + P.k_omega * np.abs(u[:, 1]) + 1.0) / P.T_omega
    s[:, 5] = (vx + P.k_v * np.abs(u[:, 0]) + 1.0) / P.T_v
    return s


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
    bound = 2 * gamma(16) * _eq2_scale(x, u, ss.grad)  # two evaluations: 2 x one's bound
    assert_within(slip_rhs_batch(x, u, ss.alpha, yaw, *pars), f_ref, bound, "rhs")
    grad = ss.grad if ss.grad is not None else np.zeros((1, 3))
    f, A, B = slip_linearise_batch(x, u, ss.alpha, ss.alpha_yaw, grad, ss.grad is not None,
                                   ss.yaw_same, *pars)
    assert_within(f, f_ref, bound, "linearise's rhs")
    assert_within(A, A_ref, bound[:, :, None], "A")
    np.testing.assert_array_equal(B, B_ref)  # exact: k / T, one division in both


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
    for name, want, have, bound in zip(("Ad", "Bd", "cd"), ref, got,
                                       _zoh_bounds(ss, x, u, 0.3, origin), strict=True):
        assert_within(have, want, bound, name)


def _zoh_bounds(ss: Sideslip, x: np.ndarray, u: np.ndarray, dt: float, origin: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How far the compiled linearisation + ZOH may lie from the numpy one: bounds (n, 6, 6),
    (n, 6, 2), (n, 6) on every element of Ad, Bd, cd.

    Both run the same algorithm (same column scaling, same squarings, Taylor 9): they differ
    by rounding only. The augmented M = [[A, [B c] / scale] dt; 0] enters with
    dM = 2 gamma_16 eq2-scale dt in A and, in c = f - A x - B u, 2 (gamma_16 scale (1 + |x|)
    + gamma_8 (|f| + |A||x| + |B||u|)); then |e^(M+dM) - e^M| <= the Frechet derivative of
    exp at |M| in the direction |dM| (elementwise, first order: the series of |M| bounds
    M's). Each exponential's own rounding is numerics.expm_bounds's (first order, relative
    to ||e^M||). cd = Gd_c scale_c - shift + Ad shift adds |dAd| |shift| + gamma_3 (|cd| +
    |shift| + |Ad| |shift|)."""
    f, A, B = linearise(P, ss, x, u)
    c = f - np.einsum("nij,nj->ni", A, x) - np.einsum("nij,nj->ni", B, u)
    sc = _eq2_scale(x, u, ss.grad)
    dc = 2 * (gamma(16) * sc * (1 + np.abs(x).sum(1))[:, None]
              + gamma(8) * (np.abs(f) + np.einsum("nij,nj->ni", np.abs(A), np.abs(x))
                            + np.einsum("nij,nj->ni", np.abs(B), np.abs(u))))
    G = np.concatenate([B, c[:, :, None]], axis=2)
    scale = np.maximum(np.max(np.abs(G), axis=1), 1e-300)  # (n, 3)
    M = np.zeros((x.shape[0], 9, 9))
    M[:, :6, :6], M[:, :6, 6:] = A * dt, G / scale[:, None, :] * dt
    dM = np.zeros_like(M)
    dM[:, :6, :6] = 2 * gamma(16) * sc[:, :, None] * dt
    dM[:, :6, 8] = dc / scale[:, 2:3] * dt
    norm = float(np.max(np.abs(M).sum(-1)))
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    e_b = np.empty((x.shape[0], 6, 9))
    for k in range(x.shape[0]):
        e_n = np.linalg.norm(scipy.linalg.expm(M[k]), np.inf)
        sens = scipy.linalg.expm_frechet(np.abs(M[k]), dM[k], compute_expm=False)
        e_b[k] = 2 * expm_bounds(M[k], squarings)[1] * e_n + sens[:6]
    Ad, _, cd = zoh_affine(A, B, c, dt)
    shift = np.abs(origin)
    cd_b = (e_b[:, :, 8] * scale[:, 2:3] + e_b[:, :, :2] @ shift
            + gamma(3) * (np.abs(cd) + shift.sum() + np.abs(Ad[:, :, :2]) @ shift))
    return e_b[:, :, :6], e_b[:, :, 6:8] * scale[:, None, :2], cd_b


def test_compiled_delay_prediction_matches_numpy() -> None:
    x, _ = _points(1, seed=3)
    steps = [(0.25, 4.0, 0.05, 0.0), (0.25, 4.3, -0.02, 0.25), (0.1, 4.1, 0.1, 0.5)]
    r = np.random.default_rng(4)
    a, ay = r.normal(0, 0.05, 3), r.normal(0, 0.05, 3)
    want = predict_over_delay(P, x[0], steps, a, ay, compiled=False)
    got = predict_over_delay(P, x[0], steps, a, ay)
    # RK4 in both, eq. (2) by another library: per step the stages differ by 2 gamma_16 of
    # eq. (2)'s scale (_eq2_scale), the update s + h/6 (...) by 2 gamma_8 (|s| + h |k|);
    # over the 3 steps an error grows by at most e^(L sum h), L = ||A||_inf (first order)
    xs = np.repeat(x[:1], 3, axis=0)
    us = np.array([[v, w] for _, v, w, _ in steps])
    A, _ = slip_jacobians(P, xs, a)
    growth = math.exp(float(np.abs(A).sum(2).max()) * sum(h for h, *_ in steps))
    sc = _eq2_scale(xs, us, None)
    per_step = 2 * (gamma(16) * sc * np.array([h for h, *_ in steps])[:, None]
                    + gamma(8) * (np.abs(x[:1]) + sc * 2))
    assert_within(got, want, per_step.sum(0) * growth, "RK4 over the dead time")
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

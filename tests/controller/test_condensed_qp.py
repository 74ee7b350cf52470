"""The condensed QP and its active-set solver: the sparse QP's optimum, a warm start that
leaves a few active-set changes per step, and the cap's fallback
(docs/decisions/0013-active-set-qp.md)."""

from __future__ import annotations

import numpy as np
import pytest

from adt.controller.condensed_qp import CondensedQp
from adt.controller.mpc import CAP_ACTIONS, LtvMpc, make_model
from adt.controller.qp import AD_PATTERN, BD_PATTERN, TrackingQp
from adt.controller.settings import MpcSettings
from adt.evaluation.comparison import evaluate
from adt.evaluation.ekf_feedback import EkfFeedback
from adt.evaluation.settings import ClosedLoopSettings
from adt.tracks.files import load_track
from adt.vehicle.params import VehicleParams

TIGHT = MpcSettings(osqp_eps_abs=1e-9, osqp_eps_rel=1e-9, osqp_max_iter=200_000)


def _cost(st: MpcSettings, X: np.ndarray, U: np.ndarray, s: np.ndarray, x_ref: np.ndarray,
          u_prev: np.ndarray) -> float:
    """The QP's objective (the module docstring of adt.controller.qp) at a plan."""
    q = np.asarray(st.q_diag) + st.state_regularisation
    dU = np.diff(np.vstack([u_prev, U]), axis=0)
    return float(np.sum(q * (X - x_ref) ** 2) + np.sum(np.asarray(st.r_diag) * dU ** 2)
                 + st.slack_quadratic * np.sum(s ** 2) + st.slack_linear * np.sum(s))


def _problem(rng: np.random.Generator, N: int) -> tuple[np.ndarray, ...]:
    """Data with eq. (2)'s structure: stable blocks on its patterns, a phi near its bound."""
    Ad = (0.9 * np.eye(6) + 0.05 * rng.standard_normal((6, 6))) * AD_PATTERN
    Bd = 0.3 * rng.standard_normal((6, 2)) * BD_PATTERN
    x0 = rng.standard_normal(6)
    x0[3] = 0.6
    return (x0, np.broadcast_to(Ad, (N, 6, 6)).copy(), np.broadcast_to(Bd, (N, 6, 2)).copy(),
            0.1 * rng.standard_normal((N, 6)), np.cumsum(0.3 * rng.standard_normal((N, 6)), 0),
            np.array([3.0, 0.0]))


@pytest.mark.numerics
@pytest.mark.parametrize("seed", range(6))
def test_the_condensed_qp_has_the_sparse_qps_optimum(seed: int) -> None:
    x0, Ad, Bd, cd, x_ref, u_prev = _problem(np.random.default_rng(seed), TIGHT.N)
    sparse = TrackingQp(TIGHT).solve(x0, Ad, Bd, cd, x_ref, u_prev)
    dense = CondensedQp(MpcSettings()).solve(x0, Ad, Bd, cd, x_ref, u_prev)
    assert sparse.solved and dense.solved and dense.usable and not dense.capped
    np.testing.assert_allclose(dense.U, sparse.U, atol=1e-5)
    np.testing.assert_allclose(dense.slack, sparse.slack, atol=1e-6)
    # the plan obeys the dynamics exactly, and no feasible plan costs less
    prev = x0
    for k in range(TIGHT.N):
        np.testing.assert_allclose(dense.X[k], Ad[k] @ prev + Bd[k] @ dense.U[k] + cd[k],
                                   atol=1e-9)
        prev = dense.X[k]
    c_dense = _cost(TIGHT, dense.X, dense.U, dense.slack, x_ref, u_prev)
    c_sparse = _cost(TIGHT, sparse.X, sparse.U, sparse.slack, x_ref, u_prev)
    assert c_dense <= c_sparse + 1e-6 * abs(c_sparse)


def test_a_closed_loop_needs_few_active_set_changes_per_step() -> None:
    """40 s of haul-road under EKF feedback: the warm start (the last active set moved one
    stage ahead) leaves a median of a few iterations; started cold, each solve needs one per
    active constraint (about 40: the slacks' bounds alone are 20)."""
    vp = VehicleParams()
    st = MpcSettings()
    assert st.qp_solver == "active-set"
    res = evaluate(load_track("haul-road"), ["kinematic"], settings=st, plant_params=vp,
                   feedback=lambda: EkfFeedback(vp), closed_loop=ClosedLoopSettings(duration=40.0))
    m = res.metrics["kinematic"]
    its = np.asarray(res.logs["kinematic"].iterations)
    assert m.completed and m.infeasible_steps == 0 and m.capped_steps == 0
    assert np.median(its) <= 5 and np.percentile(its, 99) <= 60 and its.max() <= st.cold_cap


def test_a_step_at_the_cap_sends_the_shifted_plan() -> None:
    """An active-set iterate short of the optimum is not a plan: at the cap the MPC sends
    the previous plan's next input."""
    st = MpcSettings(qp_solver="active-set")
    P = VehicleParams().kinematic()
    mpc = LtvMpc(P, make_model("kinematic", st), st)
    mpc.reset(0.0, np.array([3.0, 0.0]))
    x = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 3.0])
    ref = np.tile(x, (st.N, 1))
    ref[:, 0] += 3.0 * mpc.horizon_times()
    first = mpc.step(0.0, x, 0.0, ref)
    assert first.solved and not first.capped
    mpc.set_qp_budget(10)
    x2 = x.copy()
    x2[1] += 0.9  # far from the warm start: a new active set
    ref2 = ref.copy()
    ref2[:, 0] += 0.9
    ref2[:, 1] += np.linspace(0.0, 8.0, st.N)
    second = mpc.step(0.3, x2, 0.0, ref2)
    assert second.capped and second.iterations == 10 and second.fallback
    assert second.cap_action == CAP_ACTIONS[1]
    np.testing.assert_array_equal(second.u, first.U[1])  # within the input bounds


def test_the_active_set_is_the_default_and_osqp_one_setting_away() -> None:
    assert MpcSettings().qp_solver == "active-set"
    assert MpcSettings(linearisation="operating_point").qp_solver == "active-set"
    st = MpcSettings(qp_solver="osqp")
    mpc = LtvMpc(VehicleParams().kinematic(), make_model("kinematic", st), st)
    assert isinstance(mpc.qp, TrackingQp)

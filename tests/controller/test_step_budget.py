"""The QP's budget per step: what a step stopped at its cap sends, and that it is counted."""

from __future__ import annotations

import numpy as np
import pytest

from adt.controller.mpc import CAP_ACTIONS, LtvMpc, MpcStep, make_model
from adt.controller.settings import MpcSettings
from adt.tracks.track import Track
from adt.vehicle.params import KinematicParams

P = KinematicParams()


def _osqp(**values: object) -> MpcSettings:
    """Settings with the OSQP solver: what this file tests is ADMM's cap and budget
    (the active-set solver's are in tests/controller/test_condensed_qp.py)."""
    return MpcSettings(qp_solver="osqp", **values)  # type: ignore[arg-type]


def _first_call(circle_track: Track, st: MpcSettings
                ) -> tuple[LtvMpc, MpcStep, np.ndarray, np.ndarray]:
    """An MPC after one solved call on the circle (its plan exists, the call's outcome
    returned), the state and the reference of the second call (a jump of 0.8 m sideways: a
    QP far from its warm start)."""
    mpc = LtvMpc(P, make_model("kinematic", st), st)
    mpc.reset(0.0, np.array([3.0, 0.0]))
    x = np.array([circle_track.x[0], circle_track.y[0], 0.0, 0.0, 0.0, 3.0])
    ref = np.tile(x, (st.N, 1))
    ref[:, 0] += 3.0 * mpc.horizon_times()
    first = mpc.step(0.0, x, 0.0, ref)
    assert first.solved and not first.capped and first.cap_action == ""
    x2 = x.copy()
    x2[0] += 0.9
    x2[1] += 0.8
    return mpc, first, x2, ref + np.array([0.9, 0.0, 0.0, 0.0, 0.0, 0.0])


def test_a_step_at_the_cap_beyond_the_tolerance_sends_the_shifted_plan(
        circle_track: Track) -> None:
    mpc, first, x2, ref2 = _first_call(circle_track, _osqp())
    mpc.set_qp_budget(10, cap_residual_factor=1.0)
    assert mpc.settings.osqp_max_iter == 10 and mpc.settings.cap_residual_factor == 1.0
    res = mpc.step(0.3, x2, 0.0, ref2)
    assert res.capped and not res.solved and res.fallback
    assert res.iterations == 10 and res.cap_action == CAP_ACTIONS[1] == "shifted-plan"
    np.testing.assert_array_equal(res.u, first.U[1])  # the previous plan's next command
    np.testing.assert_array_equal(mpc.buffer.last, first.U[1])


def test_a_step_at_the_cap_within_the_tolerance_sends_its_last_iterate(
        circle_track: Track) -> None:
    st = _osqp()
    exact = _first_call(circle_track, st)
    full = exact[0].step(0.3, exact[2], 0.0, exact[3])
    assert full.solved and full.iterations > 20
    # a cap short of what the full solve needs, and a factor that accepts its iterate
    mpc, _, x2, ref2 = _first_call(circle_track, st)
    mpc.set_qp_budget(full.iterations - 10, cap_residual_factor=1e3)
    res = mpc.step(0.3, x2, 0.0, ref2)
    assert res.capped and not res.solved and not res.fallback
    assert res.cap_action == CAP_ACTIONS[0] == "last-iterate"
    assert res.iterations == full.iterations - 10
    # the command is the iterate's first input, within the input bounds
    lo, hi = np.array([st.v_d_min, -st.omega_d_max]), np.array([st.v_d_max, st.omega_d_max])
    np.testing.assert_array_equal(res.u, np.clip(res.U[0], lo, hi))
    # the iterate is close to the exact answer
    np.testing.assert_allclose(res.u, full.u, atol=0.05)


def test_a_budget_set_at_run_time_is_validated(circle_track: Track) -> None:
    mpc = _first_call(circle_track, _osqp())[0]
    with pytest.raises(ValueError, match="osqp_max_iter"):
        mpc.set_qp_budget(0)
    assert mpc.settings.iteration_cap == _osqp().iteration_cap  # unchanged


def test_the_tolerance_check_rejects_a_far_iterate(circle_track: Track) -> None:
    qp = _first_call(circle_track, _osqp())[0].qp
    z = np.zeros(qp.nz)
    y = np.zeros(qp.constraint_matrix.shape[0])
    assert qp.within_cap_tolerance(z, y, 0.0, 0.0)
    assert not qp.within_cap_tolerance(z, y, 1.0, 0.0)  # 1 m of dynamics residual
    assert not qp.within_cap_tolerance(z, y, 0.0, np.nan)


def test_operating_point_uses_the_settled_lag_over_the_horizon(analytic_sideslip) -> None:  # type: ignore[no-untyped-def]
    """One operating point stands for the whole horizon: a lagged gray box plans as the
    unlagged one does (its 0.3 s lag settles long before the 6 s horizon ends), not with
    the measured alpha held over the horizon."""
    from adt.controller.models import GrayBoxPrediction

    # no dead time: both start from the measured state, only the horizon's alpha differs
    st = _osqp(linearisation="operating_point", delay_compensation=False)
    x = np.array([0.0, 0.0, 0.0, 0.4, 0.1, 4.0])
    ref = np.tile(x, (st.N, 1))
    ref[:, 0] += 4.0 * np.arange(1, st.N + 1) * st.Ts
    plans = {}
    for lag in (0.0, 0.3):
        mpc = LtvMpc(P, GrayBoxPrediction(analytic_sideslip, lag_s=lag), st)
        mpc.reset(0.0, np.array([4.0, 0.0]))
        plans[lag] = mpc.step(0.0, x, 0.2, ref)  # a measured alpha far from g's
    np.testing.assert_allclose(plans[0.3].X, plans[0.0].X, atol=1e-4)
    np.testing.assert_allclose(plans[0.3].u, plans[0.0].u, atol=1e-5)


def test_the_default_cap_follows_the_linearisation() -> None:
    # along the trajectory 150 iterations track as an unbounded solve; the operating point's
    # plans need more (docs/decisions/0011-articulation-rate-feedback.md)
    assert _osqp().iteration_cap == 150
    assert _osqp(linearisation="operating_point").iteration_cap == 4000
    assert _osqp(linearisation="operating_point", osqp_max_iter=200).iteration_cap == 200
    with pytest.raises(ValueError, match="osqp_max_iter"):
        _osqp(osqp_max_iter=5)


def test_the_cold_budget_holds_until_a_solve_converges_within_the_warm_cap(
        circle_track: Track) -> None:
    # the first call has no warm start: held to 10 iterations it would stop unsolved; it
    # gets the cold budget and converges (the warm cap's tests: above)
    st = _osqp(osqp_max_iter=10, cold_iteration_cap=4000, cap_residual_factor=1.0)
    assert st.cold_cap == 4000
    assert _osqp(osqp_max_iter=10).cold_cap == 10  # a budget given holds throughout
    assert _osqp().cold_cap == 4000
    first = _first_call(circle_track, st)[1]
    assert first.iterations > 10 and first.solved and not first.capped
    assert _osqp(osqp_max_iter=200, cold_iteration_cap=50).cold_cap == 200

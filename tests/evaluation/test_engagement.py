"""A run that starts on a curve: the QP's cold budget lets the MPC converge before the warm
cap holds it (docs/decisions/0011-articulation-rate-feedback.md).

The sixth of a fleet day's six drives on haul-road starts 5/6 of the way round, in a bend,
from rest; its first warm-started solves need 80-480 iterations. Held to the warm cap (150)
from the first step, every step stops at the cap and the MPC lags behind for the whole
30 s drive."""

from __future__ import annotations

import numpy as np

from adt.controller.mpc import LtvMpc, make_model
from adt.controller.settings import MpcSettings
from adt.evaluation.closed_loop import run_closed_loop
from adt.evaluation.settings import ClosedLoopSettings
from adt.fleetsim.sites import stretch
from adt.tracks.files import load_track
from adt.vehicle.params import VehicleParams
from adt.vehicle.truck import DynamicTruck


def _osqp(**values: object) -> MpcSettings:
    """Settings with the OSQP solver and Table I's rate weights, where the cold start needs
    its budget: what this file tests is ADMM's cap and budget (with omega_d's default weight
    of 10 the held run tracks as the unbounded one; the active-set solver's budget is in
    tests/controller/test_condensed_qp.py)."""
    return MpcSettings(qp_solver="osqp", r_diag=(1.0, 1.0), **values)  # type: ignore[arg-type]


def _mean_error(settings: MpcSettings) -> float:
    vp = VehicleParams()
    track = load_track("haul-road")
    bend = stretch(track, 5 * track.length / 6, 8 * 30.0 + 60.0)
    mpc = LtvMpc(vp.kinematic(), make_model("kinematic", settings), settings)
    log = run_closed_loop(bend, mpc, DynamicTruck(vp, dt=0.01), ClosedLoopSettings(duration=30))
    assert log.completed
    return float(np.mean(np.abs(log.lateral_error)))


def test_the_cold_budget_keeps_a_start_on_a_curve_as_good_as_an_unbounded_solve() -> None:
    default = _mean_error(_osqp())
    unbounded = _mean_error(_osqp(osqp_max_iter=4000))
    held = _mean_error(_osqp(cold_iteration_cap=150))  # the warm cap from the start
    assert default <= 1.05 * unbounded
    assert held > 2.0 * default

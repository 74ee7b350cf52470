"""Bounded solver work under EKF feedback: the QP's iterations stay low when the state comes
from the estimator (docs/decisions/0011-articulation-rate-feedback.md).

40 s of haul-road with the kinematic MPC and the online EKF on simulated sensors: with the
measured articulation rate used as it is (``omega_feedback_gain=1``, the behaviour before)
the EKF's rate noise (1.4 deg/s rms) drives plans onto the rate bound and the iterations to
a few hundred; with the default actuator-model feedback they stay near the truth's.
"""

from __future__ import annotations

import numpy as np

from adt.controller.settings import MpcSettings
from adt.evaluation.comparison import evaluate
from adt.evaluation.ekf_feedback import EkfFeedback
from adt.evaluation.settings import ClosedLoopSettings
from adt.tracks.files import load_track
from adt.vehicle.params import VehicleParams


def _osqp(**values: object) -> MpcSettings:
    """Settings with the OSQP solver: what this file tests is ADMM's cap and budget
    (the active-set solver's are in tests/controller/test_condensed_qp.py)."""
    return MpcSettings(qp_solver="osqp", **values)  # type: ignore[arg-type]


def _iterations(settings: MpcSettings) -> tuple[np.ndarray, float]:
    vp = VehicleParams()
    res = evaluate(load_track("haul-road"), ["kinematic"], settings=settings, plant_params=vp,
                   feedback=lambda: EkfFeedback(vp), closed_loop=ClosedLoopSettings(duration=40.0))
    m = res.metrics["kinematic"]
    assert m.completed and m.infeasible_steps == 0
    return np.asarray(res.logs["kinematic"].iterations), m.lat_err_mean_m


def test_ekf_feedback_keeps_the_iterations_bounded() -> None:
    st = _osqp()
    its, mean_default = _iterations(st)
    assert np.percentile(its, 99) <= 100 and its.max() <= st.iteration_cap
    # the estimate's rate as it is: the iterations grow (what the default removed), and the
    # tracking is no better
    before, mean_before = _iterations(_osqp(omega_feedback_gain=1.0, osqp_max_iter=4000))
    assert before.max() > 200 and np.percentile(before, 99) > 1.5 * np.percentile(its, 99)
    assert mean_default <= mean_before

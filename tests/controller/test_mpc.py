"""The MPC on a plant that is its own model: circle tracking, delay compensation."""

from __future__ import annotations

import numpy as np

from adt.controller.models import KinematicSlipPrediction
from adt.controller.mpc import LtvMpc, make_model
from adt.controller.settings import MpcSettings
from adt.evaluation.closed_loop import run_closed_loop
from adt.evaluation.metrics import compute_metrics
from adt.evaluation.plant import KinematicPlant
from adt.evaluation.settings import ClosedLoopSettings
from adt.tracks.track import Track
from adt.vehicle.params import KinematicParams

P = KinematicParams()


def _run(track: Track, settings: MpcSettings, duration: float):  # type: ignore[no-untyped-def]
    mpc = LtvMpc(P, make_model("kinematic", settings), settings)
    log = run_closed_loop(track, mpc, KinematicPlant(P), ClosedLoopSettings(duration=duration))
    return compute_metrics(log, settings), log


def test_tracks_a_circle_on_the_kinematic_plant(circle_track: Track) -> None:
    m, log = _run(circle_track, MpcSettings(), 30.0)
    assert m.completed
    # it starts straight (phi = 0) on the curve: a short transient, then on the path
    assert m.lat_err_max_m < 0.3
    settled = np.abs(np.asarray(log.lateral_error)[np.asarray(log.t) > 10.0])
    assert settled.max() < 0.05
    assert m.lat_err_mean_m < 0.05
    assert m.infeasible_steps == 0
    assert m.constraint_violations == 0


def test_operating_point_linearisation_also_tracks_the_circle(circle_track: Track) -> None:
    m, _ = _run(circle_track, MpcSettings(linearisation="operating_point"), 30.0)
    assert m.completed
    assert m.lat_err_max_m < 0.6


def test_dead_time_compensation_matters(s_track: Track) -> None:
    on, _ = _run(s_track, MpcSettings(), 25.0)
    off, _ = _run(s_track, MpcSettings(delay_compensation=False), 25.0)
    assert on.lat_err_max_m < 0.25
    assert off.lat_err_max_m > 2.0 * on.lat_err_max_m
    assert off.lat_err_mean_m > 2.0 * on.lat_err_mean_m


def test_step_reports_the_plan_and_records_the_command(circle_track: Track) -> None:
    st = MpcSettings()
    mpc = LtvMpc(P, make_model("kinematic", st), st)
    mpc.reset(0.0, np.array([3.0, 0.0]))
    x = np.array([circle_track.x[0], circle_track.y[0], 0.0, 0.0, 0.0, 3.0])
    ref = np.tile(x, (st.N, 1))
    ref[:, 0] += 3.0 * mpc.horizon_times()
    res = mpc.step(0.0, x, 0.0, ref)
    assert res.solved and not res.fallback
    assert res.X.shape == (st.N, 6) and res.U.shape == (st.N, 2)
    np.testing.assert_allclose(mpc.buffer.last, res.u)
    # with delay compensation the first predicted state is 0.5 s + Ts ahead
    np.testing.assert_allclose(mpc.horizon_times()[0], 0.5 + st.Ts)


def test_kinematic_slip_defaults_are_the_settings() -> None:
    """One source of truth: the model's defaults are MpcSettings' (what ``adt evaluate``
    uses through make_model)."""
    st = MpcSettings()
    plain = KinematicSlipPrediction()
    made = make_model("kinematic-slip", st)
    assert isinstance(made, KinematicSlipPrediction)
    for m in (plain, made):
        assert (m.hold, m.decay_s, m.phi_eps) == (st.slip_hold, st.slip_decay_s,
                                                  st.slip_ratio_phi_eps)
    assert st.slip_hold == "decay" and st.slip_decay_s == 0.5

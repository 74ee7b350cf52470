"""One controller driving one plant along one track (the closed loop).

The plant is stepped every ``plant_dt`` (10 ms) and the MPC called every ``Ts`` (0.3 s); the
MPC's command reaches the plant through the plant's own dead time and lags. Feedback comes
from a :class:`StateEstimator` (the plant's true kinematic state by default; the pipeline's
EKF can plug in here). Faults never end a run: an unsolved QP falls back to the shifted
plan, a non-finite state gets a safe command, a sideslip query outside the model's box is
clamped; each is counted. A run ends at the end of the route or when the truck has left
the road or spun out (``diverged_lateral_error``, ``diverged_heading_error``), which marks
it not completed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from adt.controller import LtvMpc, TrackLike, TrackReference
from adt.evaluation.plant import Plant
from adt.evaluation.settings import ClosedLoopSettings
from adt.numeric import FloatArray, wrap_angle


class StateEstimator(Protocol):
    """Feedback for the MPC: sees the plant every plant step, answers at MPC calls."""

    def reset(self, plant: Plant) -> None:
        """A new run starts from the plant's current state."""
        ...

    def update(self, plant: Plant) -> None:
        """Called after every plant step (sensors would be sampled here)."""
        ...

    def estimate(self) -> tuple[FloatArray, float]:
        """The kinematic state (6,) and the front sideslip alpha [rad] now."""
        ...


class TruthFeedback:
    """The plant's true state and sideslip (the default feedback)."""

    def __init__(self) -> None:
        self._plant: Plant | None = None

    def reset(self, plant: Plant) -> None:
        """Remember the plant."""
        self._plant = plant

    def update(self, plant: Plant) -> None:
        """Nothing to do: the truth is read when asked."""
        self._plant = plant

    def estimate(self) -> tuple[FloatArray, float]:
        """The plant's kinematic state and alpha."""
        if self._plant is None:
            raise RuntimeError("TruthFeedback.estimate before reset")
        return self._plant.kinematic_state(), float(self._plant.alpha)


@dataclass
class RunLog:
    """Time series of one run.

    Plant samples (every ``log_every`` plant steps): ``t`` [s], ``state`` (n, 6), ``alpha``
    [rad], ``s`` [m], ``lateral_error`` [m] (front axle, left positive), ``heading_error``
    [rad]. MPC calls: ``t_mpc`` [s], ``u`` (m, 2) commands, ``step_ms`` (wall), ``step_cpu_ms``
    (thread CPU time), ``qp_ms``,
    ``iterations``, ``solved``, ``fallback``, ``nan_state``, ``out_of_domain`` (queries),
    ``slack`` [rad], ``x0`` (m, 6) delay-compensated states, ``capped`` (the QP stopped at
    its budget) and ``cap_action`` (what was used then: ``adt.controller.mpc.CAP_ACTIONS``,
    ``""`` when not capped). ``completed``: the route's end
    was reached without leaving the road; ``wall_s``: wall time of the run [s].
    """

    controller: str
    t: list[float] = field(default_factory=list)
    state: list[FloatArray] = field(default_factory=list)
    alpha: list[float] = field(default_factory=list)
    s: list[float] = field(default_factory=list)
    lateral_error: list[float] = field(default_factory=list)
    heading_error: list[float] = field(default_factory=list)
    t_mpc: list[float] = field(default_factory=list)
    u: list[FloatArray] = field(default_factory=list)
    step_ms: list[float] = field(default_factory=list)
    step_cpu_ms: list[float] = field(default_factory=list)
    qp_ms: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    solved: list[bool] = field(default_factory=list)
    fallback: list[bool] = field(default_factory=list)
    nan_state: list[bool] = field(default_factory=list)
    out_of_domain: list[int] = field(default_factory=list)
    slack: list[float] = field(default_factory=list)
    capped: list[bool] = field(default_factory=list)
    cap_action: list[str] = field(default_factory=list)
    horizon: list[FloatArray] = field(default_factory=list)
    """per MPC call: the predicted states (N, 6), (0, 6) where none was solved for"""
    completed: bool = False
    diverged: bool = False
    wall_s: float = 0.0
    sim_s: float = 0.0


def run_duration(reference: TrackReference, settings: ClosedLoopSettings) -> float:
    """Simulated time [s] of a run: the settings' duration, else laps x lap time of a closed
    track or the profile time to the end of an open one."""
    if settings.duration is not None:
        return settings.duration
    if reference.track.closed:
        return settings.laps * reference.lap_time
    return reference.lap_time


def run_closed_loop(
    track: TrackLike,
    mpc: LtvMpc,
    plant: Plant,
    settings: ClosedLoopSettings | None = None,
    estimator: StateEstimator | None = None,
) -> RunLog:
    """Drive ``plant`` with ``mpc`` along ``track`` from its start; returns the :class:`RunLog`."""
    cfg = settings or ClosedLoopSettings()
    est = estimator or TruthFeedback()
    ref = TrackReference(track, mpc.params)
    log_ref = TrackReference(track, mpc.params)
    Ts = mpc.settings.Ts
    n_sub = round(Ts / plant.dt)
    if abs(n_sub * plant.dt - Ts) > 1e-9:
        raise ValueError(f"Ts = {Ts} s is not a multiple of the plant step {plant.dt} s")
    x_start, y_start, h_start, _, v_start = (float(a[0]) for a in track.at(np.array([0.0])))
    plant.reset(x_start, y_start, h_start, 0.0, v_start)
    est.reset(plant)
    mpc.reset(0.0, np.array([v_start / mpc.params.k_v, 0.0]))
    log = RunLog(controller=mpc.name)
    duration = run_duration(ref, cfg)
    t_ahead = mpc.horizon_times()
    end_s = track.length * (cfg.laps if track.closed else 1.0)
    n_calls = math.ceil(duration / Ts - 1e-9)
    wall0 = time.perf_counter()
    step_count = 0
    plant_step, est_update, log_every = plant.step, est.update, cfg.log_every
    lat_max, head_max = cfg.diverged_lateral_error, cfg.diverged_heading_error
    sim_end: float | None = None  # set when a run ends at a sample before plant.t
    for j in range(n_calls):
        t = j * Ts
        x_meas, alpha_meas = est.estimate()
        if not np.all(np.isfinite(x_meas)):
            u = mpc.safe_step(t, cfg.safe_deceleration)
            log.nan_state.append(True)
            log.solved.append(False)
            log.fallback.append(False)
            log.out_of_domain.append(0)
            log.step_ms.append(0.0)
            log.step_cpu_ms.append(0.0)
            log.qp_ms.append(0.0)
            log.iterations.append(0)
            log.slack.append(0.0)
            log.capped.append(False)
            log.cap_action.append("")
            log.horizon.append(np.zeros((0, 6)))
        else:
            hz = ref.horizon(x_meas, t_ahead)
            res = mpc.step(t, x_meas, alpha_meas, hz.x_ref)
            u = res.u
            log.nan_state.append(False)
            log.solved.append(res.solved)
            log.fallback.append(res.fallback)
            log.out_of_domain.append(res.out_of_domain)
            log.step_ms.append(res.step_s * 1e3)
            log.step_cpu_ms.append(res.step_cpu_s * 1e3)
            log.qp_ms.append(res.qp_s * 1e3)
            log.iterations.append(res.iterations)
            log.slack.append(res.slack_max)
            log.capped.append(res.capped)
            log.cap_action.append(res.cap_action)
            log.horizon.append(res.X)
        log.t_mpc.append(t)
        log.u.append(u)
        vd, wd = float(u[0]), float(u[1])
        stop = False
        first = len(log.s)  # this interval's samples: their headings are looked up at once
        for _ in range(n_sub):
            plant_step(vd, wd)
            est_update(plant)
            step_count += 1
            if step_count % log_every == 0:
                xs = plant.kinematic_state()
                if not all(map(math.isfinite, xs.tolist())):
                    log.diverged = True
                    stop = True
                    break
                s_now, e = log_ref.project(float(xs[0]), float(xs[1]))
                log.t.append(plant.t)
                log.state.append(xs)
                log.alpha.append(float(plant.alpha))
                log.s.append(s_now)
                log.lateral_error.append(e)
                if abs(e) > lat_max:
                    log.diverged = True
                    stop = True
                    break
                if s_now >= end_s - 0.5:
                    stop = True
                    break
        if len(log.s) > first and _heading_errors(log, track, first, head_max):
            stop = True
            sim_end = log.t[-1]
        if stop:
            break
    log.completed = not log.diverged
    log.wall_s = time.perf_counter() - wall0
    log.sim_s = plant.t if sim_end is None else sim_end
    return log


def _heading_errors(log: RunLog, track: TrackLike, first: int, head_max: float) -> bool:
    """Append the heading errors of the samples from ``first`` on (one track query); a
    sample beyond ``head_max`` ends the run there as diverged: the samples after it are
    dropped and True returned (what a check after every sample would have done)."""
    h = np.asarray(track.at(np.asarray(log.s[first:], dtype=float))[2], dtype=float)
    psi = np.array([x[2] for x in log.state[first:]])
    he = wrap_angle(psi - h).tolist()
    for i, e in enumerate(he):
        if abs(e) > head_max:
            end = first + i + 1
            log.heading_error.extend(he[: i + 1])
            for series in (log.t, log.state, log.alpha, log.s, log.lateral_error):
                del series[end:]
            log.diverged = True
            return True
    log.heading_error.extend(he)
    return False

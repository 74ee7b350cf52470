"""One simulated truck's work, by value, as the executor's workers run it: a drive (its model
resolved through its cache with its truck id, the gray-box MPC with EKF feedback on the
dynamic truck, the telemetry kept in its on-disk buffer) and the day's recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict

from adt.fleetsim.settings import FleetSettings


class DriveTask(BaseModel):
    """One drive of one truck."""

    model_config = ConfigDict(frozen=True)

    truck: str
    site: str
    day: int
    round: int
    ground: str
    """the site (file) whose ground and load the truck drives on"""
    sites_dir: str
    url: str
    token: str | None
    folder: str
    """the truck's own folder: its model cache and telemetry buffer"""
    settings: FleetSettings
    seed: int
    ref: str | None = None
    """what the truck resolves (a version, ``v7``, or an alias; default ``site-SITE``)"""


class DriveOutcome(BaseModel):
    """What one drive was: where, on what, and its figures (as its telemetry has them)."""

    model_config = ConfigDict(frozen=True)

    truck: str
    site: str
    day: int
    round: int
    drive: str
    version: str
    offline: bool
    completed: bool
    lat_err_rms_m: float | None
    lat_err_mean_m: float | None
    discrepancy_rms_rad: float | None
    outside_share: float | None
    labels: int
    labels_learnable: int
    sim_s: float


def drive(task: DriveTask) -> DriveOutcome:
    """Drive once: resolve ``site-NAME`` as this truck (a canary truck gets the canary),
    run the MPC on the stretch of this round, keep the drive's telemetry report."""
    from adt.controller import LtvMpc, MpcSettings, make_model
    from adt.evaluation import AdaptingFeedback, ClosedLoopSettings, EkfFeedback, run_closed_loop
    from adt.fleetsim.sites import drive_stretch
    from adt.pipeline import load_site
    from adt.sideslip import DriveTelemetry, ReportingAdaptation, SideslipRuntime, TelemetryBuffer
    from adt.vehicle import DynamicTruck

    folder = Path(task.folder)
    ref = task.ref or f"site-{task.site}"
    rt = SideslipRuntime.from_registry(task.url, ref, truck=task.truck, cache=folder / "cache",
                                       token=task.token)
    assert rt.version is not None
    buf = TelemetryBuffer(folder / "telemetry", task.truck)
    tele = DriveTelemetry(task.truck, buf.new_drive(), task.site, rt.version, model_ref=ref)
    params = load_site(task.ground, Path(task.sites_dir)).vehicle_params()
    track = drive_stretch(task.settings, task.round)
    shadow = ReportingAdaptation(rt, tele)  # counts what adaptation would learn; not steering
    feedback = AdaptingFeedback(EkfFeedback(params, seed=task.seed), shadow)
    mpc_settings = MpcSettings()
    mpc = LtvMpc(params.kinematic(), make_model("graybox", mpc_settings, rt), mpc_settings)
    log = run_closed_loop(track, mpc, DynamicTruck(params, dt=0.01),
                          ClosedLoopSettings(duration=task.settings.drive_s), feedback)
    distance = (log.s[-1] - log.s[0]) if log.s else 0.0
    tele.add_motion(log.sim_s, distance)
    if log.state:
        z = np.asarray(log.state, dtype=float)[:, 3:6]
        ok = np.all(np.isfinite(z), axis=1)
        tele.add_samples(np.asarray(rt.outside(z[ok]), dtype=bool))
    tele.add_lateral_errors(log.lateral_error)
    report = tele.report(final=True)
    buf.add(report)
    return DriveOutcome(
        truck=task.truck, site=task.site, day=task.day, round=task.round,
        drive=report["drive"], version=rt.version, offline=rt.offline,
        completed=log.completed, lat_err_rms_m=report["lat_err_rms_m"],
        lat_err_mean_m=report["lat_err_mean_m"],
        discrepancy_rms_rad=report["discrepancy_rms_rad"],
        outside_share=report["outside_share"], labels=report["labels"],
        labels_learnable=report["labels_learnable"], sim_s=log.sim_s)


class RecordTask(BaseModel):
    """One truck's recording of a day: the simulator's drive on the site's ground."""

    model_config = ConfigDict(frozen=True)

    truck: str
    site: str
    day: int
    ground: str
    sites_dir: str
    track: str
    duration_s: float
    seed: int
    out: str


def record(task: RecordTask) -> str:
    """Write the day's recording (MCAP) of the truck; its path."""
    from adt.pipeline import load_site
    from adt.simulator import simulate_drive, write_recording_mcap
    from adt.tracks import load_track

    params = load_site(task.ground, Path(task.sites_dir)).vehicle_params()
    rec = simulate_drive(load_track(task.track), task.duration_s, seed=task.seed,
                         params=params)
    out = Path(task.out)
    write_recording_mcap(rec, out, site=task.site)
    return str(out)

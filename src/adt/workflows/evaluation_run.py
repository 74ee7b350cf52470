"""The closed-loop evaluation behind ``adt evaluate``: run the MPCs on the dynamic truck, write
the report (and the Foxglove MCAP), and register the model adapted on the drive if asked."""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

from adt.controller import MpcSettings
from adt.errors import ConfigError
from adt.evaluation import ClosedLoopSettings, EvaluationResult, evaluate, write_report
from adt.registry import Registry
from adt.sideslip import AdaptSettings, SideslipRuntime
from adt.tracks import Track
from adt.vehicle import VehicleParams
from adt.workflows.adapted_registration import not_registrable, register_adapted

Feedback = Literal["truth", "ekf"]


@dataclass(frozen=True)
class EvaluationRequest:
    """One closed-loop evaluation: what runs, on what, and where its files go.

    ``controllers`` among kinematic, kinematic-slip, graybox (graybox needs
    ``sideslip_model``, registered as ``model_version``); ``feedback`` the true state or the
    online EKF's; ``adapt`` lets the gray-box model learn while driving and, with
    ``register_adapted``, registers what it learnt as a new version (``open_registry`` is
    called only then). ``site`` is recorded in the adapted version's lineage.
    """

    track: Track
    controllers: tuple[str, ...]
    plant_params: VehicleParams
    feedback: Feedback
    mpc: MpcSettings
    closed_loop: ClosedLoopSettings
    report_dir: Path
    site: str
    sideslip_model: SideslipRuntime | None = None
    model_version: str | None = None
    adapt: AdaptSettings | None = None
    register_adapted: bool = False
    open_registry: Callable[[], Registry] | None = None
    mcap: Path | None = None


@dataclass(frozen=True)
class AdaptedRegistration:
    """The registered adapted version's name, or None and why it was not registered."""

    version: str | None
    not_registered: str | None = None


@dataclass(frozen=True)
class EvaluationOutcome:
    """The closed-loop result, where its report went, the loop's wall time [s], and (with
    ``register_adapted`` and something adapted) what happened to the adapted model."""

    result: EvaluationResult
    report: Path
    wall_s: float
    registration: AdaptedRegistration | None = None

    def adaptation(self) -> dict[str, dict[str, Any]]:
        """Per adapted controller, what it learnt (JSON-ready)."""
        return {n: asdict(a) for n, a in self.result.adaptation.items()}


def run_evaluation(request: EvaluationRequest,
                   progress: Callable[[str], None] | None = None) -> EvaluationOutcome:
    """Run ``request``'s closed loops (``progress`` gets one line per controller), write the
    report and the MCAP (a failure writing either removes the report this run wrote), then
    register the adapted model if asked."""
    t0 = time.perf_counter()
    result = evaluate(
        request.track, list(request.controllers), sideslip_model=request.sideslip_model,
        settings=request.mpc, plant_params=request.plant_params,
        feedback=_estimator_factory(request.feedback, request.plant_params),
        closed_loop=request.closed_loop, adapt=request.adapt, progress=progress,
    )
    wall = time.perf_counter() - t0
    report = _write_files(result, request)
    registration = None
    if result.adaptation and request.register_adapted:
        registration = _register(result, request)
    return EvaluationOutcome(result, report, wall, registration)


def _write_files(result: EvaluationResult, request: EvaluationRequest) -> Path:
    if request.mcap is not None:
        from adt.evaluation import write_closed_loop_mcap
    out_dir, mcap = request.report_dir, request.mcap
    old_report = out_dir.stat().st_ino if out_dir.exists() else None
    writing = out_dir
    try:
        report = write_report(result, out_dir, request.track)
        if mcap is not None:
            writing = mcap
            write_closed_loop_mcap(result, request.track, mcap)
    except BaseException as exc:  # Ctrl-C, SIGTERM, a full disk: no half run stays
        if mcap is not None and out_dir.exists() and out_dir.stat().st_ino != old_report:
            shutil.rmtree(out_dir, ignore_errors=True)  # the report this run wrote
        if isinstance(exc, OSError) and writing == mcap:
            raise ConfigError(f"{mcap}: cannot write the MCAP: {exc.strerror or exc}; "
                              "the report was removed") from exc
        raise
    return report


def _register(result: EvaluationResult, request: EvaluationRequest) -> AdaptedRegistration:
    model, metrics = result.adapted["graybox"], result.metrics["graybox"]
    why = not_registrable(model, completed=metrics.completed, diverged=metrics.diverged)
    if why is not None:
        return AdaptedRegistration(None, why)
    if request.open_registry is None:
        raise ConfigError("registering the adapted model needs a registry")
    version = register_adapted(
        request.open_registry(), model, request.model_version,
        drive={"track": request.track.name, "site": request.site,
               "feedback": request.feedback, "laps": result.closed_loop.laps,
               "duration_s": result.closed_loop.duration},
        completed=metrics.completed, diverged=metrics.diverged)
    return AdaptedRegistration(version.name)


def _estimator_factory(feedback: Feedback, params: VehicleParams) -> Any:
    if feedback == "truth":
        return "truth"
    from adt.evaluation import EkfFeedback

    return lambda: EkfFeedback(params)

"""The library entry of ``adt evaluate``: several controllers, one plant, one track."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from adt.controller import ControllerName, LtvMpc, MpcSettings, SideslipModel, TrackLike, make_model
from adt.errors import ConfigError
from adt.evaluation.adapting_feedback import AdaptationStats, AdaptingFeedback
from adt.evaluation.closed_loop import RunLog, StateEstimator, TruthFeedback, run_closed_loop
from adt.evaluation.metrics import ControllerMetrics, compute_metrics
from adt.evaluation.plant import Plant
from adt.evaluation.settings import ClosedLoopSettings
from adt.sideslip import AdaptSettings
from adt.vehicle import VehicleParams

CONTROLLERS: tuple[ControllerName, ...] = ("kinematic", "kinematic-slip", "graybox")


@dataclass(frozen=True)
class EvaluationResult:
    """Per controller (in the order run): ``metrics`` and the ``logs`` (time series)."""

    track: str
    metrics: dict[str, ControllerMetrics]
    logs: dict[str, RunLog] = field(repr=False)
    settings: MpcSettings
    closed_loop: ClosedLoopSettings
    feedback: str
    adapted: dict[str, Any] = field(default_factory=dict, repr=False)
    """per adapted controller: its :class:`adt.sideslip.adapt.AdaptiveSideslip` at the end"""
    adaptation: dict[str, AdaptationStats] = field(default_factory=dict)
    """per adapted controller: what it learnt and the time learning took"""


def _outside_domain(model: object, log: RunLog) -> NDArray[np.bool_] | None:
    """Per logged plant sample, whether the truck's (phi, omega, vx) lay outside the model's
    training domain (None for a model without ``outside``); a non-finite state counts as
    inside (it is counted as such)."""
    outside = getattr(model, "outside", None)
    if outside is None or not log.state:
        return None
    z = np.asarray(log.state, dtype=float)[:, 3:6]
    ok = np.all(np.isfinite(z), axis=1)
    mask = np.zeros(z.shape[0], dtype=bool)
    if ok.any():
        mask[ok] = np.asarray(outside(z[ok]), dtype=bool).reshape(-1)
    return mask


def _default_plant(params: VehicleParams, dt: float) -> Plant:
    from adt.vehicle import DynamicTruck

    return DynamicTruck(params, dt=dt)


def evaluate(
    track: TrackLike,
    controllers: Sequence[str] = CONTROLLERS,
    sideslip_model: SideslipModel | None = None,
    settings: MpcSettings | None = None,
    plant_params: VehicleParams | None = None,
    feedback: Literal["truth"] | Callable[[], StateEstimator] = "truth",
    closed_loop: ClosedLoopSettings | None = None,
    plant_factory: Callable[[VehicleParams, float], Plant] | None = None,
    adapt: AdaptSettings | None = None,
    progress: Callable[[str], None] | None = None,
) -> EvaluationResult:
    """Run each controller in closed loop on the same plant and track.

    Parameters
    ----------
    track
        The reference path (``adt.tracks.load_track``'s result).
    controllers
        Names among kinematic, kinematic-slip, graybox.
    sideslip_model
        The learned alpha = g(phi, omega, vx) the graybox MPC uses (a ``SideslipRuntime``);
        needed for graybox.
    settings
        The MPC's horizon, weights and bounds; default ``MpcSettings()``.
    plant_params
        The truck (Table I); the MPC's model uses ``plant_params.kinematic()``.
    feedback
        ``"truth"`` or a factory of a :class:`StateEstimator` (the EKF on simulated sensors).
    closed_loop
        The run's duration or laps, the plant's step [s] and the divergence limits; default
        ``ClosedLoopSettings()``.
    plant_factory
        ``plant_factory(params, dt)`` makes the plant; default the dynamic truck
        ``adt.vehicle.truck.DynamicTruck``.
    adapt
        The gray-box model learns while driving (:mod:`adt.evaluation.adapting_feedback`),
        from ``sideslip_model`` afresh in each run (needs a ``SideslipRuntime``).
    progress
        Gets one line per controller, with an estimate of the time left.

    Returns
    -------
    EvaluationResult
        Per controller: the metrics (lateral error max and mean [m], heading error [deg],
        solve times [ms]) and the run's log.

    Raises
    ------
    adt.errors.ConfigError
        For an unknown controller name, or graybox without a sideslip model.

    Examples
    --------
    >>> from adt.evaluation.comparison import evaluate
    >>> from adt.evaluation.settings import ClosedLoopSettings
    >>> from adt.tracks.files import load_track
    >>> res = evaluate(load_track("haul-road"), ["kinematic"],
    ...                closed_loop=ClosedLoopSettings(duration=6.0))
    >>> res.metrics["kinematic"].lat_err_max_m < 1.0  # m, on the straight start
    True
    """
    mpc_settings = settings or MpcSettings()
    cl = closed_loop or ClosedLoopSettings()
    params = plant_params or VehicleParams()
    make_plant = plant_factory or _default_plant
    names = list(dict.fromkeys(controllers))
    for n in names:
        if n not in CONTROLLERS:
            raise ConfigError(f"unknown controller '{n}': use {', '.join(CONTROLLERS)}")
    if "graybox" in names and sideslip_model is None:
        raise ConfigError("the graybox controller needs a sideslip model")
    metrics: dict[str, ControllerMetrics] = {}
    logs: dict[str, RunLog] = {}
    adapted: dict[str, Any] = {}
    adaptation: dict[str, AdaptationStats] = {}
    started = time.perf_counter()
    for k, n in enumerate(names):
        if progress is not None:
            spent = time.perf_counter() - started
            left = f", about {spent / k * (len(names) - k):.0f} s left" if k else ""
            progress(f"closed loop of {n} ({k + 1} of {len(names)}{left})")
        sideslip = sideslip_model
        estimator: StateEstimator = TruthFeedback() if feedback == "truth" else feedback()
        learner: AdaptingFeedback | None = None
        if adapt is not None and n == "graybox":
            from adt.sideslip import AdaptiveSideslip, SideslipRuntime

            if not isinstance(sideslip_model, SideslipRuntime):
                raise ConfigError("adaptation needs the sideslip runtime of a registered model")
            sideslip = AdaptiveSideslip(sideslip_model, adapt)
            learner = AdaptingFeedback(estimator, sideslip)
            estimator = learner
        model = make_model(n, mpc_settings, sideslip)  # type: ignore[arg-type]
        mpc = LtvMpc(params.kinematic(), model, mpc_settings)
        log = run_closed_loop(track, mpc, make_plant(params, cl.plant_dt), cl, estimator)
        logs[n] = log
        metrics[n] = compute_metrics(log, mpc_settings, _outside_domain(sideslip, log)
                                     if n == "graybox" else None)
        if learner is not None:
            adapted[n] = sideslip
            adaptation[n] = learner.stats
    return EvaluationResult(
        track=str(getattr(track, "name", "track")), metrics=metrics, logs=logs,
        settings=mpc_settings, closed_loop=cl,
        feedback=feedback if isinstance(feedback, str) else "custom",
        adapted=adapted, adaptation=adaptation,
    )

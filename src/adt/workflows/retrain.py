"""Retraining for a site: train a candidate, compare it with the incumbent, promote only if
it is better there, open loop and closed loop."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from adt.errors import ConfigError, ModelNotFoundError
from adt.evaluation import ClosedLoopSettings, evaluate
from adt.gp_training import (
    GpSettings,
    SideslipData,
    SideslipGP,
    SideslipSamples,
    Split,
    TrainResult,
    ValidationResult,
    calibrate_kernel,
    compact_variance,
    gather,
    split_rows,
    validate_samples,
)
from adt.registry import ModelVersion, Registry
from adt.sideslip import SideslipRuntime
from adt.vehicle import VehicleParams
from adt.workflows.registration import TrainedVersion, register_version, trained_version
from adt.workflows.retrain_gate import GateScores, gate
from adt.workflows.trust import quality_failures


class ClosedLoopScore(BaseModel):
    """The gray-box MPC's lateral error on the site's track [m]."""

    model_config = ConfigDict(frozen=True)

    lat_err_max_m: float
    lat_err_mean_m: float
    lat_err_rms_m: float
    completed: bool


class RetrainResult(BaseModel):
    """What ``adt retrain`` decided, with the figures behind it."""

    model_config = ConfigDict(frozen=True)

    version: str
    promoted: bool
    reason: str
    alias: str
    baseline: str | None
    metrics: dict[str, Any]


def site_alias(site: str) -> str:
    """The alias a site's promoted model carries: ``site-<name>``."""
    return f"site-{site}"


def incumbent_for(registry: Registry, site: str, ref: str | None) -> ModelVersion | None:
    """``ref`` if given, else the site's alias, else ``production``, else None."""
    if ref is not None:
        return registry.resolve(ref)
    for name in (site_alias(site), "production"):
        try:
            return registry.resolve(name)
        except ModelNotFoundError:
            continue
    return None


def closed_loop_score(
    runtime: SideslipRuntime, track: Any, params: VehicleParams, laps: float
) -> ClosedLoopScore:
    """Run the gray-box MPC with ``runtime`` on ``track`` (truth feedback)."""
    res = evaluate(track, ["graybox"], sideslip_model=runtime, plant_params=params,
                   closed_loop=ClosedLoopSettings(laps=laps))
    m = res.metrics["graybox"]
    return ClosedLoopScore(lat_err_max_m=m.lat_err_max_m, lat_err_mean_m=m.lat_err_mean_m,
                           lat_err_rms_m=m.lat_err_rms_m, completed=m.completed)


def concat_samples(a: SideslipSamples, b: SideslipSamples) -> SideslipSamples:
    """Rows of ``a`` then ``b`` (same label source), groups and dataset ids merged."""
    vy = None if a.vy is None or b.vy is None else np.concatenate([a.vy, b.vy])
    return SideslipSamples(
        z=np.concatenate([a.z, b.z]), alpha=np.concatenate([a.alpha, b.alpha]), vy=vy,
        t=np.concatenate([a.t, b.t]),
        group=np.concatenate([a.group, b.group + len(a.groups)]),
        groups=(*a.groups, *b.groups), label_source=a.label_source,
        dataset_ids=(*a.dataset_ids, *b.dataset_ids),
    )


class RetrainPlan(BaseModel):
    """A site's retraining up to its decision, by value (what a worker hands back): the
    figures, the decision, and the version to register (or the registered ``candidate``).
    :func:`finish_retrain` registers it and moves the alias, so the process that runs the
    sites can number their versions in the order the sites were given."""

    model_config = ConfigDict(frozen=True)

    site: str
    alias: str
    alias_before: int | None
    """where the alias pointed when the figures were made (the move is compare-and-set)"""
    baseline: str | None
    baseline_number: int | None
    promoted: bool
    reason: str
    metrics: dict[str, Any]
    trained: TrainedVersion | None = None
    candidate: str | None = None


def prepare_retrain(
    registry: Registry,
    site: str,
    data: Sequence[SideslipData],
    *,
    params: VehicleParams,
    track: Any,
    settings: GpSettings | None = None,
    from_ref: str | None = None,
    parent_data: Sequence[SideslipData] = (),
    margin_pct: float = 2.0,
    laps: float = 1.0,
    accept_quality_warnings: bool = False,
    candidate: str | None = None,
) -> RetrainPlan:
    """A site's retraining up to its decision; :func:`finish_retrain` then registers it.

    Train on the site's ``data`` (plus ``parent_data``), compare with the incumbent on the
    site's held-out segments (alpha MAE) and on its track (gray-box MPC lateral RMS error),
    and decide: promote only when the candidate beats the incumbent by ``margin_pct`` percent
    on both. Nothing is written (:func:`finish_retrain` registers the candidate in every case).
    Datasets whose quality failed are refused unless ``accept_quality_warnings``. With
    ``candidate`` (a registered version, such as a model adapted while driving, ``adt evaluate
    --adapt --register``) nothing is trained: that version goes through the same gate on the
    same held-out rows."""
    if not 0.0 <= margin_pct < 100.0:
        raise ConfigError(f"margin must be in [0, 100) %, got {margin_pct}")
    if candidate is not None and parent_data:
        raise ConfigError("a registered candidate is not trained: --with-parent-data does "
                          "not apply")
    accepted = quality_failures([*data, *parent_data], accept=accept_quality_warnings)
    s = settings or GpSettings()
    alias = site_alias(site)
    alias_before = registry.aliases().get(alias)
    incumbent = incumbent_for(registry, site, from_ref)
    site_samples = gather(list(data), s.labels)
    split = split_rows(site_samples, 0.25, s.seed)
    train, test = site_samples.take(split.train), site_samples.take(split.test)
    if parent_data:
        train = concat_samples(train, gather(list(parent_data), site_samples.label_source))
    cand = _candidate(registry, candidate, incumbent, s, train, test, split)
    cand_closed = closed_loop_score(cand.runtime, track, params, laps)
    metrics: dict[str, Any] = {
        "candidate": {**cand.open_loop.headline(), **cand_closed.model_dump()},
    }
    inc_scores = None
    if incumbent is not None:
        inc_runtime = SideslipRuntime.from_registry(registry, incumbent.name)
        inc_open = validate_samples(inc_runtime, test)
        inc_closed = closed_loop_score(inc_runtime, track, params, laps)
        metrics["incumbent"] = {**inc_open.headline(), **inc_closed.model_dump()}
        inc_scores = _gate_scores(inc_open, inc_closed)
    decision = gate(_gate_scores(cand.open_loop, cand_closed), inc_scores, margin_pct)
    promoted, reason = decision.promoted, decision.reason
    trained = None
    if cand.trained is not None:
        trained = trained_version(
            cand.trained, s, [d.id for d in [*data, *parent_data]], site=site,
            parent_version=incumbent.number if incumbent else None,
            extra={"retrain": {"promoted": promoted, "reason": reason,
                               "margin_pct": margin_pct,
                               "baseline": incumbent.name if incumbent else None,
                               "comparison": metrics},
                   **({"accepted_quality_warnings": accepted} if accepted else {})},
        )
    return RetrainPlan(site=site, alias=alias, alias_before=alias_before,
                       baseline=incumbent.name if incumbent else None,
                       baseline_number=incumbent.number if incumbent else None,
                       promoted=promoted, reason=reason, metrics=metrics, trained=trained,
                       candidate=cand.registered)


@dataclass(frozen=True)
class _Candidate:
    """The model the gate judges: its runtime and held-out figures, and either what training
    made of it (``trained``) or the registered version it is (``registered``)."""

    runtime: SideslipRuntime
    open_loop: ValidationResult
    trained: TrainResult | None = None
    registered: str | None = None


def _candidate(registry: Registry, ref: str | None, incumbent: ModelVersion | None,
               settings: GpSettings, train: SideslipSamples, test: SideslipSamples,
               split: Split) -> _Candidate:
    """The registered version ``ref``, or (``ref`` None) a model trained on ``train``."""
    if ref is not None:
        version = registry.resolve(ref)
        if incumbent is not None and version.number == incumbent.number:
            raise ConfigError(f"the candidate {version.name} is the incumbent itself")
        runtime = SideslipRuntime.from_registry(registry, version.name)
        return _Candidate(runtime, validate_samples(runtime, test), registered=version.name)
    model = SideslipGP(settings).fit_samples(train)
    # as adt train: the compact variance factor, the calibrated std
    kernel = calibrate_kernel(compact_variance(model.export(), train.z), test, train)
    runtime = kernel.runtime()
    open_loop = validate_samples(runtime, test)
    train_metrics = validate_samples(model.export().runtime(), train)
    return _Candidate(runtime, open_loop,
                      trained=TrainResult(model, kernel, train_metrics, open_loop, split))


def _gate_scores(open_loop: ValidationResult, closed: ClosedLoopScore) -> GateScores:
    return GateScores(open_loop.alpha_mae_deg, closed.lat_err_rms_m, closed.completed)


def finish_retrain(registry: Registry, plan: RetrainPlan, *, move_alias: bool = True,
                   who: str = "adt retrain") -> RetrainResult:
    """Register the plan's trained version (the one already registered for the same data and
    settings if there is one) and move ``site-<site>`` to it if the plan promotes it, unless
    the alias moved since the plan was made (compare-and-set). With ``move_alias`` False a
    candidate that passed stays where it is (the result says so); ``who`` goes into the
    alias history."""
    if plan.trained is not None:
        version = register_version(registry, plan.trained)
    elif plan.candidate is not None:  # a registered candidate: the decision is the alias move
        version = registry.resolve(plan.candidate)
    else:
        raise ConfigError(f"the retrain plan of site {plan.site} names no version")
    promoted, reason = plan.promoted, plan.reason
    if plan.baseline_number is not None and version.number == plan.baseline_number:
        promoted = False
        reason = (f"not promoted: the same data and settings gave {version.name}, which is "
                  f"already the incumbent")
    if promoted and not move_alias:
        promoted = False
        reason = f"{reason}; {plan.alias} is left as it is (the site's policy: promote = false)"
    if promoted:
        registry.set_alias(version.name, plan.alias, who=who, only_if_at=plan.alias_before)
    return RetrainResult(version=version.name, promoted=promoted, reason=reason,
                         alias=plan.alias, baseline=plan.baseline, metrics=plan.metrics)

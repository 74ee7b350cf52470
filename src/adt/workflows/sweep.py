"""``adt sweep``: the closed-loop evaluation of models x tracks x seeds x sites as one job, one
case per task on an executor (:mod:`adt.workflows.executor`), one table and one JSON.

A case is a plain function of a :class:`SweepCase` (the model's version name, the registry's
location, the track, the seed of the random track and of the sensors, the site); its
:class:`CaseResult` is the same on either executor. Model references are resolved once,
before the cases run, so a moving alias never splits a sweep between two versions.
"""

from __future__ import annotations

import itertools
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from adt.errors import ConfigError
from adt.workflows.executor import Executor, Outcome

#: Metrics of a case that do not depend on the machine (no timing): what must match bit for
#: bit between executors.
CASE_METRICS = ("lat_err_max_m", "lat_err_mean_m", "lat_err_rms_m", "lat_err_p95_m",
                "heading_err_max_deg", "completed", "diverged", "infeasible_steps",
                "fallback_steps", "out_of_domain_steps", "constraint_violations",
                "alpha_max_deg")


class SweepCase(BaseModel):
    """One closed-loop evaluation."""

    model_config = ConfigDict(frozen=True)

    model: str | None
    """a version name (``v3``), or None for white-box controllers only"""
    track: str
    seed: int = 0
    site: str = "default"
    registry: str | None = None
    sites_dir: str | None = None
    controllers: tuple[str, ...] = ("graybox",)
    feedback: Literal["truth", "ekf"] = "truth"
    laps: float = Field(1.0, gt=0)
    duration: float | None = Field(None, gt=0)


class CaseResult(BaseModel):
    """A case's metrics per controller (:data:`CASE_METRICS`) and its wall time [s]."""

    model_config = ConfigDict(frozen=True)

    case: SweepCase
    metrics: dict[str, dict[str, float | bool | int]]
    solve_ms_median: dict[str, float]
    wall_s: float


class SweepResult(BaseModel):
    """Every case's result (input order) and the failed cases with their reasons."""

    model_config = ConfigDict(frozen=True)

    results: list[CaseResult]
    failures: list[tuple[SweepCase, str]]
    executor: str
    workers: int
    wall_s: float

    def table(self) -> list[dict[str, Any]]:
        """One row per case and controller: what the terminal table and the JSON show."""
        rows = []
        for r in self.results:
            for ctrl, m in r.metrics.items():
                rows.append({"model": r.case.model, "track": r.case.track, "seed": r.case.seed,
                             "site": r.case.site, "controller": ctrl, **m,
                             "wall_s": r.wall_s})
        return rows

    def summary(self) -> dict[str, Any]:
        """Per model and controller: median and worst of the max lateral error [m]."""
        by: dict[tuple[str | None, str], list[float]] = {}
        for r in self.results:
            for ctrl, m in r.metrics.items():
                by.setdefault((r.case.model, ctrl), []).append(float(m["lat_err_max_m"]))
        return {f"{model or '-'}/{ctrl}": {"cases": len(v),
                                           "lat_err_max_m_median": statistics.median(v),
                                           "lat_err_max_m_worst": max(v)}
                for (model, ctrl), v in by.items()}


def plan_sweep(models: Sequence[str | None], tracks: Sequence[str], seeds: Sequence[int],
               sites: Sequence[str], **common: Any) -> list[SweepCase]:
    """The cases of models x tracks x seeds x sites (in that nesting order)."""
    if not models or not tracks or not seeds or not sites:
        raise ConfigError("a sweep needs at least one model, track, seed and site")
    return [SweepCase(model=m, track=t, seed=s, site=site, **common)
            for m, t, s, site in itertools.product(models, tracks, seeds, sites)]


def evaluate_case(case: SweepCase) -> CaseResult:
    """Run one case's closed loops (what a worker runs)."""
    from adt.evaluation import ClosedLoopSettings, EkfFeedback, evaluate
    from adt.pipeline import load_site
    from adt.sideslip import SideslipRuntime
    from adt.tracks import load_track

    t0 = time.perf_counter()
    params = load_site(case.site, Path(case.sites_dir) if case.sites_dir else None
                       ).vehicle_params()
    runtime = None
    if case.model is not None:
        if case.registry is None:
            raise ConfigError("a sweep case with a model needs the registry")
        runtime = SideslipRuntime.from_registry(case.registry, case.model)
    length = (case.duration or 600.0) * 5.5 + 100.0
    track = load_track(case.track, seed=case.seed, length=length)
    seed = case.seed
    feedback: Any = "truth" if case.feedback == "truth" else (
        lambda: EkfFeedback(params, seed=seed))
    res = evaluate(track, list(case.controllers), sideslip_model=runtime, plant_params=params,
                   feedback=feedback,
                   closed_loop=ClosedLoopSettings(laps=case.laps, duration=case.duration))
    return CaseResult(
        case=case,
        metrics={n: {k: getattr(m, k) for k in CASE_METRICS} for n, m in res.metrics.items()},
        solve_ms_median={n: m.solve_ms_median for n, m in res.metrics.items()},
        wall_s=round(time.perf_counter() - t0, 3),
    )


def resolve_models(refs: Sequence[str], registry: Any) -> list[str]:
    """Version names of ``refs`` (aliases resolved now, once)."""
    return list(dict.fromkeys(registry.resolve(r).name for r in refs))


def run_sweep(cases: Sequence[SweepCase], executor: Executor,
              on_done: Callable[[SweepCase, CaseResult | None, str | None], None] | None = None
              ) -> SweepResult:
    """Run every case on ``executor``; a failed case is listed with its reason."""
    t0 = time.perf_counter()

    def done(i: int, o: Outcome[Any]) -> None:
        if on_done:
            on_done(cases[i], o.value, o.failure.reason if o.failure else None)

    outs = executor.map(evaluate_case, list(cases), on_done=done)
    results = [o.value for o in outs if o.value is not None]
    failures = [(c, o.failure.reason) for c, o in zip(cases, outs, strict=True)
                if o.failure is not None]
    return SweepResult(results=results, failures=failures, executor=executor.name,
                       workers=executor.workers, wall_s=round(time.perf_counter() - t0, 3))

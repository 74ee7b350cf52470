"""``adt evaluate``: the three MPCs in closed loop on the dynamic truck, one track."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.table import Table
from rich.text import Text

from adt.cli._common import (
    Workspace,
    emit_json,
    help_summary,
    load_sideslip_model,
    settings_from,
    site_vehicle_params,
    stdout,
    track_stem,
)
from adt.cli._ranges import MAX_LAPS, MAX_SECONDS, MAX_SEED
from adt.cli._stages import Stages
from adt.cli._track_options import TRACK_HELP
from adt.errors import ConfigError
from adt.tracks import load_track

if TYPE_CHECKING:
    from adt.workflows import EvaluationOutcome, Feedback

_EXAMPLE = """
Example:

  adt evaluate --model production --track haul-road --out report/ --json
"""

_METRIC_KEYS = (
    "lat_err_max_m", "lat_err_mean_m", "lat_err_rms_m", "lat_err_p95_m", "heading_err_max_deg",
    "solve_ms_median", "solve_ms_p99", "qp_iterations_median", "qp_iterations_p99",
    "qp_iterations_max", "capped_steps", "capped_last_iterate_steps",
    "capped_shifted_plan_steps", "infeasible_steps", "fallback_steps",
    "out_of_domain_steps", "out_of_domain_share", "nan_state_steps", "constraint_violations",
    "omega_d_change_rms",
    "completed", "diverged", "alpha_max_deg", "realtime_factor",
)


def evaluate_command(
    track: Annotated[str, typer.Option(help=TRACK_HELP)]
    = "haul-road",
    model: Annotated[
        str | None, typer.Option(help="sideslip model for graybox: v3, 3 or an alias")
    ] = None,
    controllers: Annotated[
        str, typer.Option(help="comma-separated: kinematic,kinematic-slip,graybox")
    ] = "kinematic,kinematic-slip,graybox",
    feedback: Annotated[str, typer.Option(help="truth | ekf")] = "truth",
    linearisation: Annotated[
        str | None, typer.Option(help="trajectory | operating-point (default: trajectory)")
    ] = None,
    laps: Annotated[float, typer.Option(help="laps of a closed track", min=0.05,
                                        max=MAX_LAPS)] = 1.0,
    duration: Annotated[float | None, typer.Option(help="simulated seconds instead", min=0.1,
                                                    max=MAX_SECONDS)] = None,
    seed: Annotated[int, typer.Option(help="seed of a random track", min=0, max=MAX_SEED)] = 0,
    site: Annotated[str, typer.Option(help="site whose ground the plant drives on")]
    = "default",
    out: Annotated[Path | None, typer.Option(help="report folder")] = None,
    mcap: Annotated[Path | None, typer.Option(
        "--mcap", help="also record the closed loop as MCAP for Foxglove (reference, paths, "
        "horizons, errors)")] = None,
    home: Annotated[Path | None, typer.Option(help="workspace (ADT_HOME, ./.adt)")] = None,
    registry: Annotated[str | None, typer.Option(help="registry folder or http(s) URL")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no stage lines or table")] = False,
    adapt: Annotated[bool, typer.Option(
        "--adapt", help="the gray-box model learns while driving (from the estimator's alpha)"
    )] = False,
    register_adapted: Annotated[bool, typer.Option(
        "--register", help="with --adapt: register the adapted model as a new version"
    )] = False,
    qp_solver: Annotated[str | None, typer.Option(
        "--qp-solver",
        help="active-set | osqp: how each MPC step's QP is solved (MpcSettings.qp_solver): "
        "the exact active set on the condensed QP, or OSQP's ADMM on the sparse one; "
        "default active-set"
    )] = None,
    qp_max_iter: Annotated[int | None, typer.Option(
        "--qp-max-iter", min=10, max=1_000_000,
        help="iteration budget of one MPC step's QP (MpcSettings.osqp_max_iter, the "
        "solver's iterations; default 150 with trajectory linearisation, 4000 at the "
        "operating point)")] = None,
    step_budget_ms: Annotated[float | None, typer.Option(
        "--step-budget-ms", min=0.01, max=10_000,
        help="time budget of one MPC step's QP solve [ms]; at the cap the last iterate is "
        "used when its residuals are within MpcSettings.cap_residual_factor of the "
        "tolerances, else the shifted previous plan (default: iterations only)")] = None,
    cautious: Annotated[bool, typer.Option(
        "--cautious", help="the gray-box MPC adds the trusted share (MpcSettings."
        "cautious_trust, default half) of the model error it measures from the estimator's "
        "alpha"
    )] = False,
) -> None:
    """Run the kinematic, kinematic-slip and gray-box MPCs on the same truck and track."""
    from adt.controller import MpcSettings
    from adt.evaluation import REPORT_LEGEND, ClosedLoopSettings, check_report_dir
    from adt.workflows import EvaluationRequest, run_evaluation

    ws = Workspace.resolve(home, registry)
    stamp = time.strftime("%Y%m%dT%H%M%S")
    out_dir = out or ws.home / "runs" / f"evaluate-{track_stem(track)}-{stamp}"
    check_report_dir(out_dir)
    names = [c.strip() for c in controllers.split(",") if c.strip()]
    if not names:
        raise ConfigError("--controllers names none: give kinematic, kinematic-slip, graybox "
                          "(comma-separated)")
    if duration is not None and not math.isfinite(duration):
        raise ConfigError(f"--duration must be a finite number of seconds, got {duration}")
    if "graybox" in names and model is None:
        raise ConfigError("--model is needed for the graybox controller "
                          "(or leave graybox out of --controllers)")
    params = site_vehicle_params(site, ws)
    trk = load_track(track, seed=seed, length=(duration or 600.0) * 5.5 + 100.0)
    version_name, runtime = load_sideslip_model(ws, model) if model else (None, None)
    if cautious and "graybox" not in names:
        raise ConfigError("--cautious changes the graybox controller: add graybox to "
                          "--controllers")
    mpc = settings_from(
        MpcSettings, linearisation=linearisation.replace("-", "_") if linearisation else None,
        cautious=cautious or None, step_budget_ms=step_budget_ms,
        osqp_max_iter=qp_max_iter, qp_solver=qp_solver,
    )
    cl = settings_from(ClosedLoopSettings, laps=laps, duration=duration)
    request = EvaluationRequest(
        track=trk, controllers=tuple(names), plant_params=params,
        feedback=_feedback(feedback), mpc=mpc, closed_loop=cl, report_dir=out_dir, site=site,
        sideslip_model=runtime, model_version=version_name,
        adapt=_adapt_settings(adapt, register_adapted), register_adapted=register_adapted,
        open_registry=lambda: ws.open_registry(create=False), mcap=mcap,
    )
    with Stages("evaluate", enabled=not (quiet or json_out)) as stages:
        outcome = run_evaluation(request, progress=stages)
    result, report = outcome.result, outcome.report
    payload: dict[str, Any] = {
        "track": trk.name, "model": version_name, "feedback": feedback, "site": site,
        "linearisation": mpc.linearisation, "cautious": mpc.cautious,
        "qp_budget": {"solver": mpc.qp_solver, "max_iterations": mpc.iteration_cap,
                      "cold_max_iterations": mpc.cold_cap, "ms": mpc.step_budget_ms,
                      "cap_residual_factor": mpc.cap_residual_factor},
        "report": str(report),
        "wall_s": round(outcome.wall_s, 3),
        "mcap": str(mcap) if mcap is not None else None,
        "controllers": {
            n: {k: getattr(m, k) for k in _METRIC_KEYS} for n, m in result.metrics.items()
        },
    }
    payload.update(_adaptation_payload(outcome))
    if json_out:
        emit_json(payload)
    elif not quiet:
        stdout.print(_terminal_table(result), soft_wrap=False)
        stdout.print(REPORT_LEGEND, highlight=False, markup=False)
        for line in _adaptation_lines(payload):
            stdout.print(line, highlight=False, markup=False)
        stdout.print(f"report: {report}", highlight=False, markup=False)


def _adaptation_lines(payload: dict[str, Any]) -> list[str]:
    """What --adapt learnt (and registered), as text lines."""
    lines = []
    for name, a in payload.get("adaptation", {}).items():
        lines.append(f"adapted {name}: {a['labels_taken']} of {a['labels_seen']} labels learnt, "
                     f"{a['support_points']} support points added, "
                     f"{a['learn_s'] * 1e3:.0f} ms spent learning")
    if payload.get("adapted_version"):
        lines.append(f"registered the adapted model as {payload['adapted_version']}")
    elif "not_registered" in payload:
        lines.append(f"not registered: {payload['not_registered']}")
    return lines


def _terminal_table(result: Any) -> Table:
    """The summary as a rich table, units in the headers (printed as text, not markup)."""
    from adt.evaluation import SUMMARY_COLUMNS, summary_rows

    table = Table(title=f"closed loop on {result.track} ({result.feedback} feedback)")
    table.add_column("controller")
    for _, header, _ in SUMMARY_COLUMNS:
        table.add_column(Text(header), justify="right")
    for name, cells in summary_rows(result):
        table.add_row(name, *(Text(c) for c in cells))
    return table


def _adapt_settings(adapt: bool, register_adapted: bool) -> Any:
    if register_adapted and not adapt:
        raise ConfigError("--register saves an adapted model: give --adapt too")
    if not adapt:
        return None
    from adt.sideslip import AdaptSettings

    return AdaptSettings()


def _adaptation_payload(outcome: EvaluationOutcome) -> dict[str, Any]:
    """``adaptation`` (what was learnt) and, with --register, ``adapted_version`` (and
    ``not_registered`` with the reason when it was refused)."""
    if not outcome.result.adaptation:
        return {}
    out: dict[str, Any] = {"adaptation": outcome.adaptation()}
    reg = outcome.registration
    if reg is not None:
        out["adapted_version"] = reg.version
        if reg.version is None:
            out["not_registered"] = reg.not_registered
    return out


def _feedback(feedback: str) -> Feedback:
    if feedback not in ("truth", "ekf"):
        raise ConfigError(f"unknown feedback '{feedback}': use truth or ekf")
    return "truth" if feedback == "truth" else "ekf"


def register(app: typer.Typer) -> None:
    """Add ``adt evaluate``."""
    app.command(
        "evaluate", short_help=help_summary(evaluate_command.__doc__),
        help=(evaluate_command.__doc__ or "") + _EXAMPLE,
    )(evaluate_command)

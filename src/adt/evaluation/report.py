"""The evaluation report folder: metrics JSON, the paper's Figs. 8 and 9, paths, summary.

``write_report(result, out)`` writes

- ``metrics.json``: per controller the :class:`ControllerMetrics`, plus the settings;
- ``timeseries.json``: per controller t [s], s [m], lateral error [m] (the figures' data);
- ``lateral_error.png``: lateral error along the route for all controllers (Fig. 8);
- ``lateral_error_box.png``: box plot of the absolute lateral error (Fig. 9);
- ``paths.png``: the driven paths over the reference;
- ``summary.md``: a short table.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from adt.atomic import atomic_folder
from adt.controller import TrackLike
from adt.errors import ConfigError
from adt.evaluation.comparison import EvaluationResult

SUMMARY_COLUMNS = (
    ("lat_err_max_m", "max |e| [m]", "{:.2f}"),
    ("lat_err_mean_m", "mean |e| [m]", "{:.2f}"),
    ("lat_err_rms_m", "RMS e [m]", "{:.2f}"),
    ("lat_err_p95_m", "p95 |e| [m]", "{:.2f}"),
    ("heading_err_max_deg", "max heading err [deg]", "{:.1f}"),
    ("solve_ms_median", "step median [ms]", "{:.2f}"),
    ("solve_ms_p99", "step p99 [ms]", "{:.2f}"),
    ("qp_iterations", "QP iter", "{:.0f}/{:.0f}/{:.0f}"),
    ("capped", "capped", "{}/{}"),
    ("infeasible_steps", "infeasible", "{}"),
    ("fallback_steps", "fallback", "{}"),
    ("out_of_domain_steps", "out of domain", "{}"),
    ("out_of_domain_share", "outside domain [% of time]", "{:.1%}"),
    ("constraint_violations", "violations", "{}"),
    ("completed", "completed", "{}"),
)
"""(metric key, column header with its unit, format) of the summary table; a key in
:data:`COMBINED` stands for several metrics shown in one cell."""

COMBINED = {
    "qp_iterations": ("qp_iterations_median", "qp_iterations_p99", "qp_iterations_max"),
    "capped": ("capped_last_iterate_steps", "capped_shifted_plan_steps"),
}
"""Summary cells that show several metrics (formatted together, ``/`` between them)."""


def _cell(d: dict[str, Any], key: str, fmt: str) -> str:
    values = [d[k] for k in COMBINED.get(key, (key,))]
    if any(v is None or (isinstance(v, float) and not math.isfinite(v)) for v in values):
        return "-"
    return fmt.format(*values)

REPORT_LEGEND = (
    "e: signed lateral distance of the front axle from the reference path, positive left "
    "of it. QP iter: OSQP's iterations per MPC call, median/p99/max; capped: calls whose "
    "QP stopped at its iteration or time budget that used its last iterate (residuals "
    "within MpcSettings.cap_residual_factor of the tolerances) / the shifted previous "
    "plan; infeasible: MPC calls "
    "whose QP ended neither solved nor at the cap (the shifted previous plan was used); "
    "fallback: calls that sent no plan of their own (infeasible, at cap with the shifted "
    "plan, non-finite feedback: a safe command was sent); "
    "out of domain: gray-box calls with a sideslip query outside the model's training box "
    "(clamped to its edge); outside domain: the share of the drive's time with the truck's "
    "(phi, omega, vx) outside the model's training domain (its box and the stored distance "
    "to its support points; for an adapted model, the domain at the end of the run; - for "
    "a controller without a model); violations: plant samples "
    "with |phi| above the bound (0.5 deg tolerance) plus commands outside the input bounds."
)


def summary_rows(result: EvaluationResult) -> list[tuple[str, list[str]]]:
    """(controller, formatted cells) per controller, in :data:`SUMMARY_COLUMNS` order."""
    rows = []
    for name, m in result.metrics.items():
        d = m.model_dump()
        rows.append((name, [_cell(d, k, fmt) for k, _, fmt in SUMMARY_COLUMNS]))
    return rows


def summary_table(result: EvaluationResult) -> str:
    """The metrics as a Markdown table (one row per controller; ``|`` in headers escaped)."""
    head = "| controller | " + " | ".join(c[1].replace("|", "\\|") for c in SUMMARY_COLUMNS)
    sep = "| --- " * (len(SUMMARY_COLUMNS) + 1) + "|"
    rows = [head + " |", sep]
    rows += [f"| {name} | " + " | ".join(cells) + " |" for name, cells in summary_rows(result)]
    return "\n".join(rows)


def _finite(obj: Any) -> Any:
    """``obj`` with every NaN or infinity replaced by None (valid JSON)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _finite(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


REPORT_MARKER = ".adt-report"


def check_report_dir(out: Path) -> Path:
    """``out`` resolved, if a report may be written there: a new folder, an empty one, or an
    older adt report (which it replaces). Anything else raises :class:`ConfigError`."""
    final = Path(out).resolve()
    if final.exists():
        if not final.is_dir():
            raise ConfigError(f"{final}: exists and is not a folder")
        if any(final.iterdir()) and not (final / REPORT_MARKER).exists():
            raise ConfigError(f"{final}: folder is not empty and holds no adt report; "
                              "give a new or empty folder")
    return final


def write_report(result: EvaluationResult, out: Path, track: TrackLike | None = None) -> Path:
    """Write the report folder ``out`` atomically (built beside it, then renamed into place,
    replacing an older adt report there, never other files); returns it."""
    final = check_report_dir(out)
    with atomic_folder(final, replace=True) as work:
        _write_report_files(result, work, track)
        (work / REPORT_MARKER).write_text("written by adt evaluate\n")
    return final


def _write_report_files(result: EvaluationResult, out: Path, track: TrackLike | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    payload = {
        "track": result.track,
        "feedback": result.feedback,
        "controllers": {k: m.model_dump() for k, m in result.metrics.items()},
        "mpc_settings": result.settings.model_dump(),
        "closed_loop_settings": result.closed_loop.model_dump(),
    }
    (out / "metrics.json").write_text(json.dumps(_finite(payload), indent=2) + "\n")
    series = {
        k: {"t": log.t, "s": log.s, "lateral_error": log.lateral_error}
        for k, log in result.logs.items()
    }
    (out / "timeseries.json").write_text(json.dumps(_finite(series)) + "\n")

    names = list(result.logs)
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for k in names:
        log = result.logs[k]
        ax.plot(log.s, log.lateral_error, label=k, lw=1.0)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("arc length s [m]")
    ax.set_ylabel("lateral error [m]\n(positive: left of the path)")
    ax.set_title(f"Lateral error of the front axle, {result.track} ({result.feedback} feedback)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "lateral_error.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 3.5))
    data = [np.abs(np.asarray(result.logs[k].lateral_error)) for k in names]
    ax.boxplot(data, tick_labels=names, flierprops={
        "marker": ".", "markersize": 2, "alpha": 0.3, "markeredgecolor": "none"})
    ax.set_ylabel("|lateral error| [m]")
    ax.set_title(f"Absolute lateral error, {result.track}")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(out / "lateral_error_box.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 7))
    if track is not None:
        ax.plot(track.x, track.y, "k--", lw=1.0, label="reference")
    for k in names:
        st = np.asarray(result.logs[k].state).reshape(-1, 6)
        ax.plot(st[:, 0], st[:, 1], lw=1.0, label=k)
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(f"Driven paths of the front axle, {result.track}")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "paths.png", dpi=120, bbox_inches="tight")
    plt.close(fig)

    lines = [
        f"# Closed-loop evaluation: {result.track}",
        "",
        f"Feedback: {result.feedback}; linearisation: {result.settings.linearisation}; "
        f"kinematic-slip hold: {result.settings.slip_hold}; Ts = {result.settings.Ts} s, "
        f"N = {result.settings.N}.",
        "",
        summary_table(result),
        "",
        REPORT_LEGEND,
        "",
        "Figures: `lateral_error.png` (Fig. 8), `lateral_error_box.png` (Fig. 9), `paths.png`.",
        "",
    ]
    (out / "summary.md").write_text("\n".join(lines))

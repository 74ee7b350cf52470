"""``adt demo``: the whole chain on built-in defaults, from nothing, in minutes."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table
from rich.text import Text

from adt.cli._common import JsonOption, Workspace, emit_json, help_summary, stdout
from adt.cli._ranges import MAX_SECONDS, MAX_SEED
from adt.cli._stages import Stages

_EXAMPLE = """
Example:

  adt demo --home /tmp/adt-demo
"""


def _fmt(value: float | bool | None, digits: int = 2) -> str:
    return "-" if value is None else f"{float(value):.{digits}f}"


def demo(
    haul_seconds: Annotated[float, typer.Option(help="seconds driven on haul-road", min=60,
                                                            max=MAX_SECONDS)]
    = 300.0,
    test_seconds: Annotated[float, typer.Option(help="seconds driven on test", min=20,
                                                            max=MAX_SECONDS)] = 200.0,
    seed: Annotated[int, typer.Option(help="seed of the drives", min=0, max=MAX_SEED)] = 0,
    home: Annotated[Path | None, typer.Option(help="workspace (ADT_HOME, ./.adt)")] = None,
    json_out: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no stage lines")] = False,
) -> None:
    """Simulate, ingest, train, validate and evaluate on built-in data; print the results.

    Everything goes under <home>/demo, with its own registry.
    """
    from adt.workflows import run_demo

    root = Workspace.resolve(home).home / "demo"
    t0 = time.perf_counter()
    with Stages("demo", enabled=not (quiet or json_out)) as stages:
        res = run_demo(root, haul_seconds, test_seconds, seed, say=stages)
    wall = time.perf_counter() - t0
    if json_out:
        emit_json({"report": str(res.report), "version": res.version,
                   "open_loop": res.open_loop, "controllers": res.controllers,
                   "wall_s": round(wall, 1)})
        return
    table = Table(title=f"adt demo ({wall:.0f} s): sideslip model {res.version}")
    for col in ("", "alpha MAE [deg]", "alpha max [deg]", "v_y err mean [%]",
                "v_y err max [%]"):
        table.add_column(Text(col), justify="right" if col else "left")  # [deg]: not markup
    for name, m in res.open_loop.items():
        table.add_row(f"GP on {name}", *(_fmt(m.get(k)) for k in (
            "alpha_mae_deg", "alpha_max_deg", "vy_err_mean_pct", "vy_err_max_pct")))
    test = res.open_loop["test"]
    table.add_row("alpha = 0 on test", _fmt(test.get("zero_alpha_mae_deg")), "",
                  _fmt(test.get("zero_vy_err_mean_pct"), 0), "")
    mpc = Table(title="MPC on haul-road (dynamic truck, one lap)")
    for col in ("controller", "lat err max [m]", "lat err mean [m]", "lat err RMS [m]",
                "solve median [ms]"):
        mpc.add_column(Text(col), justify="left" if col == "controller" else "right")
    for name, c in res.controllers.items():
        mpc.add_row(name, _fmt(c["lat_err_max_m"]), _fmt(c["lat_err_mean_m"], 3),
                    _fmt(c["lat_err_rms_m"], 3), _fmt(c["solve_ms_median"]))
    stdout.print(table)
    stdout.print(mpc)
    stdout.print(f"report: {res.report}", highlight=False, markup=False)


def register(app: typer.Typer) -> None:
    """Add ``adt demo``."""
    app.command(
        short_help=help_summary(demo.__doc__),
        help=(demo.__doc__ or "") + _EXAMPLE,
    )(demo)

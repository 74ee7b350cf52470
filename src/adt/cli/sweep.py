"""``adt sweep``: closed-loop evaluations of models x tracks x seeds x sites as one job."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn
from rich.table import Table
from rich.text import Text

from adt.atomic import write_atomic
from adt.cli import _executor_options as ex
from adt.cli._common import JsonOption, Workspace, emit_json, help_summary, stderr, stdout
from adt.cli._ranges import MAX_JOBS, MAX_LAPS, MAX_SECONDS, MAX_SEED
from adt.cli._track_options import TRACK_HELP
from adt.errors import AdtError, ConfigError

_EXAMPLE = """
Example:

  adt sweep --model v3 --model production --track haul-road --track test --seed 0 --seed 1
            --site default --site soft-ground --executor ray --out sweep.json
"""


def sweep_command(
    model: Annotated[list[str], typer.Option(help="model for graybox: v3, 3 or an alias "
                                             "(repeat)")] = [],  # noqa: B006 - typer's list
    track: Annotated[list[str], typer.Option(help=f"{TRACK_HELP} (repeat)")]
    = ["haul-road"],  # noqa: B006
    seed: Annotated[list[int], typer.Option(help="seed of a random track and of the sensors "
                                            "(repeat)", min=0, max=MAX_SEED)] = [0],  # noqa: B006
    site: Annotated[list[str], typer.Option(help="site whose ground the plant drives on "
                                            "(repeat)")] = ["default"],  # noqa: B006
    controllers: Annotated[str, typer.Option(
        help="comma-separated: kinematic,kinematic-slip,graybox")] = "graybox",
    feedback: Annotated[str, typer.Option(help="truth | ekf")] = "truth",
    laps: Annotated[float, typer.Option(help="laps of a closed track", min=0.05,
                                        max=MAX_LAPS)] = 1.0,
    duration: Annotated[float | None, typer.Option(help="simulated seconds instead", min=1.0,
                                                    max=MAX_SECONDS)]
    = None,
    jobs: Annotated[int | None, typer.Option(
        help="cases in parallel (default: 1 locally, every CPU on Ray)", min=1,
        max=MAX_JOBS)] = None,
    executor: ex.Executor = "local",
    ray_address: ex.RayAddress = None,
    out: Annotated[Path | None, typer.Option(help="also write the JSON to this file")] = None,
    home: Annotated[Path | None, typer.Option(help="workspace (ADT_HOME, ./.adt)")] = None,
    registry: Annotated[str | None, typer.Option(help="registry folder or http(s) URL")] = None,
    json_out: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress bar or table")] = False,
) -> None:
    """Evaluate several models x tracks x seeds x sites in closed loop: one table, one JSON."""
    from adt.workflows import executor_for, plan_sweep, resolve_models, run_sweep

    if feedback not in ("truth", "ekf"):
        raise ConfigError(f"unknown feedback '{feedback}': use truth or ekf")
    names = tuple(c.strip() for c in controllers.split(",") if c.strip())
    if not names:
        raise ConfigError("--controllers names none")
    ws = Workspace.resolve(home, registry)
    reg_loc = str(ws.registry if ws.registry_is_url else Path(ws.registry).resolve())
    if "graybox" in names:
        if not model:
            raise ConfigError("--model is needed for the graybox controller "
                              "(or leave graybox out of --controllers)")
        models: list[str | None] = list(resolve_models(model, ws.open_registry(create=False)))
    else:
        models = [None]
    cases = plan_sweep(models, track, seed, site, registry=reg_loc,
                       sites_dir=str((ws.home / "sites").resolve()), controllers=names,
                       feedback=feedback, laps=laps, duration=duration)
    with Progress(
        TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.description}"),
        console=stderr, disable=json_out or quiet, transient=True,
    ) as bar:
        task = bar.add_task("", total=len(cases))

        def step(case: Any, _res: Any, err: str | None) -> None:
            what = f"{case.model or '-'} {case.track} seed {case.seed} {case.site}"
            bar.update(task, advance=1, description=what + (" failed" if err else ""))

        with executor_for(executor, jobs=jobs, ray_address=ray_address) as pool:
            result = run_sweep(cases, pool, on_done=step)
    payload: dict[str, Any] = {
        "executor": result.executor, "workers": result.workers, "wall_s": result.wall_s,
        "cases": len(cases), "rows": result.table(), "summary": result.summary(),
        "failures": [{**c.model_dump(include={"model", "track", "seed", "site"}),
                      "reason": why} for c, why in result.failures],
    }
    if out is not None:
        write_atomic(out, (json.dumps(payload, indent=2) + "\n").encode("utf-8"))
    for f in payload["failures"]:
        stderr.print(f"failed: {f['model']} {f['track']} seed {f['seed']} {f['site']}: "
                     f"{f['reason']}", highlight=False, markup=False, soft_wrap=True)
    if result.failures and not result.results:
        raise AdtError(f"every case failed ({len(cases)}); first: {result.failures[0][1]}",
                       details={"failures": payload["failures"]})
    if json_out:
        emit_json(payload)
    elif not quiet:
        stdout.print(_table(payload), soft_wrap=False)
        stdout.print(f"{len(cases)} case(s) on {result.executor} ({result.workers} worker(s)) "
                     f"in {result.wall_s:.1f} s, {len(result.failures)} failed"
                     + (f"; JSON: {out}" if out else ""), highlight=False)


def _table(payload: dict[str, Any]) -> Table:
    table = Table(title="closed-loop sweep")
    for col in ("model", "track", "seed", "site", "controller"):
        table.add_column(col)
    for header in ("max |e| [m]", "mean |e| [m]", "RMS e [m]", "completed", "wall [s]"):
        table.add_column(Text(header), justify="right")
    for r in payload["rows"]:
        table.add_row(str(r["model"] or "-"), r["track"], str(r["seed"]), r["site"],
                      r["controller"], f"{r['lat_err_max_m']:.3f}", f"{r['lat_err_mean_m']:.3f}",
                      f"{r['lat_err_rms_m']:.3f}", "yes" if r["completed"] else "no",
                      f"{r['wall_s']:.1f}")
    return table


def register(app: typer.Typer) -> None:
    """Add ``adt sweep``."""
    app.command(
        name="sweep", short_help=help_summary(sweep_command.__doc__),
        help=(sweep_command.__doc__ or "") + _EXAMPLE,
    )(sweep_command)

"""``adt retrain``: a candidate for a site, promoted only when it is better there."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from adt.cli import _executor_options as ex
from adt.cli import _gp_options as gp
from adt.cli._common import (
    CreateRegistry,
    JsonOption,
    Workspace,
    emit_json,
    help_summary,
    resolve_datasets,
    settings_from,
    stderr,
    stdout,
)
from adt.cli._ranges import MAX_JOBS, MAX_LAPS
from adt.cli._stages import Stages
from adt.cli._track_options import TRACK_HELP
from adt.errors import ConfigError

_EXAMPLE = """
Example:

  adt retrain --site soft-ground --data .adt/datasets/ds-5c6d... --margin 2 --json
  adt retrain --site quarry-a --site quarry-b --data ds-1... ds-2... --executor ray
"""


def retrain_command(
    site: Annotated[list[str], typer.Option(
        help="site name (<home>/sites/NAME.toml or built in); repeat for several sites, each "
        "retrained on the --data ingested for it")],
    data: Annotated[list[str], typer.Option("--data", help="the site's dataset(s) (repeat)")],
    candidate: Annotated[str | None, typer.Option(
        "--candidate", help="gate this registered version (e.g. one adapted while driving) "
        "instead of training one")] = None,
    from_ref: Annotated[
        str | None, typer.Option("--from", help="incumbent (default: site-NAME, production)")
    ] = None,
    margin: Annotated[
        float, typer.Option(help="required improvement on both checks [%]", min=0.0, max=100.0)
    ] = 2.0,
    with_parent_data: Annotated[
        bool, typer.Option("--with-parent-data", help="also train on the incumbent's datasets")
    ] = False,
    track: Annotated[
        str, typer.Option(help=f"the site's track for the closed-loop check: {TRACK_HELP}")
    ] = "haul-road",
    laps: Annotated[float, typer.Option(help="laps of the closed-loop check", min=0.05,
                                               max=MAX_LAPS)] = 1.0,
    accept_quality_warnings: Annotated[bool, typer.Option(
        "--accept-quality-warnings",
        help="train on datasets whose quality checks failed (recorded in the model)")] = False,
    hyperparameters: gp.Hyperparameters = None,
    method: gp.Method = None,
    max_points: gp.MaxPoints = None,
    labels: gp.Labels = None,
    sideslip_lag: gp.SideslipLag = None,
    home: Annotated[Path | None, typer.Option(help="workspace (ADT_HOME, ./.adt)")] = None,
    registry: Annotated[str | None, typer.Option(help="registry folder or http(s) URL")] = None,
    create: CreateRegistry = False,
    json_out: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress output")] = False,
    jobs: Annotated[int | None, typer.Option(
        help="sites in parallel (default: 1 locally, every CPU on Ray)", min=1,
        max=MAX_JOBS)] = None,
    executor: ex.Executor = "local",
    ray_address: ex.RayAddress = None,
) -> None:
    """Train a candidate on a site's data, compare it with the site's model (held-out
    alpha error and closed-loop lateral error), register it, promote it only if better."""
    from adt.gp_training import GpSettings
    from adt.registry import validate_alias
    from adt.workflows import (
        SiteRetrainTask,
        data_by_site,
        executor_for,
        retrain_sites,
        site_alias,
        site_failure,
    )

    ws = Workspace.resolve(home, registry)
    ws.check_registry(create=create)
    for name in site:
        validate_alias(site_alias(name))
    if candidate is not None and len(site) != 1:
        raise ConfigError("--candidate gates one version for one site: give one --site")
    done_word = "gated" if candidate is not None else "registered"
    settings = settings_from(
        GpSettings, hyperparameters=hyperparameters, method=method, max_points=max_points,
        labels=labels, sideslip_lag_s=sideslip_lag)
    folders = [str(Path(d.path).resolve()) for d in resolve_datasets(data, ws.home)]
    reg = ws.registry if ws.registry_is_url else Path(ws.registry).resolve()
    home_dir = ws.home.resolve()  # workers may start elsewhere: absolute paths
    tasks = [
        SiteRetrainTask(
            site=name, data=ds, registry=str(reg), sites_dir=str(home_dir / "sites"),
            datasets_dir=str(home_dir / "datasets"), settings=settings, from_ref=from_ref,
            with_parent_data=with_parent_data, margin_pct=margin, track=track, laps=laps,
            accept_quality_warnings=accept_quality_warnings, candidate=candidate)
        for name, ds in data_by_site(site, folders).items()]
    def done(o: Any) -> None:
        stages(f"{o.site}: " + (f"{o.result.version} {done_word}, "
                                + ("promoted" if o.result.promoted else "not promoted")
                                if o.result is not None else f"failed ({o.error})"))

    with Stages("retrain", enabled=not (quiet or json_out)) as stages:
        stages(("validating and closing the loop for " if candidate is not None
                else "training, validating and closing the loop for ") + f"{', '.join(site)} "
               f"({executor} executor)")
        with executor_for(executor, jobs=jobs, ray_address=ray_address) as pool:
            outcomes = retrain_sites(tasks, pool, on_done=done)
    failure = site_failure(outcomes)
    if len(outcomes) == 1 and failure is not None:
        raise failure
    if not (json_out or quiet):
        for o in outcomes:
            prefix = f"{o.site}: " if len(outcomes) > 1 else ""
            if o.result is not None:
                stdout.print(f"{prefix}{o.result.version} {done_word}; {o.result.reason}",
                             highlight=False)
            else:
                stderr.print(f"{prefix}failed: {o.error}", highlight=False, markup=False)
    if failure is not None:
        raise failure
    if json_out:
        emit_json(outcomes[0].result.model_dump() if len(outcomes) == 1 and outcomes[0].result
                  else {"sites": [{"site": o.site, **(o.result.model_dump() if o.result
                                                      else {"error": o.error})}
                                  for o in outcomes]})


def register(app: typer.Typer) -> None:
    """Add ``adt retrain``."""
    app.command(
        "retrain", short_help=help_summary(retrain_command.__doc__),
        help=(retrain_command.__doc__ or "") + _EXAMPLE,
    )(retrain_command)

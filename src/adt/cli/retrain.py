"""``adt retrain``: a candidate for a site, promoted only when it is better there."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from adt.cli import _gp_options as gp
from adt.cli._common import (
    Workspace,
    emit_json,
    resolve_datasets,
    settings_from,
    stderr,
    stdout,
)
from adt.cli._common import first_line as _first_line

_EXAMPLE = """
Example:

  adt retrain --site soft-ground --data .adt/datasets/ds-5c6d... --margin 2 --json
"""


def retrain_command(
    site: Annotated[str, typer.Option(help="site name (<home>/sites/NAME.toml or built in)")],
    data: Annotated[list[str], typer.Option("--data", help="the site's dataset(s) (repeat)")],
    from_ref: Annotated[
        str | None, typer.Option("--from", help="incumbent (default: site-NAME, production)")
    ] = None,
    margin: Annotated[
        float, typer.Option(help="required improvement on both checks [%]", min=0.0, max=100.0)
    ] = 2.0,
    with_parent_data: Annotated[
        bool, typer.Option("--with-parent-data", help="also train on the incumbent's datasets")
    ] = False,
    track: Annotated[str, typer.Option(help="the site's track for the closed-loop check")]
    = "haul-road",
    laps: Annotated[float, typer.Option(help="laps of the closed-loop check", min=0.05)] = 1.0,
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
    json_out: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress output")] = False,
) -> None:
    """Train a candidate on a site's data, compare it with the site's model (held-out
    alpha error and closed-loop lateral error), register it, promote it only if better."""
    from adt.gp_training.settings import GpSettings
    from adt.pipeline.site import load_site
    from adt.registry import Registry, validate_alias
    from adt.vehicle.tracks import load_track
    from adt.workflows.retrain import incumbent_for, retrain, site_alias

    ws = Workspace.resolve(home, registry)
    validate_alias(site_alias(site))
    cfg = load_site(site, ws.home / "sites")
    settings = settings_from(
        GpSettings, hyperparameters=hyperparameters, method=method, max_points=max_points,
        labels=labels, sideslip_lag_s=sideslip_lag)
    datasets = resolve_datasets(data, ws.home)
    reg = Registry(ws.registry)
    parent = []
    if with_parent_data:
        inc = incumbent_for(reg, site, from_ref)
        if inc is not None:
            parent = resolve_datasets(inc.metadata.dataset_ids, ws.home)
    status = stderr.status("retraining") if not (quiet or json_out) else None
    if status is not None:
        status.start()
    try:
        result = retrain(reg, site, datasets, params=cfg.vehicle_params(),
                         track=load_track(track), settings=settings, from_ref=from_ref,
                         parent_data=parent, margin_pct=margin, laps=laps,
                         accept_quality_warnings=accept_quality_warnings)
    finally:
        if status is not None:
            status.stop()
    if json_out:
        emit_json(result.model_dump())
    elif not quiet:
        stdout.print(f"{result.version} registered; {result.reason}", highlight=False)


def register(app: typer.Typer) -> None:
    """Add ``adt retrain``."""
    app.command(
        "retrain", short_help=_first_line(retrain_command.__doc__),
        help=(retrain_command.__doc__ or "") + _EXAMPLE,
    )(retrain_command)

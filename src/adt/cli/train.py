"""``adt train``: fit the sideslip GP, validate it, register it."""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from adt.cli import _gp_options as gp
from adt.cli._common import (
    CreateRegistry,
    JsonOption,
    Workspace,
    emit_json,
    help_summary,
    print_metrics,
    resolve_datasets,
    settings_from,
)
from adt.cli._stages import Stages

_EXAMPLE = """
Example:

  adt train --data .adt/datasets/ds-1a2b3c --alias production --json
"""


def train(
    data: Annotated[list[str], typer.Option("--data", help="dataset folder or id (repeat)")],
    hyperparameters: gp.Hyperparameters = None,
    method: gp.Method = None,
    max_points: gp.MaxPoints = None,
    labels: gp.Labels = None,
    sideslip_lag: gp.SideslipLag = None,
    validate_on: Annotated[
        list[str] | None, typer.Option("--validate-on", help="validate on these datasets")
    ] = None,
    alias: Annotated[str | None, typer.Option(help="point this alias at the new version")] = None,
    site: Annotated[str | None, typer.Option(help="site the model is for")] = None,
    description: Annotated[str, typer.Option(help="what the model is for")] = "",
    tag: Annotated[list[str] | None, typer.Option(
        "--tag", help="a label NAME=VALUE for the model (repeat)")] = None,
    accept_quality_warnings: Annotated[bool, typer.Option(
        "--accept-quality-warnings",
        help="train on datasets whose quality checks failed (recorded in the model)")] = False,
    home: Annotated[Path | None, typer.Option(help="workspace (ADT_HOME, ./.adt)")] = None,
    registry: Annotated[str | None, typer.Option(help="registry folder or http(s) URL")] = None,
    create: CreateRegistry = False,
    json_out: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no stage lines or table")] = False,
) -> None:
    """Fit alpha = g(phi, omega, vx), validate on held-out segments, register a version."""
    from adt.gp_training import GpSettings
    from adt.registry import open_registry, validate_alias
    from adt.workflows import train_and_register

    ws = Workspace.resolve(home, registry)
    ws.check_registry(create=create)
    if alias is not None:
        validate_alias(alias)
    settings = settings_from(
        GpSettings, hyperparameters=hyperparameters, method=method, max_points=max_points,
        labels=labels, sideslip_lag_s=sideslip_lag,
    )
    datasets = resolve_datasets(data, ws.home)
    held_out = resolve_datasets(validate_on, ws.home) if validate_on else None
    reg = open_registry(ws.registry)
    plots = ws.home / "runs" / f"train-{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}"
    with Stages("train", enabled=not (quiet or json_out)) as stages, \
            _removed_on_failure(plots):
        version, result = train_and_register(reg, datasets, settings, validate_on=held_out,
                                             plot_dir=plots, alias=alias, site=site,
                                             accept_quality_warnings=accept_quality_warnings,
                                             description=description, tags=_tags(tag or []),
                                             progress=stages)
    metrics = result.test_metrics.headline()
    if json_out:
        emit_json({"version": version.name, "alias": alias, "metrics": metrics,
                   "train_metrics": result.train_metrics.headline(),
                   "labels": result.test_metrics.label_source,
                   "calibration": result.kernel.metadata.get("calibration"),
                   "plots": result.test_metrics.plots})
        return
    if not quiet:
        print_metrics(f"{version.name} registered in {ws.registry}", metrics)


def _tags(values: list[str]) -> dict[str, str]:
    """``NAME=VALUE`` options as a dict; anything else is a usage error."""
    from adt.errors import ConfigError

    out = {}
    for value in values:
        name, sep, text = value.partition("=")
        if not sep or not name.strip():
            raise ConfigError(f"--tag {value!r}: write NAME=VALUE")
        out[name.strip()] = text.strip()
    return out


@contextmanager
def _removed_on_failure(folder: Path) -> Iterator[None]:
    """Remove this run's plot folder if training fails or is interrupted."""
    try:
        yield
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise


def register(app: typer.Typer) -> None:
    """Add ``adt train``."""
    app.command(
        short_help=help_summary(train.__doc__),
        help=(train.__doc__ or "") + _EXAMPLE,
    )(train)

"""``adt datasets``: the datasets of a workspace."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from adt.cli._common import JsonOption, Workspace, report_verification

datasets_app = typer.Typer(
    rich_markup_mode=None,
    name="datasets", help="The datasets of a workspace.\n\nExample: adt datasets verify",
    no_args_is_help=True,
)


@datasets_app.command("verify")
def verify(
    json_out: JsonOption = False,
    home: Annotated[Path | None, typer.Option(help="workspace (ADT_HOME, ./.adt)")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="print nothing but --json")] = False,
) -> None:
    """Check every dataset under <home>/datasets: metadata, id, the data file's sha256, and
    every field of metadata.json against the data (rows, time span, columns, units, segment
    table, per-file quality; exit 2 on a problem). Stale temporary folders of killed runs are
    removed.

    Example: adt datasets verify --json
    """
    from adt.atomic import remove_stale_temp_folders
    from adt.pipeline import verify_dataset

    root = Workspace.resolve(home).home / "datasets"
    folders = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")
                     ) if root.is_dir() else []
    if root.is_dir():
        remove_stale_temp_folders(root)
    problems = [line for folder in folders for line in verify_dataset(folder)]
    report_verification("datasets", len(folders), problems, json_out=json_out, quiet=quiet)


def register(app: typer.Typer) -> None:
    """Add the ``datasets`` command group to the app."""
    app.add_typer(datasets_app, name="datasets")

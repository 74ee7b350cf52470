"""`adt registry`: the registry folder's garbage, backups and restores."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from adt.cli._common import JsonOption, Workspace, emit_json, stderr, stdout
from adt.errors import ConfigError

registry_app = typer.Typer(
    rich_markup_mode=None,
    name="registry",
    help="The registry folder: its garbage, a verified backup, a restore.\n\nExample: adt "
    "registry backup /backups/registry-2027-01-31",
    no_args_is_help=True,
)

HomeOption = Annotated[
    Path | None, typer.Option("--home", help="Workspace folder (default $ADT_HOME or ./.adt).")
]
FolderOption = Annotated[
    str | None, typer.Option("--registry", help="Registry folder (default $ADT_REGISTRY or "
                             "<home>/registry; a served registry is kept where it is served)")]


def _folder(home: Path | None, registry: str | None) -> Path:
    ws = Workspace.resolve(home, registry)
    ws.check_location()
    if not isinstance(ws.registry, Path):
        raise ConfigError(f"{ws.registry}: adt registry works on a registry folder, not a URL "
                          "(run it where the server keeps its folder)")
    return ws.registry


def _copy_json(copy: Any) -> dict[str, Any]:
    return {"path": str(copy.path), "versions": copy.versions, "aliases": copy.aliases,
            "objects": copy.objects, "bytes": copy.bytes,
            "schema_version": copy.schema_version}


@registry_app.command("gc")
def gc(
    apply: Annotated[bool, typer.Option(
        "--apply", help="remove them (default: a dry run that only lists them)")] = False,
    older_than: Annotated[float, typer.Option(
        help="only files older than this [s] (a registration in progress keeps its objects)",
        min=0.0, max=10 * 365 * 86_400.0)] = 3600.0,
    json_out: JsonOption = False,
    home: HomeOption = None,
    registry: FolderOption = None,
) -> None:
    """List the registry's garbage: objects no version refers to and temporary files of
    writers that died; with --apply remove them. `adt serve --service` does this at start.

    Example: adt registry gc --apply
    """
    from adt.registry import LocalRegistry, garbage

    found = garbage(LocalRegistry(_folder(home, registry), create=False), older_than,
                    apply=apply)
    if json_out:
        emit_json({"applied": found.applied, "paths": [str(p) for p in found.paths],
                   "bytes": found.bytes})
        return
    for path in found.paths:
        stdout.print(str(path), highlight=False, markup=False, soft_wrap=True)
    verb = "removed" if found.applied else "would remove (dry run; --apply removes)"
    stderr.print(f"{verb} {len(found.paths)} file(s), {found.bytes} bytes", highlight=False,
                 markup=False)


@registry_app.command("backup")
def backup(
    dest: Annotated[Path, typer.Argument(metavar="DEST", help="a new or empty folder")],
    json_out: JsonOption = False,
    home: HomeOption = None,
    registry: FolderOption = None,
) -> None:
    """Copy the registry to DEST while it is in use: the index as one consistent snapshot
    (SQLite's backup API), then every object it refers to, then the copy verified (every
    object re-hashed). DEST exists only once whole.

    Example: adt registry backup /backups/registry-2027-01-31
    """
    from adt.registry import backup as make_backup

    copy = make_backup(_folder(home, registry), dest)
    if json_out:
        emit_json(_copy_json(copy))
    else:
        stderr.print(f"backed up {copy.versions} version(s), {copy.aliases} alias(es), "
                     f"{copy.objects} object(s) ({copy.bytes} bytes) to {copy.path}; verified",
                     highlight=False, markup=False, soft_wrap=True)


@registry_app.command("restore")
def restore(
    source: Annotated[Path, typer.Argument(metavar="BACKUP", help="a folder adt registry "
                                           "backup made")],
    json_out: JsonOption = False,
    home: HomeOption = None,
    registry: FolderOption = None,
) -> None:
    """Restore BACKUP as the registry folder (--registry), which must hold no registry yet:
    a copy, verified (every object re-hashed); an older index migrates forward. The backup is
    only read.

    Example: adt registry restore /backups/registry-2027-01-31 --registry /srv/adt/registry
    """
    from adt.registry import restore as do_restore

    copy = do_restore(source, _folder(home, registry))
    if json_out:
        emit_json(_copy_json(copy))
    else:
        stderr.print(f"restored {copy.versions} version(s), {copy.aliases} alias(es), "
                     f"{copy.objects} object(s) to {copy.path}; verified", highlight=False,
                     markup=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add the ``registry`` command group to the app."""
    app.add_typer(registry_app, name="registry")

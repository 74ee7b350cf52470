"""`adt models`: list, show, alias and the alias history of the registry's model versions."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table
from rich.text import Text

from adt.cli._common import JsonOption, Workspace, emit_json, report_verification, stderr, stdout
from adt.registry import AliasMove, ModelVersion, Registry, index_path

models_app = typer.Typer(
    rich_markup_mode=None,
    name="models",
    help="The model registry: versions v1, v2, ... and aliases.\n\nExample: adt models list",
    no_args_is_help=True,
)

HomeOption = Annotated[
    Path | None, typer.Option("--home", help="Workspace folder (default $ADT_HOME or ./.adt).")
]
RegistryOption = Annotated[
    str | None,
    typer.Option("--registry", help="Registry folder or http(s):// URL of an `adt serve` "
                 "(default $ADT_REGISTRY or <home>/registry; token: $ADT_REGISTRY_TOKEN)."),
]
RefArgument = Annotated[str, typer.Argument(metavar="REF", help="A version (v3 or 3) or an alias.")]
AliasArgument = Annotated[str, typer.Argument(
    metavar="NAME", help="Alias name, e.g. production or site-north.")]


QuietOption = Annotated[bool, typer.Option("--quiet", help="Print nothing but --json.")]


def _open(home: Path | None, registry: str | None, *, create: bool = False) -> Registry:
    registry_: Registry = Workspace.resolve(home, registry).open_registry(create=create)
    return registry_


def _model_json(version: ModelVersion, aliases: list[str]) -> dict[str, Any]:
    """A version as the JSON the commands print: name, number, aliases, metadata, files."""
    payload = version.model_dump(mode="json")
    return {
        "version": version.name,
        "number": version.number,
        "aliases": aliases,
        "metadata": payload["metadata"],
        "files": payload["files"],
        "sizes": payload["sizes"],
    }


def _move_json(move: AliasMove) -> dict[str, Any]:
    return {
        "from": None if move.from_version is None else f"v{move.from_version}",
        "to": f"v{move.to_version}",
        "who": move.who,
        "token": move.token,
        "at": move.model_dump(mode="json")["at"],
    }


def _num(value: Any, fmt: str) -> str:
    return "-" if not isinstance(value, int | float) else format(value, fmt)


def _settings(version: ModelVersion) -> dict[str, Any]:
    """The GP settings the version was trained with (empty for foreign versions)."""
    settings = version.metadata.extra.get("settings")
    return settings if isinstance(settings, dict) else {}


def _domain_rows(extra: dict[str, Any]) -> list[tuple[str, str]]:
    """The stored training domain and the share of the training and held-out rows outside."""
    dom, cal = extra.get("domain"), extra.get("calibration")
    if not isinstance(dom, dict):
        return [("domain", "the training box (no support-distance domain stored)")]
    rows = [("domain", f"within {_num(dom.get('radius'), '.3g')} (standardised inputs) of a "
                       "support point, inside the training box")]
    if isinstance(cal, dict):
        rows.append(("outside domain: train / held-out rows",
                     f"{_share(cal.get('outside_share_train'))} / "
                     f"{_share(cal.get('outside_share_held_out'))}"))
        rows.append(("95 % band on held-out rows: raw / calibrated",
                     f"{_share(cal.get('coverage_95_raw'))} / {_share(cal.get('coverage_95'))}"))
    return rows


def _adaptation_rows(extra: dict[str, Any]) -> list[tuple[str, str]]:
    """What an adapted version (``adt evaluate --adapt --register``) learnt, and where."""
    ad, drive = extra.get("adaptation"), extra.get("drive")
    if not isinstance(ad, dict):
        return []
    rows = [("adapted", f"{ad.get('labels_taken', '-')} of {ad.get('labels_seen', '-')} "
                        f"labels learnt, {ad.get('support_points_added', '-')} support "
                        f"points added to {extra.get('adapted_from', '-')}")]
    if isinstance(drive, dict):
        rows.append(("adapted on", ", ".join(f"{k} {v}" for k, v in drive.items()
                                             if v is not None)))
    return rows


def _share(value: Any) -> str:
    return "-" if not isinstance(value, int | float) else f"{100.0 * value:.1f} %"


_LIST_COLUMNS = ("version", "aliases", "created (UTC)", "model", "site", "alpha MAE [deg]",
                 "v_y err mean/max [%]", "description")


_NO_WRAP = ("version", "aliases", "created (UTC)")


def _list_row(version: ModelVersion, aliases: list[str]) -> list[str]:
    meta, settings = version.metadata, _settings(version)
    m = meta.validation_metrics
    preset = meta.hyperparameters.get("preset", settings.get("hyperparameters", "-"))
    lag = settings.get("sideslip_lag_s")
    model = f"{meta.method} {preset} " + (
        f"lag {lag:g} s" if isinstance(lag, int | float) else "lag -") + f" {meta.labels}"
    return [
        version.name, ", ".join(aliases), meta.created_at.strftime("%Y-%m-%d %H:%M"), model,
        meta.site or "", _num(m.get("alpha_mae_deg"), ".4f"),
        f"{_num(m.get('vy_err_mean_pct'), '.2f')} / {_num(m.get('vy_err_max_pct'), '.1f')}",
        meta.description[:40] + ("…" if len(meta.description) > 40 else ""),
    ]


def _show_table(version: ModelVersion, aliases: list[str]) -> Table:
    meta = version.metadata
    table = Table(title=f"{version.name}", show_header=False)
    table.add_column("field", style="bold")
    table.add_column("value")
    rows: list[tuple[str, str]] = [
        ("aliases", ", ".join(aliases) or "-"),
        ("created", meta.created_at.isoformat(timespec="seconds")),
        ("method", meta.method),
        ("labels", meta.labels),
        ("site", meta.site or "-"),
        ("datasets", ", ".join(meta.dataset_ids) or "-"),
        ("parent", f"v{meta.parent_version}" if meta.parent_version else "-"),
        ("hyperparameter preset", str(meta.hyperparameters.get("preset", "-"))),
        ("sideslip lag [s]", _num(_settings(version).get("sideslip_lag_s"), "g")),
        ("description", meta.description or "-"),
        ("tags", ", ".join(f"{k}={v}" for k, v in meta.tags.items()) or "-"),
        ("adt", meta.package_version),
        ("git commit", meta.git_commit or "unknown"),
    ]
    rows += [(f"hyper: {k}", str(v)) for k, v in meta.hyperparameters.items()]
    rows += [(f"metric: {k}", f"{v:.6g}") for k, v in meta.validation_metrics.items()]
    rows += _domain_rows(meta.extra)
    rows += _adaptation_rows(meta.extra)
    for file_name, sha in version.files.items():
        rows.append((f"file: {file_name}", f"{version.sizes[file_name]} B, sha256 {sha[:16]}…"))
    for field, value in rows:
        table.add_row(Text(field), Text(value))  # "[s]" is a unit, not rich markup
    return table


@models_app.command("list")
def list_models(
    json_out: JsonOption = False,
    home: HomeOption = None,
    registry: RegistryOption = None,
    quiet: QuietOption = False,
) -> None:
    """List every model version, oldest first.

    Example: adt models list --json
    """
    ws = Workspace.resolve(home, registry)
    ws.check_location()  # a file or an ftp:// URL is an error, not an empty list
    if isinstance(ws.registry, Path) and not index_path(ws.registry).exists():
        # a fresh workspace: nothing yet
        if json_out:
            emit_json({"models": []})
        elif not quiet:
            stdout.print(f"no models yet in {ws.registry}")
        return
    reg = _open(home, registry)
    versions = reg.list()
    aliases = reg.aliases()
    by_version: dict[int, list[str]] = {}
    for name, number in aliases.items():
        by_version.setdefault(number, []).append(name)
    if json_out:
        emit_json({"models": [_model_json(v, by_version.get(v.number, [])) for v in versions]})
        return
    table = Table(title=f"models in {reg.location}")
    rows = [_list_row(v, by_version.get(v.number, [])) for v in versions]
    # columns nobody filled in are left out, so the table fits a terminal
    keep = [k for k, name in enumerate(_LIST_COLUMNS)
            if name not in ("site", "description", "aliases") or any(r[k] for r in rows)]
    for k in keep:
        table.add_column(Text(_LIST_COLUMNS[k]), no_wrap=_LIST_COLUMNS[k] in _NO_WRAP)
    for row in rows:
        table.add_row(*(Text(row[k]) for k in keep))
    if not quiet:
        stdout.print(table)


@models_app.command("show")
def show(
    ref: RefArgument,
    json_out: JsonOption = False,
    home: HomeOption = None,
    registry: RegistryOption = None,
    quiet: QuietOption = False,
) -> None:
    """Show one version's metadata and files.

    Example: adt models show production
    """
    reg = _open(home, registry)
    version = reg.resolve(ref)
    aliases = reg.aliases_of(version)
    if json_out:
        emit_json({"model": _model_json(version, aliases)})
        return
    if not quiet:
        stdout.print(_show_table(version, aliases))


@models_app.command("alias")
def alias(
    ref: RefArgument,
    name: AliasArgument,
    who: Annotated[
        str | None, typer.Option("--who", help="Who moves it (default: the login name).")
    ] = None,
    json_out: JsonOption = False,
    home: HomeOption = None,
    registry: RegistryOption = None,
    quiet: QuietOption = False,
) -> None:
    """Point alias NAME at version REF (the move is kept in its history).

    Example: adt models alias v3 production
    """
    reg = _open(home, registry)
    reg.set_alias(ref, name, who=who)
    version = reg.resolve(name)
    aliases = reg.aliases_of(version)
    if json_out:
        emit_json({"model": _model_json(version, aliases)})
        return
    if not quiet:
        stdout.print(f"{name} -> {version.name}")


@models_app.command("history")
def history(
    name: AliasArgument,
    json_out: JsonOption = False,
    home: HomeOption = None,
    registry: RegistryOption = None,
    quiet: QuietOption = False,
) -> None:
    """Every move of alias NAME: from, to, who, when (UTC).

    Example: adt models history production --json
    """
    reg = _open(home, registry)
    moves = reg.alias_history(name)
    if json_out:
        emit_json({"alias": name, "history": [_move_json(m) for m in moves]})
        return
    table = Table(title=f"history of {name}")
    for column in ("when (UTC)", "from", "to", "who"):
        table.add_column(column)
    for move in moves:
        row = _move_json(move)
        when = move.at.isoformat(timespec="seconds")
        table.add_row(when, row["from"] or "-", row["to"], move.who)
    if not quiet:
        stdout.print(table)


@models_app.command("verify")
def verify(
    json_out: JsonOption = False,
    home: HomeOption = None,
    registry: RegistryOption = None,
    quiet: QuietOption = False,
) -> None:
    """Check every artifact of every version against its sha256 (exit 2 on a problem).

    Example: adt models verify --json
    """
    reg = _open(home, registry)
    problems = reg.verify()
    n = len(reg.list())
    report_verification("models", n, problems, json_out=json_out, quiet=quiet)


@models_app.command("export")
def export(
    ref: RefArgument,
    mlflow_uri: Annotated[str, typer.Option(
        "--mlflow", help="MLflow tracking URI, e.g. sqlite:///mlflow.db or http://host:5000")],
    name: Annotated[str, typer.Option("--name", help="name in the MLflow Model Registry")]
    = "adt-sideslip",
    json_out: JsonOption = False,
    home: HomeOption = None,
    registry: RegistryOption = None,
    quiet: QuietOption = False,
) -> None:
    """Register version REF in an MLflow Model Registry: a pyfunc model over the numpy
    runtime that loads where adt is not installed, with REF's adt aliases as MLflow aliases.
    Exporting a version again reuses its MLflow model version. Needs
    `pip install 'adt-graybox[mlflow]'`.

    Example: adt models export production --mlflow sqlite:///mlflow.db --name adt-sideslip
    """
    from adt.workflows import export_to_mlflow

    result = export_to_mlflow(_open(home, registry), ref, mlflow_uri, name)
    if json_out:
        emit_json({"model": result.adt_version, "mlflow": result.model_dump()})
    elif not quiet:
        again = "already exported: " if result.reused else ""
        aliases = f"; aliases {', '.join(result.aliases)}" if result.aliases else ""
        stdout.print(f"{result.adt_version} -> {again}{result.model_uri} "
                     f"(run {result.run_id}{aliases})", highlight=False, soft_wrap=True)
        for alias, why in result.aliases_not_set.items():
            stderr.print(f"alias {alias!r} not set in MLflow: {why}", highlight=False,
                         soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add the ``models`` command group to the app."""
    app.add_typer(models_app, name="models")

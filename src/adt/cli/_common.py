"""What every command shares: workspace options, JSON output, the error path."""

from __future__ import annotations

import json
import os
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Annotated, Any, TypeVar

import numpy as np
import typer
from pydantic import BaseModel, ValidationError
from rich.console import Console
from rich.table import Table

#: Progress bars, tables meant for people, and log lines go to stderr; stdout carries the
#: one JSON object of ``--json`` (or the human-readable summary without it).
stderr = Console(stderr=True)
stdout = Console()

#: A URL's scheme (``ftp://``, ``s3://``): what a registry location that is no folder starts with.
_SCHEME = re.compile(r"[A-Za-z][A-Za-z0-9+.\-]*://")

JsonOption = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
"""``--json``, the option every command takes."""


@dataclass(frozen=True)
class Workspace:
    """Where datasets, registry and runs live; the registry is a folder or an http(s) URL."""

    home: Path
    registry: Path | str

    @classmethod
    def resolve(
        cls, home: Path | None = None, registry: str | Path | None = None
    ) -> Workspace:
        """``--home``/``ADT_HOME`` (default ``./.adt``), ``--registry``/``ADT_REGISTRY``
        (a folder, default ``<home>/registry``, or ``http(s)://...`` of an ``adt serve``)."""
        from adt.errors import ConfigError

        h = home or Path(os.environ.get("ADT_HOME", ".adt"))
        if h.exists() and not h.is_dir():
            raise ConfigError(f"{h}: the workspace (--home, $ADT_HOME) is a file, not a folder")
        r = registry or os.environ.get("ADT_REGISTRY") or h / "registry"
        url = isinstance(r, str) and r.lower().startswith(("http://", "https://"))
        if isinstance(r, str) and not url and _SCHEME.match(r):
            return cls(home=h, registry=r)  # refused where a registry is used
        return cls(home=h, registry=r if url else Path(r))

    @property
    def registry_is_url(self) -> bool:
        """True if the registry is a server (``http(s)://``), not a folder."""
        return isinstance(self.registry, str) and self.registry.lower().startswith(
            ("http://", "https://"))

    def check_location(self) -> None:
        """Refuse a registry location that can be no registry: a URL of another scheme
        (``ftp://``), a regular file (:class:`~adt.errors.RegistryNotFoundError`)."""
        from adt.errors import ConfigError, RegistryNotFoundError

        if isinstance(self.registry, str):
            if not self.registry.lower().startswith(("http://", "https://")):
                raise ConfigError(f"{self.registry}: not a registry location; give a folder "
                                  "or the http(s):// URL of an adt serve")
            return
        if self.registry.exists() and not self.registry.is_dir():
            raise RegistryNotFoundError(f"{self.registry}: no model registry there (a file, "
                                        "not a folder); check --registry, or give --create "
                                        "to start a new one")

    def open_registry(self, *, create: bool = True) -> Any:
        """The workspace's :class:`adt.registry.Registry` (token: ``$ADT_REGISTRY_TOKEN``)."""
        from adt.registry import open_registry

        self.check_location()
        return open_registry(self.registry, create=create)

    @property
    def is_default_registry(self) -> bool:
        """True if the registry is the home's own folder, ``<home>/registry``."""
        return (not self.registry_is_url
                and Path(self.registry).resolve() == (self.home / "registry").resolve())

    def check_registry(self, *, create: bool) -> None:
        """Refuse, before any work, a registry folder where there is none (a mistyped
        ``--registry`` or ``$ADT_REGISTRY``): a write there would start a new registry
        unnoticed. The home's own registry and ``--create`` (``create``) may start one; a
        served registry always exists."""
        from adt.errors import RegistryNotFoundError
        from adt.registry import open_registry

        self.check_location()
        if create or self.registry_is_url or self.is_default_registry:
            return
        path = Path(self.registry)
        if path.is_dir() and open_registry(path, create=True).exists():
            return
        what = ("no such folder" if not path.exists() else "a file, not a folder"
                if not path.is_dir() else "the folder holds no registry index")
        raise RegistryNotFoundError(f"{path}: no model registry there ({what}); check "
                                    "--registry, or give --create to start a new one")


#: ``--create`` of the commands that write to a registry (see :meth:`Workspace.check_registry`).
CreateRegistry = Annotated[bool, typer.Option(
    "--create", help="start a new registry at --registry if there is none (the home's own "
    "registry is started without it)")]


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


SettingsT = TypeVar("SettingsT", bound=BaseModel)
ModelT = TypeVar("ModelT", bound=BaseModel)

JSON_STREAMS: list[IO[str]] = []
"""Where ``--json`` output goes, when set (the last one): :func:`adt.cli.main.main` keeps
the real stdout here and points ``sys.stdout`` at stderr while a command runs, so that
nothing else (Ray's ``(raylet)`` lines, a library's print) lands among the JSON."""


def emit_json(payload: dict[str, Any]) -> None:
    """Print one JSON object on stdout, nothing else."""
    out = JSON_STREAMS[-1] if JSON_STREAMS else sys.stdout
    out.write(json.dumps(_jsonable(payload), indent=2, sort_keys=False) + "\n")
    out.flush()


def print_plain(text: str, console: Console = stdout) -> None:
    """``text`` as it is on ``console`` (stdout by default): no markup, highlighting or
    wrapping, so that names and ids survive copying."""
    console.print(text, highlight=False, markup=False, soft_wrap=True)


def emit_model(obj: BaseModel, json_out: bool) -> None:
    """One object a command shows: its JSON, the one object on stdout under ``--json``, or
    the same indented for people."""
    if json_out:
        emit_json(obj.model_dump(mode="json"))
    else:
        print_plain(json.dumps(obj.model_dump(mode="json"), indent=2))


def emit_list(key: str, items: Sequence[ModelT], line: Callable[[ModelT], str],
              json_out: bool) -> None:
    """A list a command shows: ``{key: [each item's JSON]}`` under ``--json``, else one
    :func:`print_plain` line per item."""
    if json_out:
        emit_json({key: [item.model_dump(mode="json") for item in items]})
        return
    for item in items:
        print_plain(line(item))


def resolve_datasets(refs: list[str], home: Path) -> list[Any]:
    """Datasets named by folder path or by id (``<home>/datasets/<id>``)."""
    from adt.errors import DatasetError
    from adt.pipeline import load_dataset

    out = []
    for ref in refs:
        path = Path(ref)
        if not path.is_dir() and (home / "datasets" / ref).is_dir():
            path = home / "datasets" / ref
        if not path.is_dir():
            raise DatasetError(f"{ref}: no dataset folder (nor id under {home / 'datasets'})")
        out.append(load_dataset(path))
    return out


def print_metrics(title: str, metrics: dict[str, float | None]) -> None:
    """A two-column table of metrics on stdout."""
    table = Table(title=title)
    table.add_column("metric")
    table.add_column("value", justify="right")
    for k, v in metrics.items():
        table.add_row(k, "-" if v is None else f"{v:.3f}")
    stdout.print(table)




def settings_from(cls: type[SettingsT], **values: Any) -> SettingsT:
    """Build a settings model from CLI values; a bad value is a one-line ConfigError."""
    from adt.errors import ConfigError

    try:
        return cls.model_validate({k: v for k, v in values.items() if v is not None})
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        raise ConfigError(f"--{where.replace('_', '-')}: {err['msg']}") from None


def track_stem(track: str) -> str:
    """A short name of a track argument for folder names."""
    return Path(track).stem if track.lower().endswith(".csv") else track


def check_output_dir(path: Path) -> None:
    """Refuse, before any work, an output folder that cannot be made."""
    from adt.errors import ConfigError

    if path.exists() and not path.is_dir():
        raise ConfigError(f"{path}: exists and is not a folder")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{path}: {parent} is a file, not a folder")
            break


def check_output_file(path: Path, suffixes: tuple[str, ...] | None = None) -> None:
    """Refuse, before any work, an output file path that cannot be written."""
    from adt.errors import ConfigError

    if path.is_dir():
        raise ConfigError(f"{path}: is a folder; give a file name")
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise ConfigError(f"{path}: unsupported suffix '{path.suffix}' "
                          f"(use {', '.join(suffixes)})")
    check_output_dir(path.parent)


def help_summary(doc: str | None) -> str:
    """The first sentence of a docstring, for a command's one-line help."""
    return " ".join((doc or "").strip().split("\n\n")[0].split())


def load_sideslip_model(ws: Workspace, ref: str) -> tuple[str, Any]:
    """(version name, sha256-verified numpy runtime) of a registered model; no torch."""
    from adt.sideslip import SideslipRuntime

    reg = ws.open_registry(create=False)
    name = reg.resolve(ref).name
    return name, SideslipRuntime.from_registry(reg, name)


def site_vehicle_params(site: str, ws: Workspace) -> Any:
    """Vehicle and ground parameters of a site (``<home>/sites/<site>.toml`` or built in)."""
    from adt.pipeline import load_site

    return load_site(site, ws.home / "sites").vehicle_params()


def report_verification(what: str, checked: int, problems: list[str], *, json_out: bool,
                        quiet: bool) -> None:
    """Print what ``adt datasets|models verify`` found; exit code 2 when anything failed
    (under ``--json`` the error object then carries ``ok``, ``checked`` and ``problems``)."""
    from adt.errors import AdtError

    report = {"ok": not problems, "checked": checked, "problems": problems}
    if not problems:
        if json_out:
            emit_json(report)
        elif not quiet:
            stdout.print(f"{checked} {what} checked, no problems", highlight=False)
        return
    if not json_out and not quiet:
        for line in problems:
            stderr.print(f"problem: {line}", highlight=False, markup=False)
    raise AdtError(f"{len(problems)} problem(s) in {checked} {what}; the first: {problems[0]}",
                   details=report)


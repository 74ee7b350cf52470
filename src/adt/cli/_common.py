"""What every command shares: workspace options, JSON output, the error path."""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from pydantic import BaseModel, ValidationError
from rich.console import Console
from rich.table import Table

#: Progress bars, tables meant for people, and log lines go to stderr; stdout carries the
#: one JSON object of ``--json`` (or the human-readable summary without it).
stderr = Console(stderr=True)
stdout = Console()


@dataclass(frozen=True)
class Workspace:
    """Where datasets, registry and runs live."""

    home: Path
    registry: Path

    @classmethod
    def resolve(cls, home: Path | None = None, registry: Path | None = None) -> Workspace:
        """``--home``/``ADT_HOME`` (default ``./.adt``), ``--registry``/``ADT_REGISTRY``."""
        h = home or Path(os.environ.get("ADT_HOME", ".adt"))
        env_reg = os.environ.get("ADT_REGISTRY")
        r = registry or (Path(env_reg) if env_reg else h / "registry")
        return cls(home=h, registry=r)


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


def emit_json(payload: dict[str, Any]) -> None:
    """Print one JSON object on stdout, nothing else."""
    sys.stdout.write(json.dumps(_jsonable(payload), indent=2, sort_keys=False) + "\n")
    sys.stdout.flush()


def resolve_datasets(refs: list[str], home: Path) -> list[Any]:
    """Datasets named by folder path or by id (``<home>/datasets/<id>``)."""
    from adt.errors import DatasetError
    from adt.pipeline.dataset import load_dataset

    out = []
    for ref in refs:
        path = Path(ref)
        if not path.is_dir() and (home / "datasets" / ref).is_dir():
            path = home / "datasets" / ref
        if not path.is_dir():
            raise DatasetError(f"{ref}: no dataset folder (nor id under {home / 'datasets'})")
        out.append(load_dataset(path))
    return out


def print_metrics(title: str, metrics: dict[str, float]) -> None:
    """A two-column table of metrics on stderr."""
    table = Table(title=title)
    table.add_column("metric")
    table.add_column("value", justify="right")
    for k, v in metrics.items():
        table.add_row(k, f"{v:.3f}")
    stderr.print(table)


SettingsT = TypeVar("SettingsT", bound=BaseModel)


def settings_from(cls: type[SettingsT], **values: Any) -> SettingsT:
    """Build a settings model from CLI values; a bad value is a one-line ConfigError."""
    from adt.errors import ConfigError

    try:
        return cls.model_validate({k: v for k, v in values.items() if v is not None})
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        raise ConfigError(f"--{where.replace('_', '-')}: {err['msg']}") from None

"""adt.registry: immutable, content-addressed model versions and audited aliases.

``open_registry(location)`` opens a folder (:class:`LocalRegistry`: an SQLite index plus
artifact files named by their sha256) or the URL of an ``adt serve`` (:class:`HttpRegistry`);
both implement :class:`Registry`: versions v1, v2, ... and aliases such as ``production`` or
``site-<name>`` whose every move is kept. ``adt.registry.server`` is the HTTP API (imported
only by ``adt serve``). It does not import torch.

The backends and the metadata (pydantic) are loaded on first use, so that the truck side,
which imports only :mod:`adt.registry.layout` (standard library), loads nothing else of it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from adt.errors import RegistryUnreachableError
from adt.registry.layout import TOKEN_ENV, is_url, validate_alias, validate_file_name

if TYPE_CHECKING:
    from adt.registry.base import Registry
    from adt.registry.factory import open_registry
    from adt.registry.http import HttpRegistry, RegistryAccessError
    from adt.registry.metadata import AliasMove, ModelMetadata, ModelVersion
    from adt.registry.store import PAUSE_ENV, LocalRegistry

#: Name loaded on first use -> the module of adt.registry that defines it.
_LAZY = {
    "PAUSE_ENV": "store",
    "AliasMove": "metadata",
    "HttpRegistry": "http",
    "LocalRegistry": "store",
    "ModelMetadata": "metadata",
    "ModelVersion": "metadata",
    "Registry": "base",
    "RegistryAccessError": "http",
    "open_registry": "factory",
}

__all__ = [
    "PAUSE_ENV",
    "TOKEN_ENV",
    "AliasMove",
    "HttpRegistry",
    "LocalRegistry",
    "ModelMetadata",
    "ModelVersion",
    "Registry",
    "RegistryAccessError",
    "RegistryUnreachableError",
    "is_url",
    "open_registry",
    "validate_alias",
    "validate_file_name",
]


def __getattr__(name: str) -> Any:
    home = _LAZY.get(name)
    if home is None:
        raise AttributeError(f"module 'adt.registry' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"adt.registry.{home}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})

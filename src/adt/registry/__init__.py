"""adt.registry: immutable, content-addressed model versions and audited aliases.

``open_registry(location)`` opens a folder (:class:`LocalRegistry`: an SQLite index plus
artifact files named by their sha256) or the URL of an ``adt serve`` (:class:`HttpRegistry`);
both implement :class:`Registry`: versions v1, v2, ... and aliases such as ``production`` or
``site-<name>`` whose every move is kept. ``adt.registry.server`` is the HTTP API (imported
only by ``adt serve``). It does not import torch.

The names below are loaded on first use, so that importing the truck side's part of the
registry (:mod:`adt.registry.layout`, :mod:`adt.registry.transport`: standard library only)
loads nothing else of it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from adt.registry.base import Registry
    from adt.registry.factory import open_registry
    from adt.registry.http import HttpRegistry, RegistryAccessError
    from adt.registry.layout import TOKEN_ENV, is_url, validate_alias, validate_file_name
    from adt.registry.metadata import AliasMove, ModelMetadata, ModelVersion
    from adt.registry.store import PAUSE_ENV, LocalRegistry
    from adt.registry.transport import RegistryUnreachableError

#: Public name -> the module that defines it.
_HOMES = {
    "PAUSE_ENV": "store",
    "TOKEN_ENV": "layout",
    "AliasMove": "metadata",
    "HttpRegistry": "http",
    "LocalRegistry": "store",
    "ModelMetadata": "metadata",
    "ModelVersion": "metadata",
    "Registry": "base",
    "RegistryAccessError": "http",
    "RegistryUnreachableError": "transport",
    "is_url": "layout",
    "open_registry": "factory",
    "validate_alias": "layout",
    "validate_file_name": "layout",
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
assert set(__all__) == set(_HOMES)


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'adt.registry' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"adt.registry.{home}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})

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

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.errors import RegistryUnreachableError
    from adt.registry.base import Registry
    from adt.registry.factory import open_registry
    from adt.registry.http import HttpRegistry, RegistryAccessError
    from adt.registry.layout import TOKEN_ENV, is_url, validate_alias, validate_file_name
    from adt.registry.metadata import AliasMove, ModelMetadata, ModelVersion
    from adt.registry.store import PAUSE_ENV, LocalRegistry

_EXPORTS = {
    "AliasMove": "adt.registry.metadata",
    "HttpRegistry": "adt.registry.http",
    "LocalRegistry": "adt.registry.store",
    "ModelMetadata": "adt.registry.metadata",
    "ModelVersion": "adt.registry.metadata",
    "PAUSE_ENV": "adt.registry.store",
    "Registry": "adt.registry.base",
    "RegistryAccessError": "adt.registry.http",
    "RegistryUnreachableError": "adt.errors",
    "TOKEN_ENV": "adt.registry.layout",
    "is_url": "adt.registry.layout",
    "open_registry": "adt.registry.factory",
    "validate_alias": "adt.registry.layout",
    "validate_file_name": "adt.registry.layout",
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

__getattr__, __dir__ = attach(__name__, _EXPORTS)

"""adt.registry: immutable, content-addressed model versions and audited aliases.

``Registry(location)`` opens a folder (:class:`LocalRegistry`: an SQLite index plus artifact
files named by their sha256) or the URL of an ``adt serve`` (:class:`HttpRegistry`); both
keep versions v1, v2, ... and aliases such as ``production`` or ``site-<name>`` whose every
move is kept. ``adt.registry.server`` is the HTTP API (imported only by ``adt serve``).
It does not import torch.
"""

from adt.registry.base import TOKEN_ENV, Registry, is_url, open_registry
from adt.registry.http import HttpRegistry, RegistryAccessError, RegistryUnreachableError
from adt.registry.metadata import AliasMove, ModelMetadata, ModelVersion
from adt.registry.names import validate_alias, validate_file_name
from adt.registry.store import PAUSE_ENV, LocalRegistry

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

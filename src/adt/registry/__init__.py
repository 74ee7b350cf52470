"""adt.registry: immutable, content-addressed model versions and audited aliases.

``open_registry(location)`` opens a folder (:class:`LocalRegistry`: an SQLite index plus
artifact files named by their sha256) or the URL of an ``adt serve`` (:class:`HttpRegistry`);
both implement :class:`Registry`: versions v1, v2, ... and aliases such as ``production`` or
``site-<name>`` whose every move is kept. The server behind ``adt serve`` (:func:`create_app`,
its tokens, the role dependencies ``Reader``, ``Writer``, ``Reporter``, ``Admin`` and
:func:`read_body` that the service's routes use too) and maintenance (:func:`garbage`,
:func:`backup`, :func:`restore`) are here as well; its SQLite connections are
:mod:`adt.sqlite`'s. It does not import torch.

Every name is loaded on first use (the server's, FastAPI and uvicorn, only when asked for), so
that the truck side, which imports only :mod:`adt.registry.layout` (standard library), loads
nothing else of it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.errors import RegistryUnreachableError
    from adt.registry.base import Registry
    from adt.registry.bounds import ServerLimits
    from adt.registry.factory import open_registry
    from adt.registry.http import HttpRegistry, RegistryAccessError
    from adt.registry.layout import (
        API_PREFIX,
        MAX_OBJECT_BYTES,
        SHA256_PATTERN,
        TOKEN_ENV,
        TRUCK_PATTERN,
        index_path,
        is_url,
        validate_alias,
        validate_file_name,
        validate_ref,
    )
    from adt.registry.maintenance import backup, garbage, restore
    from adt.registry.metadata import AliasMove, ModelMetadata, ModelVersion
    from adt.registry.objects import sha256_hex
    from adt.registry.routes import (
        Admin,
        HttpError,
        Reader,
        Reporter,
        Writer,
        read_body,
        read_limited,
    )
    from adt.registry.server import bind_socket, create_app, uvicorn_server
    from adt.registry.store import PAUSE_ENV, LocalRegistry
    from adt.registry.token_use import read_last_used
    from adt.registry.tokens import (
        TokenEntry,
        TokenStore,
        add_token,
        load_tokens,
        parse_expiry,
        read_token_file,
        revoke_token,
    )

_EXPORTS = {
    "API_PREFIX": "adt.registry.layout",
    "Admin": "adt.registry.routes",
    "AliasMove": "adt.registry.metadata",
    "HttpError": "adt.registry.routes",
    "HttpRegistry": "adt.registry.http",
    "LocalRegistry": "adt.registry.store",
    "MAX_OBJECT_BYTES": "adt.registry.layout",
    "ModelMetadata": "adt.registry.metadata",
    "ModelVersion": "adt.registry.metadata",
    "PAUSE_ENV": "adt.registry.store",
    "Reader": "adt.registry.routes",
    "Registry": "adt.registry.base",
    "RegistryAccessError": "adt.registry.http",
    "RegistryUnreachableError": "adt.errors",
    "Reporter": "adt.registry.routes",
    "SHA256_PATTERN": "adt.registry.layout",
    "ServerLimits": "adt.registry.bounds",
    "TOKEN_ENV": "adt.registry.layout",
    "TRUCK_PATTERN": "adt.registry.layout",
    "TokenEntry": "adt.registry.tokens",
    "TokenStore": "adt.registry.tokens",
    "Writer": "adt.registry.routes",
    "add_token": "adt.registry.tokens",
    "backup": "adt.registry.maintenance",
    "bind_socket": "adt.registry.server",
    "create_app": "adt.registry.server",
    "garbage": "adt.registry.maintenance",
    "index_path": "adt.registry.layout",
    "is_url": "adt.registry.layout",
    "load_tokens": "adt.registry.tokens",
    "open_registry": "adt.registry.factory",
    "parse_expiry": "adt.registry.tokens",
    "read_body": "adt.registry.routes",
    "read_limited": "adt.registry.routes",
    "read_last_used": "adt.registry.token_use",
    "read_token_file": "adt.registry.tokens",
    "restore": "adt.registry.maintenance",
    "revoke_token": "adt.registry.tokens",
    "sha256_hex": "adt.registry.objects",
    "uvicorn_server": "adt.registry.server",
    "validate_alias": "adt.registry.layout",
    "validate_file_name": "adt.registry.layout",
    "validate_ref": "adt.registry.layout",
}

__all__ = [
    "API_PREFIX",
    "MAX_OBJECT_BYTES",
    "PAUSE_ENV",
    "SHA256_PATTERN",
    "TOKEN_ENV",
    "TRUCK_PATTERN",
    "Admin",
    "AliasMove",
    "HttpError",
    "HttpRegistry",
    "LocalRegistry",
    "ModelMetadata",
    "ModelVersion",
    "Reader",
    "Registry",
    "RegistryAccessError",
    "RegistryUnreachableError",
    "Reporter",
    "ServerLimits",
    "TokenEntry",
    "TokenStore",
    "Writer",
    "add_token",
    "backup",
    "bind_socket",
    "create_app",
    "garbage",
    "index_path",
    "is_url",
    "load_tokens",
    "open_registry",
    "parse_expiry",
    "read_body",
    "read_last_used",
    "read_limited",
    "read_token_file",
    "restore",
    "revoke_token",
    "sha256_hex",
    "uvicorn_server",
    "validate_alias",
    "validate_file_name",
    "validate_ref",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)

"""``open_registry``: the backend of :class:`~adt.registry.base.Registry` a location names."""

from __future__ import annotations

import os
from pathlib import Path

from adt.registry.base import Registry
from adt.registry.layout import TOKEN_ENV, is_url


def open_registry(
    location: str | Path, *, create: bool = True, token: str | None = None
) -> Registry:
    """The registry at ``location``: an ``http(s)://`` URL of an ``adt serve`` gives an
    :class:`~adt.registry.http.HttpRegistry` (``token`` default ``$ADT_REGISTRY_TOKEN``), a
    folder a :class:`~adt.registry.store.LocalRegistry` (``create`` False: refuse a folder
    without an index, :class:`~adt.errors.RegistryNotFoundError`)."""
    if location is None:
        raise TypeError("open_registry() needs a folder or an http(s):// URL")
    if is_url(location):
        from adt.registry.http import HttpRegistry

        return HttpRegistry(str(location), token=token or os.environ.get(TOKEN_ENV))
    from adt.registry.store import LocalRegistry

    return LocalRegistry(Path(location), create=create)

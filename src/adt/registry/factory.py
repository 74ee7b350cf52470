"""``open_registry``: the backend of :class:`~adt.registry.base.Registry` that a location
names. The one module that imports both backends (they and the base import neither it nor
each other)."""

from __future__ import annotations

from pathlib import Path

from adt.registry.base import Registry
from adt.registry.http import HttpRegistry
from adt.registry.layout import is_url
from adt.registry.store import LocalRegistry


def open_registry(
    location: str | Path, *, create: bool = True, token: str | None = None
) -> Registry:
    """The registry at ``location``.

    An ``http(s)://`` URL of an ``adt serve`` gives an :class:`HttpRegistry` (``token``
    default ``$ADT_REGISTRY_TOKEN``; ``create`` does not apply: a server's registry always
    exists); a folder gives a :class:`LocalRegistry` (``create`` False: a folder without an
    index is :class:`~adt.errors.RegistryNotFoundError`).
    """
    if is_url(location):
        return HttpRegistry(str(location), token=token or None)
    return LocalRegistry(Path(location), create=create)

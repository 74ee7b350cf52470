"""The one registry interface: :class:`Registry`, with a local-folder and an HTTP backend.

``Registry(location)`` opens the backend that ``location`` names: a folder (the embedded
:class:`~adt.registry.store.LocalRegistry`) or an ``http(s)://`` URL of an ``adt serve``
(:class:`~adt.registry.http.HttpRegistry`). Code that takes a ``Registry`` works with either.
"""

from __future__ import annotations

import builtins
import os
from datetime import datetime
from pathlib import Path
from typing import Any

from adt.errors import RegistryError
from adt.registry.metadata import AliasMove, ModelMetadata, ModelVersion, as_utc
from adt.registry.names import validate_file_name

#: Environment variable with the bearer token the HTTP backend sends.
TOKEN_ENV = "ADT_REGISTRY_TOKEN"


def is_url(location: str | Path | None) -> bool:
    """True if ``location`` is an ``http://`` or ``https://`` URL (not a folder)."""
    return isinstance(location, str) and location.lower().startswith(("http://", "https://"))


def check_registration(files: dict[str, bytes], metadata: ModelMetadata) -> None:
    """What every backend refuses before registering: no files, an unsafe file name, bytes
    or metadata of the wrong type."""
    if not isinstance(metadata, ModelMetadata):
        raise TypeError(f"metadata must be a ModelMetadata, not {type(metadata).__name__}")
    if not files:
        raise RegistryError("a model version needs at least one artifact file")
    for name, data in files.items():
        validate_file_name(name)
        if not isinstance(data, bytes):
            raise TypeError(f"artifact {name!r} must be bytes, not {type(data).__name__}")


class Registry:
    """Immutable versions v1, v2, ... and audited aliases, on a folder or a server.

    ``Registry(folder)`` gives a :class:`~adt.registry.store.LocalRegistry`,
    ``Registry("https://host/...", token=...)`` an :class:`~adt.registry.http.HttpRegistry`
    (token default: ``$ADT_REGISTRY_TOKEN``). ``create`` (local only) False refuses a folder
    without an index.
    """

    def __new__(cls, location: str | Path | None = None, *args: Any, **kwargs: Any) -> Registry:
        if cls is Registry:
            if location is None:
                raise TypeError("Registry() needs a folder or an http(s):// URL")
            if is_url(location):
                from adt.registry.http import HttpRegistry

                cls = HttpRegistry
            else:
                from adt.registry.store import LocalRegistry

                cls = LocalRegistry
        return object.__new__(cls)

    #: Where it lives: the folder, or the server's base URL.
    location: str

    def register(
        self, files: dict[str, bytes], metadata: ModelMetadata, *, request_id: str | None = None
    ) -> ModelVersion:
        """Store ``files`` as the next version and return it (``request_id``: idempotency)."""
        raise NotImplementedError

    def resolve(self, ref: str) -> ModelVersion:
        """The version that ``ref`` (``v3``, ``3`` or an alias) names."""
        raise NotImplementedError

    def read(self, version: ModelVersion, name: str) -> bytes:
        """The bytes of artifact ``name`` of ``version``, checked against its sha256."""
        raise NotImplementedError

    def list(self) -> builtins.list[ModelVersion]:
        """Every version, oldest first."""
        raise NotImplementedError

    def set_alias(
        self, ref: str, name: str, who: str | None = None, *, only_if_at: int | str | None = "any"
    ) -> None:
        """Point alias ``name`` at ``ref``, recording the move (compare-and-swap with
        ``only_if_at``)."""
        raise NotImplementedError

    def alias_history(self, name: str) -> builtins.list[AliasMove]:
        """Every move of alias ``name``, oldest first."""
        raise NotImplementedError

    def aliases(self) -> dict[str, int]:
        """Every alias and the version number it points at now."""
        raise NotImplementedError

    def verify(self) -> builtins.list[str]:
        """Check every artifact of every version; one line per problem (empty: all good)."""
        raise NotImplementedError

    def exists(self) -> bool:
        """True if there is a registry there (a local folder with an index; a server)."""
        raise NotImplementedError

    # -- derived, the same for every backend --------------------------------------------

    def aliases_of(self, version: ModelVersion) -> builtins.list[str]:
        """The aliases that point at ``version`` now, sorted."""
        return sorted(n for n, number in self.aliases().items() if number == version.number)

    def alias_at(self, name: str, when: datetime) -> ModelVersion | None:
        """The version alias ``name`` pointed at, at time ``when`` (naive = UTC).

        None if the alias did not exist yet then; :class:`ModelNotFoundError` if it never did.
        """
        at = as_utc(when)
        current: int | None = None
        for move in self.alias_history(name):
            if move.at > at:
                break
            current = move.to_version
        return None if current is None else self.resolve(str(current))


def open_registry(
    location: str | Path, *, create: bool = True, token: str | None = None
) -> Registry:
    """The registry at a folder or URL (``token`` default ``$ADT_REGISTRY_TOKEN``)."""
    if is_url(location):
        from adt.registry.http import HttpRegistry

        return HttpRegistry(str(location), token=token or os.environ.get(TOKEN_ENV))
    from adt.registry.store import LocalRegistry

    return LocalRegistry(Path(location), create=create)

"""The one registry interface: the abstract :class:`Registry`, which both backends implement.

:func:`adt.registry.factory.open_registry` opens the backend a location names: a folder (the
embedded :class:`~adt.registry.store.LocalRegistry`) or an ``http(s)://`` URL of an
``adt serve`` (:class:`~adt.registry.http.HttpRegistry`). Code that takes a ``Registry``
works with either. This module imports neither backend.
"""

from __future__ import annotations

import builtins
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Collection
from datetime import datetime

from adt.errors import (
    ArtifactNotFoundError,
    InvalidModelError,
    InvalidNameError,
    KernelDataError,
    RegistryError,
)
from adt.registry.layout import validate_alias, validate_file_name, validate_ref
from adt.registry.metadata import AliasMove, ModelMetadata, ModelVersion, as_utc


def check_registration(files: dict[str, bytes], metadata: ModelMetadata) -> None:
    """What every backend refuses before registering: no files, an unsafe file name, bytes
    or metadata of the wrong type, a non-finite metric, kernel data that does not decode
    (:func:`check_kernel_files`)."""
    check_metadata(metadata)
    if not files:
        raise RegistryError("a model version needs at least one artifact file")
    for name, data in files.items():
        validate_file_name(name)
        if not isinstance(data, bytes):
            raise TypeError(f"artifact {name!r} must be bytes, not {type(data).__name__}")
    check_kernel_files(files.keys(), files.__getitem__)


def check_who(who: str) -> None:
    """Refuse an empty or multi-line ``who`` of an alias move (:class:`InvalidNameError`)."""
    if not who or "\n" in who:
        raise InvalidNameError(f"invalid 'who' {who!r}: give a non-empty single line")


def check_metadata(metadata: ModelMetadata) -> None:
    """Refuse metadata of the wrong type and non-finite validation metrics
    (:class:`InvalidModelError`; stored versions may hold them, new ones may not)."""
    if not isinstance(metadata, ModelMetadata):
        raise TypeError(f"metadata must be a ModelMetadata, not {type(metadata).__name__}")
    bad = sorted(k for k, v in metadata.validation_metrics.items() if not math.isfinite(v))
    if bad:
        raise InvalidModelError(f"validation metric(s) {', '.join(bad)} not finite: "
                                + ", ".join(f"{k}={metadata.validation_metrics[k]!r}"
                                            for k in bad))


def check_kernel_files(names: Collection[str], read: Callable[[str], bytes]) -> None:
    """Refuse kernel data no truck could load: ``kernel.npz`` without ``kernel.json`` or the
    other way round, or a pair that ``adt.sideslip.kernel_format.decode`` refuses (the one
    reader of the format: the runtime's). ``names``: the version's artifact names; ``read``:
    the bytes of one of them (called for the kernel files only). Versions without kernel
    files pass."""
    from adt.sideslip.kernel_format import JSON_NAME, NPZ_NAME, decode

    present = [name for name in (NPZ_NAME, JSON_NAME) if name in names]
    if not present:
        return
    if len(present) == 1:
        missing = JSON_NAME if present == [NPZ_NAME] else NPZ_NAME
        raise InvalidModelError(f"kernel data needs both {NPZ_NAME} and {JSON_NAME}: "
                                f"{missing} is missing")
    try:
        decode(read(NPZ_NAME), read(JSON_NAME))
    except KernelDataError as exc:
        raise InvalidModelError(f"kernel data no truck can load: {exc}") from None


class Registry(ABC):
    """Immutable versions v1, v2, ... and audited aliases, on a folder or a server.

    Open one with :func:`~adt.registry.factory.open_registry` (``open_registry(folder)``,
    ``open_registry("https://host/...", token=...)``); the folder backend is
    :class:`~adt.registry.store.LocalRegistry`, the served one
    :class:`~adt.registry.http.HttpRegistry`.

    Notes
    -----
    A version never half-exists: its artifacts (stored by sha256) and its index row are
    written before it is listed. Aliases (``production``, ``site-<name>``) point at one
    version each; every move is kept with who made it and when (:meth:`alias_history`).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from adt.registry import ModelMetadata, open_registry
    >>> reg = open_registry(Path(tempfile.mkdtemp()) / "registry")
    >>> v1 = reg.register({"notes.json": b"{}"}, ModelMetadata(method="exact", labels="truth"))
    >>> _ = reg.set_alias("v1", "production")
    >>> reg.resolve("production").name
    'v1'
    """

    #: Where it lives: the folder, or the server's base URL.
    location: str
    #: How messages name it (a server: :data:`~adt.registry.layout.SERVED_NAME`).
    display_name: str

    def register(
        self,
        files: dict[str, bytes],
        metadata: ModelMetadata,
        *,
        request_id: str | None = None,
        who: str | None = None,
        token: str | None = None,
    ) -> ModelVersion:
        """Store ``files`` as the next version and return it.

        Parameters
        ----------
        files
            Artifact name -> bytes (``kernel.npz``, ``kernel.json``, reports); stored by
            sha256.
        metadata
            What the version is (method, labels, metrics); its metrics must be finite.
        request_id
            A retry with the same id returns the version made the first time.
        who
            Who registers it (default: the login name, or the server token's name).
        token
            The name of the server token that authorised it, recorded with it (a server
            passes it; a client's is its own bearer token's, so the HTTP backend ignores it).

        Returns
        -------
        ModelVersion
            The new version (``v<n>``, contiguous), listed only once all of it is stored.

        Raises
        ------
        RegistryError
            Both backends refuse alike first (:func:`check_registration`: unreadable kernel
            data, non-finite metrics, bad names).
        """
        check_registration(files, metadata)
        return self._register(files, metadata, request_id, who, token)

    @abstractmethod
    def _register(self, files: dict[str, bytes], metadata: ModelMetadata,
                  request_id: str | None, who: str | None, token: str | None) -> ModelVersion:
        """The backend's :meth:`register`, once ``files`` and ``metadata`` passed the checks."""

    @abstractmethod
    def resolve(self, ref: str) -> ModelVersion:
        """The version that ``ref`` (``v3``, ``3`` or an alias) names."""

    def read(self, version: ModelVersion, name: str) -> bytes:
        """The bytes of artifact ``name`` of ``version``, checked against its sha256.

        Raises :class:`ArtifactNotFoundError` if the version has no such file and
        :class:`IntegrityError` if the stored object is missing or changed.
        """
        validate_file_name(name)
        digest = version.files.get(name)
        if digest is None:
            have = ", ".join(sorted(version.files)) or "none"
            raise ArtifactNotFoundError(f"{version.name} has no file {name!r} (has: {have})")
        return self._read(version, name, digest)

    @abstractmethod
    def _read(self, version: ModelVersion, name: str, digest: str) -> bytes:
        """The backend's :meth:`read` of the object ``digest`` (artifact ``name``), checked
        against that sha256."""

    @abstractmethod
    def list(self) -> builtins.list[ModelVersion]:
        """Every version, oldest first."""

    def set_alias(
        self,
        ref: str,
        name: str,
        who: str | None = None,
        *,
        only_if_at: int | str | None = "any",
        token: str | None = None,
    ) -> None:
        """Point alias ``name`` at ``ref``, recording the move (``who`` and ``token`` as for
        :meth:`register`); ``only_if_at`` (a version number, or None for "not set yet") makes
        it a compare-and-swap."""
        validate_alias(name)
        validate_ref(ref)
        if who is not None:
            check_who(who)
        self._set_alias(ref, name, who, only_if_at, token)

    @abstractmethod
    def _set_alias(self, ref: str, name: str, who: str | None, only_if_at: int | str | None,
                   token: str | None) -> None:
        """The backend's :meth:`set_alias`, once ``ref``, ``name`` and ``who`` passed."""

    @abstractmethod
    def alias_history(self, name: str) -> builtins.list[AliasMove]:
        """Every move of alias ``name``, oldest first."""

    @abstractmethod
    def aliases(self) -> dict[str, int]:
        """Every alias and the version number it points at now."""

    @abstractmethod
    def verify(self) -> builtins.list[str]:
        """Check every artifact of every version; one line per problem (empty: all good)."""

    @abstractmethod
    def exists(self) -> bool:
        """True if there is a registry there (a local folder with an index; a server)."""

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

"""The model registry: immutable versions v1, v2, ... and movable, audited aliases.

Layout under the root folder::

    index.sqlite3          versions, artifacts, aliases, alias moves (WAL mode)
    objects/ab/abcdef...   artifact bytes, named by their sha256, read-only

A registration first writes the artifact objects (each crash safe on its own), then inserts
the version row and its artifact rows in one ``BEGIN IMMEDIATE`` transaction that also picks
the next number. A process killed at any point leaves either the whole version or none of it;
objects without a version are garbage that :meth:`LocalRegistry.gc` removes.

Test-only hook: when the environment variable ``ADT_REGISTRY_TEST_PAUSE_AFTER_OBJECTS`` holds
a number of seconds, :meth:`LocalRegistry.register` sleeps that long after writing the objects and
the rows, before the commit, so that a test can kill it there. Do not set it otherwise.
"""

from __future__ import annotations

import builtins
import getpass
import os
import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

from adt.errors import (
    IntegrityError,
    InvalidNameError,
    ModelNotFoundError,
    RegistryError,
    RegistryNotFoundError,
    first_line,
)
from adt.registry.base import (
    Registry,
    check_kernel_files,
    check_metadata,
    check_who,
)
from adt.registry.index import create_schema, initialise
from adt.registry.layout import (
    OBJECTS_DIR,
    alias_target,
    artifact_rows,
    index_path,
    validate_alias,
    validate_file_name,
    validate_ref,
    version_number,
)
from adt.registry.metadata import AliasMove, ModelMetadata, ModelVersion, as_utc, utc_now
from adt.registry.objects import ObjectStore, file_sha256, sha256_hex
from adt.sqlite import connect, opened, transaction

#: Test-only: seconds to sleep between writing the objects and committing the version.
PAUSE_ENV = "ADT_REGISTRY_TEST_PAUSE_AFTER_OBJECTS"


def _to_us(when: datetime) -> int:
    """Microseconds since the Unix epoch (UTC) of ``when``."""
    delta = as_utc(when) - datetime(1970, 1, 1, tzinfo=UTC)
    return (delta.days * 86_400 + delta.seconds) * 1_000_000 + delta.microseconds


def _from_us(us: int) -> datetime:
    return datetime.fromtimestamp(us / 1_000_000, tz=UTC)


def _current_user() -> str:
    try:
        return getpass.getuser()
    except (OSError, KeyError):
        return "unknown"  # no login name in this environment (containers)


def _test_pause_s() -> float:
    raw = os.environ.get(PAUSE_ENV)
    if not raw:
        return 0.0
    try:
        return float(raw)
    except ValueError:
        raise RegistryError(f"{PAUSE_ENV}={raw!r} is not a number of seconds") from None


class LocalRegistry(Registry):
    """An embedded model registry under ``root`` (what ``open_registry(folder)`` opens).

    Parameters
    ----------
    root : the registry folder (created with its index unless ``create`` is False).
    create : False to refuse a folder without an index (:class:`RegistryNotFoundError`).

    >>> import tempfile
    >>> from pathlib import Path
    >>> from adt.registry import ModelMetadata, open_registry
    >>> reg = open_registry(Path(tempfile.mkdtemp()) / "registry")
    >>> v = reg.register({"notes.txt": b"hello"}, ModelMetadata(method="exact", labels="truth"))
    >>> move = reg.set_alias(v.name, "production")
    >>> reg.resolve("production").name, reg.read(v, "notes.txt")
    ('v1', b'hello')
    """

    def __init__(self, root: str | Path, *, create: bool = True) -> None:
        self.root = Path(root)
        self.location = str(self.root)
        #: How messages name this registry (the server names it by its URL instead).
        self.display_name = str(self.root)
        self.index_path = index_path(self.root)
        self.objects = ObjectStore(self.root / OBJECTS_DIR)
        if self.root.exists() and not self.root.is_dir():
            raise RegistryError(f"registry root {self.root} is not a folder")
        self._ready = False
        #: Keep one read connection per thread open (a long-lived server): opening one costs
        #: ~0.7 ms of CPU, a read on an open one ~15 us; each read still sees every commit.
        self.keep_readers = False
        self._readers = threading.local()
        if self.index_path.is_file():
            self._ensure()  # migrates an older schema in place
        elif not create:
            raise RegistryNotFoundError(f"no model registry at {self.root}")
        # otherwise the folder and its index are made by the first write: reading a
        # registry that does not exist yet shows an empty one and creates nothing

    def _ensure(self) -> None:
        """Create (or finish creating, if another process is at it) the folder and index;
        once per instance."""
        if not self._ready:
            self.objects.folder.mkdir(parents=True, exist_ok=True)
            initialise(self.index_path)
            self._ready = True

    @contextmanager
    def _reading(self) -> Iterator[sqlite3.Connection]:
        """A connection for reading: the index, or an empty one in memory if none exists."""
        if self.index_path.is_file():
            self._ensure()  # another process may still be writing the schema
            if not self.keep_readers:
                with opened(self.index_path) as conn:
                    yield conn
                return
            kept: sqlite3.Connection | None = getattr(self._readers, "conn", None)
            if kept is None:
                kept = self._readers.conn = connect(self.index_path)
            try:
                yield kept
            except sqlite3.Error:
                self._readers.conn = None  # a fresh one next time
                kept.close()
                raise
            return
        conn = sqlite3.connect(":memory:")
        try:
            create_schema(conn)
            yield conn
        finally:
            conn.close()

    def __repr__(self) -> str:
        return f"Registry({str(self.root)!r})"

    def exists(self) -> bool:
        """Whether the registry's index exists (it is made by the first write)."""
        return self.index_path.is_file()

    # -- versions ------------------------------------------------------------------------

    def _register(self, files: dict[str, bytes], metadata: ModelMetadata,
                  request_id: str | None, who: str | None, token: str | None) -> ModelVersion:
        """Store ``files`` as the next version (v1, v2, ...) and return it.

        The number is assigned inside the write transaction, so concurrent registrations get
        distinct consecutive numbers. A ``request_id`` seen before returns the version it
        made (a retried request registers once). ``who``/``token`` are recorded with it.
        Raises :class:`ModelNotFoundError` for an unknown ``parent_version``.
        """
        self._ensure()
        digests = {name: self.objects.put(data) for name, data in sorted(files.items())}
        sizes = {name: len(data) for name, data in sorted(files.items())}
        return self._commit(digests, sizes, metadata, request_id, who, token)

    def register_objects(
        self,
        files: dict[str, str],
        metadata: ModelMetadata,
        *,
        request_id: str | None = None,
        who: str | None = None,
        token: str | None = None,
    ) -> ModelVersion:
        """Register a version of objects already stored (file name -> sha256), as the server
        does after the uploads: every object is re-hashed first; a missing or changed one is
        an :class:`IntegrityError` and nothing is registered. The metadata and the kernel
        data are checked as :meth:`register` checks them (:func:`check_registration`)."""
        check_metadata(metadata)
        if not files:
            raise RegistryError("a model version needs at least one artifact file")
        sizes: dict[str, int] = {}
        for name, digest in sorted(files.items()):
            validate_file_name(name)
            sizes[name] = self._uploaded_size(name, digest)
            self.objects.touch(digest)
        check_kernel_files(files.keys(), lambda name: self._uploaded(name, files[name]))
        return self._commit(dict(sorted(files.items())), sizes, metadata, request_id, who, token)

    def _uploaded_size(self, name: str, digest: str) -> int:
        """The size of uploaded object ``digest`` (artifact ``name``), its sha256 verified by
        streaming it (an artifact of any size takes no more memory)."""
        try:
            path = self.objects.path(digest)
            ok = file_sha256(path) == digest
        except FileNotFoundError:
            raise IntegrityError(f"artifact {name!r}: object {digest} was not uploaded") from None
        except ValueError as exc:
            raise InvalidNameError(f"artifact {name!r}: {exc}") from None
        if not ok:
            raise IntegrityError(f"artifact {name!r}: object {digest} does not match its sha256")
        return path.stat().st_size

    def _uploaded(self, name: str, digest: str) -> bytes:
        """The bytes of uploaded object ``digest`` (artifact ``name``), verified."""
        try:
            data = self.objects.get(digest)
        except FileNotFoundError:
            raise IntegrityError(f"artifact {name!r}: object {digest} was not uploaded") from None
        except ValueError as exc:
            raise InvalidNameError(f"artifact {name!r}: {exc}") from None
        if sha256_hex(data) != digest:
            raise IntegrityError(f"artifact {name!r}: object {digest} does not match its sha256")
        return data

    def _commit(
        self,
        digests: dict[str, str],
        sizes: dict[str, int],
        metadata: ModelMetadata,
        request_id: str | None,
        who: str | None,
        token: str | None,
    ) -> ModelVersion:
        actor = who if who is not None else _current_user()
        metadata_json = metadata.model_dump_json()
        pause_s = _test_pause_s()
        try:
            self._ensure()
            with opened(self.index_path) as conn, transaction(conn, write=True):
                if request_id is not None:
                    row = conn.execute(
                        "SELECT version FROM registrations WHERE request_id = ?", (request_id,)
                    ).fetchone()
                    if row is not None:
                        done = self._load(conn, int(row[0]))
                        if done is None or done.files != digests:
                            raise RegistryError(
                                f"request id {request_id!r} was used for another registration"
                            )
                        return done
                (number,) = conn.execute(
                    "SELECT COALESCE(MAX(number), 0) + 1 FROM versions"
                ).fetchone()
                parent = metadata.parent_version
                if parent is not None and not self._exists(conn, parent):
                    raise self._not_found(conn, f"v{parent}", what="parent version")
                conn.execute(
                    "INSERT INTO versions (number, created_at, metadata) VALUES (?, ?, ?)",
                    (number, metadata.created_at.isoformat(), metadata_json),
                )
                conn.executemany(
                    "INSERT INTO artifacts (version, name, sha256, size) VALUES (?, ?, ?, ?)",
                    [(number, name, digests[name], sizes[name]) for name in digests],
                )
                conn.execute(
                    "INSERT INTO registrations (version, request_id, who, token, at_us) "
                    "VALUES (?, ?, ?, ?, ?)",
                    (number, request_id, actor, token, _to_us(utc_now())),
                )
                if pause_s > 0:
                    time.sleep(pause_s)
        except sqlite3.Error as exc:
            raise RegistryError(f"cannot register in {self.display_name}: {exc}") from exc
        return ModelVersion(number=number, metadata=metadata, files=digests, sizes=sizes)

    def registered_by(self, version: ModelVersion) -> tuple[str, str | None] | None:
        """(who, token name) that registered ``version``; None for versions of schema 1."""
        with self._reading() as conn:
            row = conn.execute(
                "SELECT who, token FROM registrations WHERE version = ?", (version.number,)
            ).fetchone()
        return None if row is None else (str(row[0]), row[1])

    def resolve(self, ref: str) -> ModelVersion:
        """The version that ``ref`` names: ``"v3"``, ``"3"`` or an alias.

        Raises :class:`ModelNotFoundError` (one line, listing what exists) if it names nothing
        and :class:`InvalidNameError` if it is neither a number nor a valid alias.
        """
        validate_ref(ref)
        with self._reading() as conn, transaction(conn, write=False):
            number = version_number(conn, ref)
            version = None if number is None else self._load(conn, number)
            if version is None:
                raise self._not_found(conn, ref)
            return version

    def _read(self, version: ModelVersion, name: str, digest: str) -> bytes:
        """The stored object ``digest``; :class:`IntegrityError` if it is missing or changed."""
        path = self.objects.path(digest)
        try:
            data = self.objects.get(digest)
        except FileNotFoundError:
            raise IntegrityError(
                f"artifact {name!r} of {version.name} is missing ({path})"
            ) from None
        if sha256_hex(data) != digest:
            raise IntegrityError(
                f"artifact {name!r} of {version.name} was changed: sha256 mismatch ({path})"
            )
        return data

    def list(self) -> builtins.list[ModelVersion]:
        """Every version, oldest first."""
        with self._reading() as conn, transaction(conn, write=False):
            numbers = [n for (n,) in conn.execute("SELECT number FROM versions ORDER BY number")]
            loaded = [self._load(conn, n) for n in numbers]
        return [v for v in loaded if v is not None]

    # -- aliases -------------------------------------------------------------------------

    def _set_alias(self, ref: str, name: str, who: str | None, only_if_at: int | str | None,
                   token: str | None) -> None:
        """Point alias ``name`` at the version ``ref`` names, recording the move.

        ``who`` defaults to the login name. Pointing an alias where it already points is a
        no-op and adds no history. ``only_if_at`` (a version number, or None for "the alias
        does not exist yet") makes the move a compare-and-swap: if the alias points elsewhere
        by then, :class:`RegistryError` is raised and nothing moves. ``token``: the name of
        the server token that authorised the move, kept in the history.
        """
        actor = who if who is not None else _current_user()
        check_who(actor)
        self._ensure()
        with opened(self.index_path) as conn, transaction(conn, write=True):
            target = self._resolve_number(conn, ref)
            current = alias_target(conn, name)
            if only_if_at != "any" and current != only_if_at:
                now = "nothing" if current is None else f"v{current}"
                raise RegistryError(
                    f"alias '{name}' moved to {now} meanwhile; not moving it to v{target}"
                )
            if current == target:
                return
            conn.execute(
                "INSERT INTO aliases (name, version) VALUES (?, ?) "
                "ON CONFLICT(name) DO UPDATE SET version = excluded.version",
                (name, target),
            )
            conn.execute(
                "INSERT INTO alias_moves (name, from_version, to_version, who, at_us, token) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (name, current, target, actor, _to_us(utc_now()), token),
            )

    def alias_history(self, name: str) -> builtins.list[AliasMove]:
        """Every move of alias ``name``, oldest first (:class:`ModelNotFoundError` if none)."""
        validate_alias(name)
        with self._reading() as conn, transaction(conn, write=False):
            rows = conn.execute(
                "SELECT from_version, to_version, who, at_us, token FROM alias_moves "
                "WHERE name = ? ORDER BY at_us, id",
                (name,),
            ).fetchall()
            if not rows:
                raise self._not_found(conn, name, what="alias")
        return [
            AliasMove(alias=name, from_version=f, to_version=t, who=w, at=_from_us(at), token=k)
            for f, t, w, at, k in rows
        ]

    def aliases_of(self, version: ModelVersion) -> builtins.list[str]:
        """The aliases that point at ``version`` now, sorted."""
        with self._reading() as conn:
            rows = conn.execute(
                "SELECT name FROM aliases WHERE version = ? ORDER BY name", (version.number,)
            ).fetchall()
        return [name for (name,) in rows]

    def aliases(self) -> dict[str, int]:
        """Every alias and the version number it points at now."""
        with self._reading() as conn:
            rows = conn.execute("SELECT name, version FROM aliases ORDER BY name").fetchall()
        return {name: int(number) for name, number in rows}

    # -- integrity -----------------------------------------------------------------------

    def verify(self) -> builtins.list[str]:
        """Check every artifact of every version; one line per problem (empty: all good)."""
        problems: builtins.list[str] = []
        for version in self.list():
            for name, digest in version.files.items():
                path = self.objects.path(digest)
                try:
                    if file_sha256(path) != digest:
                        problems.append(f"artifact {name!r} of {version.name} was changed: "
                                        f"sha256 mismatch ({path})")
                except FileNotFoundError:
                    problems.append(f"artifact {name!r} of {version.name} is missing ({path})")
        return problems

    def gc(self, older_than_s: float = 3600.0, *, dry_run: bool = False
           ) -> builtins.list[Path]:
        """Delete objects no version refers to, and temporary files of interrupted writes.

        Only files older than ``older_than_s`` seconds are touched, so that a registration in
        progress (objects written, row not yet committed) keeps its objects. Returns the
        paths removed (with ``dry_run``: that would be, and nothing is removed).
        """
        with self._reading() as conn:
            referenced = {d for (d,) in conn.execute("SELECT DISTINCT sha256 FROM artifacts")}
        cutoff = time.time() - older_than_s
        removed: builtins.list[Path] = []
        for digest in builtins.list(self.objects.digests()):
            if digest in referenced:
                continue
            path = self.objects.path(digest)
            try:
                if self.objects.mtime(digest) > cutoff:
                    continue
            except FileNotFoundError:
                continue  # removed by a concurrent gc
            if not dry_run:
                self.objects.remove(digest)
            removed.append(path)
        for tmp in self.objects.stale_temp_files(older_than_s):
            if not dry_run:
                tmp.unlink(missing_ok=True)
            removed.append(tmp)
        return removed

    # -- helpers -------------------------------------------------------------------------

    @staticmethod
    def _exists(conn: sqlite3.Connection, number: int) -> bool:
        row = conn.execute("SELECT 1 FROM versions WHERE number = ?", (number,)).fetchone()
        return row is not None

    def _resolve_number(self, conn: sqlite3.Connection, ref: str) -> int:
        number = version_number(conn, ref)
        if number is None or not self._exists(conn, number):
            raise self._not_found(conn, ref)
        return number

    def _load(self, conn: sqlite3.Connection, number: int) -> ModelVersion | None:
        row = conn.execute("SELECT metadata FROM versions WHERE number = ?", (number,)).fetchone()
        if row is None:
            return None
        artifacts = artifact_rows(conn, number)
        try:
            metadata = ModelMetadata.model_validate_json(row[0])
        except ValueError as exc:
            raise RegistryError(f"v{number} in {self.display_name} has unreadable metadata: "
                                f"{first_line(exc)}") from exc
        return ModelVersion(
            number=number,
            metadata=metadata,
            files={name: sha for name, sha, _ in artifacts},
            sizes={name: size for name, _, size in artifacts},
        )

    def _not_found(
        self, conn: sqlite3.Connection, ref: str, what: str = "model"
    ) -> ModelNotFoundError:
        (low, high, count) = conn.execute(
            "SELECT MIN(number), MAX(number), COUNT(*) FROM versions"
        ).fetchone()
        names = [n for (n,) in conn.execute("SELECT name FROM aliases ORDER BY name")]
        if count == 0:
            have = "the registry is empty"
        elif low == high:
            have = f"have v{low}"
        else:
            have = f"have v{low}..v{high}"
        alias_part = f"; aliases: {', '.join(names)}" if names else ""
        return ModelNotFoundError(
            f"no {what} {ref!r} in {self.display_name} ({have}{alias_part})"
        )


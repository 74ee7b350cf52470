"""Content-addressed artifact files: ``objects/ab/abcdef...`` named by their sha256.

Writes are crash safe: the bytes go to a temporary file in the target folder, are fsynced, and
are moved into place with :func:`os.replace`, so an object file is either absent or complete.
An object that no version refers to is garbage and harmless (see ``LocalRegistry.gc``).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import stat
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from adt.atomic import fsync_folder
from adt.registry.layout import SHA256_PATTERN, object_path

#: Prefix of the temporary files that :meth:`ObjectStore.put` writes before renaming them.
TEMP_PREFIX = ".tmp-"


def sha256_hex(data: bytes) -> str:
    """The sha256 digest of ``data`` in lower-case hex."""
    return hashlib.sha256(data).hexdigest()


def file_sha256(path: Path) -> str:
    """The sha256 digest of the file at ``path`` in lower-case hex, read in 1 MiB blocks (the
    memory it takes does not grow with the file)."""
    with path.open("rb") as handle:
        return hashlib.file_digest(handle, "sha256").hexdigest()


class ObjectStore:
    """Artifact bytes under ``folder``, one read-only file per distinct content."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def path(self, digest: str) -> Path:
        """Where the object with this sha256 lives (the digest is checked, so it stays inside)."""
        return object_path(self.folder, digest)

    def put(self, data: bytes) -> str:
        """Store ``data`` (if not there intact already) and return its sha256."""
        digest = sha256_hex(data)
        target = self.path(digest)
        if self._intact(target, digest):
            # Refresh its age so that a concurrent gc's grace period protects it until the
            # version that now refers to it is committed (another user's object: not renewed).
            with contextlib.suppress(PermissionError):
                os.utime(target)
            return digest
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=TEMP_PREFIX, dir=target.parent)
        tmp = Path(tmp_name)
        try:
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
            tmp.chmod(stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
            os.replace(tmp, target)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        fsync_folder(target.parent, strict=True)
        return digest

    def touch(self, digest: str) -> None:
        """Refresh an object's age (gc's grace period), where this user may."""
        with contextlib.suppress(PermissionError, FileNotFoundError):
            os.utime(self.path(digest))

    def begin(self, digest: str) -> PendingObject:
        """A crash-safe writer of the object ``digest``: feed it chunks, then
        :meth:`PendingObject.commit` (checks the sha256) or :meth:`PendingObject.abort`."""
        target = self.path(digest)
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=TEMP_PREFIX, dir=target.parent)
        return PendingObject(digest, target, Path(tmp_name), fd)

    def intact(self, digest: str) -> bool:
        """True if the object is present and its bytes match its sha256."""
        return self._intact(self.path(digest), digest)

    def get(self, digest: str) -> bytes:
        """The stored bytes (unverified; raises FileNotFoundError if absent)."""
        return self.path(digest).read_bytes()

    def _intact(self, target: Path, digest: str) -> bool:
        try:
            return file_sha256(target) == digest
        except FileNotFoundError:
            return False

    def digests(self) -> Iterator[str]:
        """The sha256 of every object file present (by file name, not re-hashed)."""
        for path in self.folder.glob("??/*"):
            if SHA256_PATTERN.fullmatch(path.name) and path.parent.name == path.name[:2]:
                yield path.name

    def remove(self, digest: str) -> None:
        """Delete one object file (absent is fine)."""
        self.path(digest).unlink(missing_ok=True)

    def stale_temp_files(self, older_than_s: float) -> list[Path]:
        """Temporary files left by interrupted writes, older than ``older_than_s`` seconds."""
        cutoff = time.time() - older_than_s
        stale = []
        for path in self.folder.glob(f"??/{TEMP_PREFIX}*"):
            try:
                if path.stat().st_mtime <= cutoff:
                    stale.append(path)
            except FileNotFoundError:
                continue  # renamed into place by a writer meanwhile
        return stale

    def mtime(self, digest: str) -> float:
        """Last modification time of an object file (seconds since the epoch)."""
        return self.path(digest).stat().st_mtime


class PendingObject:
    """An object being written from a stream; it exists under its name only once whole and
    verified (the bytes sit in a temporary file until then)."""

    def __init__(self, digest: str, target: Path, tmp: Path, fd: int) -> None:
        self.digest, self.target, self.tmp = digest, target, tmp
        self.size = 0
        self._hash = hashlib.sha256()
        self._handle = os.fdopen(fd, "wb")

    def write(self, chunk: bytes) -> None:
        """Append ``chunk``."""
        self._handle.write(chunk)
        self._hash.update(chunk)
        self.size += len(chunk)

    def commit(self) -> bool:
        """Move the bytes into place if their sha256 is the one announced (True), else drop
        them (False)."""
        try:
            self._handle.flush()
            os.fsync(self._handle.fileno())
            self._handle.close()
            if self._hash.hexdigest() != self.digest:
                self.tmp.unlink(missing_ok=True)
                return False
            self.tmp.chmod(stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
            os.replace(self.tmp, self.target)
        except BaseException:
            self.abort()
            raise
        fsync_folder(self.target.parent, strict=True)
        return True

    def abort(self) -> None:
        """Drop what was written."""
        with contextlib.suppress(OSError):
            self._handle.close()
        self.tmp.unlink(missing_ok=True)

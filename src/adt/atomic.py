"""Atomic output: a file or a folder is written to a temporary one beside the target, then
renamed into place, so a reader sees the old one or the whole new one, never a part.

Standard library only: every package (the truck-side ``sideslip`` included) may use it.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

TEMP_PREFIX = ".tmp-"
"""Temporary files start with this: a leftover of a killed writer is easy to find."""

OWNER_FILE = ".owner"
"""In a folder being built: ``"<host> <pid>"`` of its writer (:func:`remove_stale_temp_folders`)."""


@contextlib.contextmanager
def atomic_output(path: str | Path, permissions: int | None = None) -> Iterator[BinaryIO]:
    """A binary file to write ``path``'s new content into; on a clean exit it replaces
    ``path``, on an exception (Ctrl-C included) it is removed and ``path`` is untouched.

    ``permissions`` (e.g. ``0o600`` for secrets) default to what a new file gets under the
    process's umask.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f"{TEMP_PREFIX}{target.name}.", dir=target.parent)
    try:
        if permissions is None:
            permissions = 0o666 & ~_umask()
        os.fchmod(fd, permissions)
        with os.fdopen(fd, "wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_folder(target.parent)


def write_atomic(path: str | Path, data: bytes, permissions: int | None = None) -> None:
    """Replace ``path``'s content with ``data`` atomically (see :func:`atomic_output`)."""
    with atomic_output(path, permissions) as handle:
        handle.write(data)


@contextlib.contextmanager
def atomic_folder(path: str | Path, *, replace: bool = False) -> Iterator[Path]:
    """An empty folder beside ``path`` to fill; on a clean exit it becomes ``path``, on an
    exception (Ctrl-C included) it is removed and ``path`` is untouched.

    An existing ``path`` is moved aside and removed after the swap when ``replace`` is True;
    otherwise the rename fails with :class:`OSError` unless ``path`` is an empty folder (so
    of two writers racing for one new folder, the second one fails and can look at the
    first one's). The folder gets the permissions of a new folder under the umask, and holds
    :data:`OWNER_FILE` while it is built, so a killed writer's leftover can be cleaned up.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    aside: Path | None = None
    try:
        (work / OWNER_FILE).write_text(_owner(), encoding="utf-8")
        os.chmod(work, 0o777 & ~_umask())
        yield work
        (work / OWNER_FILE).unlink()
        if replace and target.exists():
            aside = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
            os.rename(target, aside / target.name)
        try:
            os.rename(work, target)
        except OSError:
            if aside is not None:  # put the old one back
                os.rename(aside / target.name, target)
            raise
        fsync_folder(target.parent)
    finally:
        if work.exists():
            shutil.rmtree(work, ignore_errors=True)
        if aside is not None:
            shutil.rmtree(aside, ignore_errors=True)


def remove_stale_temp_folders(parent: str | Path) -> list[Path]:
    """Remove the folders in ``parent`` that a killed :func:`atomic_folder` writer on this
    host left (its process is gone, or it is ownerless and older than a minute); returns
    what was removed. Another host's or a live writer's folders stay."""
    removed = []
    here = socket.gethostname()
    folder = Path(parent)
    for tmp in (sorted(folder.glob(".*.tmp-*")) + sorted(folder.glob(".*.old-*"))
                + sorted(folder.glob(".*.broken-*"))):  # .broken-: older adt's aside folders
        if not tmp.is_dir():
            continue
        try:
            host, pid = (tmp / OWNER_FILE).read_text(encoding="utf-8").split()
        except (OSError, ValueError):  # no owner yet (just made) or a folder set aside
            host, pid = "", ""
            if _age_s(tmp) < 60.0:
                continue
        if host and (host != here or (pid.isdigit() and _alive(int(pid)))):
            continue
        shutil.rmtree(tmp, ignore_errors=True)
        removed.append(tmp)
    return removed


def _owner() -> str:
    return f"{socket.gethostname()} {os.getpid()}\n"


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def fsync_folder(folder: Path, *, strict: bool = False) -> None:
    """Make a rename in ``folder`` durable where the file system allows it; ``strict``: an
    :class:`OSError` where it does not. A no-op where folders cannot be opened (not POSIX)."""
    if os.name != "posix":
        return
    try:
        dir_fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:
        if strict:
            raise


def _age_s(path: Path) -> float:
    try:
        return time.time() - path.stat().st_mtime
    except OSError:
        return 0.0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True

"""Atomic file output: written to a temporary file beside the target, flushed to disk, then
renamed into place, so a reader sees the old file or the whole new one, never a part.

Standard library only: every package (the truck-side ``sideslip`` included) may use it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

TEMP_PREFIX = ".tmp-"
"""Temporary files start with this: a leftover of a killed writer is easy to find."""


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
            umask = os.umask(0)
            os.umask(umask)
            permissions = 0o666 & ~umask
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
    with contextlib.suppress(OSError):  # make the rename itself durable where we can
        dir_fd = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def write_atomic(path: str | Path, data: bytes, permissions: int | None = None) -> None:
    """Replace ``path``'s content with ``data`` atomically (see :func:`atomic_output`)."""
    with atomic_output(path, permissions) as handle:
        handle.write(data)

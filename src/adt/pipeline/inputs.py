"""Input files are regular files: special files are refused before anything reads them.

A character device (``/dev/zero``), a FIFO nobody writes to, a socket or a block device
would make hashing or reading never end (or read a disk); :func:`check_regular` refuses them
with one line naming the file, before ingest opens anything. Folders pass (a rosbag2 bag is
one; :func:`adt.pipeline.mcap.rosbag2.bag_split_files` checks each file it lists the same
way), and so do paths that do not exist (the reader says "cannot open").
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from adt.errors import InputFileError

_KINDS = (
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
)


def special_kind(mode: int) -> str | None:
    """What a file of ``st_mode`` ``mode`` is when it is neither a regular file nor a
    folder (``"a FIFO (named pipe)"``, ...), else None."""
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return None
    for test, kind in _KINDS:
        if test(mode):
            return kind
    return "not a regular file"


def check_regular(path: str | Path, where: str = "") -> None:
    """Raise :class:`InputFileError` when ``path`` (symbolic links followed) is a special
    file; folders and missing paths pass. Only ``os.stat`` is called: nothing is opened."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return  # missing or unreadable: the reader names why
    kind = special_kind(mode)
    if kind is not None:
        raise InputFileError(str(path), where, f"{kind}, not a regular file: refused before "
                             "reading (it may never end)")


def check_inputs(paths: list[str | Path] | tuple[str | Path, ...]) -> None:
    """:func:`check_regular` on each input, in order (the first special file raises)."""
    for p in paths:
        check_regular(p)

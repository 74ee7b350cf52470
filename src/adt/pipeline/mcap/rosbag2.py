"""rosbag2 folders: ``metadata.yaml`` and its split files, read as one recording.

MCAP storage is read by :mod:`adt.pipeline.mcap.reader` (all split files, in the order the
metadata lists them); SQLite storage (``.db3``) by :mod:`adt.pipeline.mcap.rosbag2_sqlite` through
the ``rosbags`` library. A ``.db3`` file given alone is read as its folder's bag when the
folder's ``metadata.yaml`` lists it (:func:`bag_root`), else as a bag of one file.
"""

from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from adt.errors import InputFileError
from adt.pipeline.inputs import special_kind
from adt.pipeline.site import SiteConfig
from adt.pipeline.source_signals import SourceSignals

BAG_METADATA = "metadata.yaml"
MAX_METADATA_BYTES = 4 << 20
"""Largest ``metadata.yaml`` read [bytes]."""
MAX_SPLIT_FILES = 10_000
"""Most split files one bag may list."""


class BagInfo(BaseModel):
    """What adt needs of ``rosbag2_bagfile_information`` (other keys are kept, unread)."""

    model_config = ConfigDict(extra="allow", frozen=True)

    version: int = Field(ge=1, le=100)
    storage_identifier: str = Field(min_length=1, max_length=64)
    relative_file_paths: list[str] = Field(min_length=1, max_length=MAX_SPLIT_FILES)
    compression_format: str = ""
    compression_mode: str = ""


def is_rosbag2(path: str | Path) -> bool:
    """Whether ``path`` is a folder (a rosbag2 bag is one)."""
    return Path(path).is_dir()


def bag_info(path: str | Path) -> BagInfo:
    """The parsed ``metadata.yaml`` of the bag folder ``path``; :class:`InputFileError` naming
    the file and key for a folder that is not a bag."""
    root = Path(path)
    meta = root / BAG_METADATA
    if not meta.is_file():
        raise InputFileError(str(root), "", f"a folder but not a rosbag2 bag (no {BAG_METADATA})")
    try:
        raw = meta.read_bytes()
    except OSError as exc:
        raise InputFileError(str(meta), "", f"cannot read: {exc.strerror or exc}") from exc
    if len(raw) > MAX_METADATA_BYTES:
        raise InputFileError(str(meta), "", f"larger than {MAX_METADATA_BYTES} bytes")
    try:
        doc: Any = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else ""
        why = str(getattr(exc, "problem", None) or type(exc).__name__)
        raise InputFileError(str(meta), where, f"not valid YAML: {why}") from None
    except (ValueError, RecursionError, MemoryError) as exc:  # deep nesting, huge numbers
        raise InputFileError(str(meta), "", f"not valid YAML ({type(exc).__name__})") from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise InputFileError(str(meta), "", "no 'rosbag2_bagfile_information' mapping")
    try:
        return BagInfo.model_validate(info)
    except ValidationError as exc:
        first = exc.errors()[0]
        key = ".".join(str(x) for x in first["loc"])
        raise InputFileError(str(meta), f"rosbag2_bagfile_information.{key}",
                             first["msg"]) from None
    except RecursionError:
        raise InputFileError(str(meta), "", "nested too deep") from None


def bag_split_files(path: str | Path, info: BagInfo | None = None) -> list[Path]:
    """The bag's split files in order, the list checked before any file is opened: each
    lies inside the folder (no absolute path, no ``..``, no symbolic link out of it), is
    listed once, exists and is a regular file (a FIFO or device is refused: reading it may
    never end); at most :data:`MAX_SPLIT_FILES` (:class:`BagInfo`)."""
    root = Path(path)
    info = info or bag_info(root)
    meta = str(root / BAG_METADATA)
    base = root.resolve()
    seen: dict[Path, int] = {}
    out: list[Path] = []
    for k, rel in enumerate(info.relative_file_paths):
        where = f"relative_file_paths[{k}]"
        rp = Path(rel)
        if rp.is_absolute() or ".." in rp.parts or not rel.strip():
            raise InputFileError(meta, where, f"'{rel}' is not a file inside the bag folder")
        f = root / rp
        real = f.resolve()
        if real == base or base not in real.parents:
            raise InputFileError(meta, where, f"'{rel}' leads out of the bag folder")
        if real in seen:
            raise InputFileError(meta, where, f"'{rel}' is listed twice (first as "
                                 f"relative_file_paths[{seen[real]}])")
        seen[real] = k
        try:
            mode = os.stat(f).st_mode
        except OSError:
            raise InputFileError(meta, where, f"'{rel}' is listed but not in the folder"
                                 ) from None
        kind = special_kind(mode)
        if kind is not None or not stat.S_ISREG(mode):
            raise InputFileError(meta, where, f"'{rel}' is {kind or 'a folder'}, not a "
                                 "regular file")
        out.append(f)
    return out


def bag_sha256(path: str | Path) -> tuple[str, int]:
    """sha256 (hex) over the bag's ``metadata.yaml`` and split files (names and bytes), and
    their total size [bytes]."""
    root = Path(path)
    files = [root / BAG_METADATA, *bag_split_files(root)]
    h = hashlib.sha256()
    size = 0
    for f in files:
        h.update(f.name.encode() + b"\0")
        with open(f, "rb") as fh:
            while block := fh.read(1 << 20):
                h.update(block)
                size += len(block)
    return h.hexdigest(), size


def bag_root(path: str | Path) -> Path | None:
    """The bag folder of a ``.db3`` file whose folder's ``metadata.yaml`` lists it, else None
    (a folder, or a file of no bag)."""
    p = Path(path)
    if p.is_dir() or not p.name.lower().endswith(".db3"):
        return None
    meta = p.parent / BAG_METADATA
    if not meta.is_file():
        return None
    listed = {Path(rel).name for rel in bag_info(p.parent).relative_file_paths}
    return p.parent if p.name in listed else None


def read_rosbag2(path: str | Path, site: SiteConfig, dbc: str | Path | None) -> SourceSignals:
    """Read a rosbag2 folder as one recording (see :func:`adt.pipeline.mcap.reader.read_mcap`
    for what comes back): MCAP or SQLite (``sqlite3``) storage."""
    from adt.pipeline.mcap.reader import read_mcap_files

    root = Path(path)
    info = bag_info(root)
    meta = str(root / BAG_METADATA)
    storage = info.storage_identifier
    if storage == "sqlite3":
        from adt.pipeline.mcap.rosbag2_sqlite import read_sqlite_bag

        files = bag_split_files(root, info)  # each listed file inside the folder and there
        src = read_sqlite_bag(root, site, dbc)
        src.counts.warnings.extend(count_warnings(root, info, _sqlite_counts(files)))
        return src
    if storage != "mcap":
        raise InputFileError(meta, "storage_identifier",
                             f"storage '{storage}' is not read (known: mcap, sqlite3)")
    if info.compression_mode and info.compression_mode.upper() not in ("", "NONE"):
        raise InputFileError(meta, "compression_mode", f"'{info.compression_mode}'-compressed "
                             "bags are not read; MCAP's own chunk compression is")
    files = bag_split_files(root, info)
    src = read_mcap_files(files, site, dbc, str(root))
    src.counts.warnings.extend(count_warnings(root, info, _mcap_counts(files)))
    return SourceSignals(src.path, "rosbag2", src.signals, src.counts, src.truth, src.origin,
                         src.lever_arm)


# -- message counts -------------------------------------------------------------------------
#: What the split files hold: per file name, its messages per topic (None: unknown).
FileCounts = dict[str, dict[str, int] | None]


def count_warnings(root: Path, info: BagInfo, actual: FileCounts) -> list[str]:
    """Where ``metadata.yaml``'s ``message_count``, ``topics_with_message_count`` and
    ``files[].message_count`` disagree with what the split files hold (``actual``), one
    warning each naming the key; counts that are no non-negative integers are warned about
    too. A file whose counts cannot be known (an MCAP without a summary) skips the totals."""
    meta = f"{root / BAG_METADATA}"
    extra = info.model_extra or {}
    out: list[str] = []
    known = all(c is not None for c in actual.values())
    topics: dict[str, int] = {}
    for c in actual.values():
        for topic, n in (c or {}).items():
            topics[topic] = topics.get(topic, 0) + n
    total = sum(topics.values())

    def compare(key: str, listed: object, real: int | None) -> None:
        if listed is None:
            return
        if isinstance(listed, bool) or not isinstance(listed, int) or listed < 0:
            out.append(f"{meta}: {key} {str(listed)[:40]!r} is not a message count")
        elif real is not None and listed != real:
            out.append(f"{meta}: {key} is {listed} but the split files hold {real} messages")

    if known:
        compare("message_count", extra.get("message_count"), total)
    listed_topics = extra.get("topics_with_message_count")
    if isinstance(listed_topics, list) and known:
        for k, entry in enumerate(listed_topics[:MAX_SPLIT_FILES]):
            tm = entry.get("topic_metadata") if isinstance(entry, dict) else None
            name = tm.get("name") if isinstance(tm, dict) else None
            if not isinstance(name, str):
                continue
            compare(f"topics_with_message_count[{k}] ({name})",
                    entry.get("message_count"), topics.get(name, 0))
    listed_files = extra.get("files")
    if isinstance(listed_files, list):
        for k, entry in enumerate(listed_files[:MAX_SPLIT_FILES]):
            name = Path(str(entry.get("path", ""))).name if isinstance(entry, dict) else ""
            if name in actual and actual[name] is not None:
                compare(f"files[{k}].message_count ({name})", entry.get("message_count"),
                        sum((actual[name] or {}).values()))
    return out


def _mcap_counts(files: list[Path]) -> FileCounts:
    """Messages per topic of each MCAP split file from its summary's statistics (None for a
    file without them: unindexed or cut)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    out: FileCounts = {}
    for f in files:
        try:
            with open(f, "rb") as fh:
                summary = make_reader(fh).get_summary()
        except (OSError, McapError, ValueError, KeyError, IndexError, EOFError) as exc:
            del exc  # the reader has already judged the file; its counts stay unknown
            summary = None
        if summary is None or summary.statistics is None:
            out[f.name] = None
            continue
        per: dict[str, int] = {}
        for cid, n in summary.statistics.channel_message_counts.items():
            ch = summary.channels.get(cid)
            topic = ch.topic if ch is not None else f"<channel {cid}>"
            per[topic] = per.get(topic, 0) + int(n)
        out[f.name] = per
    return out


def _sqlite_counts(files: list[Path]) -> FileCounts:
    """Messages per topic of each ``.db3`` split file, counted in its ``messages`` table
    (None for a database that cannot be queried)."""
    import sqlite3

    out: FileCounts = {}
    for f in files:
        try:
            con = sqlite3.connect(f"{f.resolve().as_uri()}?mode=ro", uri=True)
            try:
                rows = con.execute("SELECT topics.name, COUNT(*) FROM messages JOIN topics "
                                   "ON messages.topic_id = topics.id GROUP BY topics.name"
                                   ).fetchall()
            finally:
                con.close()
        except sqlite3.Error as exc:
            del exc  # the reader has already judged the file; its counts stay unknown
            out[f.name] = None
            continue
        out[f.name] = {str(name): int(n) for name, n in rows}
    return out

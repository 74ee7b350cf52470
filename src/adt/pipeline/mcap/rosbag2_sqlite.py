"""rosbag2 SQLite storage (``.db3``): a bag folder whose ``metadata.yaml`` names sqlite3, or a
``.db3`` file alone, read through the ``rosbags`` library into the MCAP reader's collector.

rosbags reads the database and deserialises CDR; everything after that is the MCAP path's:
each wanted topic is declared on :class:`adt.pipeline.mcap.reader._Collector` with a batch
decoder, its messages are fed in batches with their log times (the database's ``timestamp``,
ns), and the same field paths, header stamps, CAN frames, counts and error messages apply. A
bag from rosbag2 Iron or later holds its message definitions (``message_definitions``); an
older one is decoded with the standard ROS 2 types of its ``ros_distro`` (Humble when the
bag does not say), and a wanted topic of a type neither knows is refused, naming both.
rosbags' messages are dataclasses, which :mod:`adt.pipeline.fieldpath` walks like
mcap-ros2-support's objects (arrays come as numpy arrays).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from adt.errors import InputFileError
from adt.pipeline.site import SiteConfig
from adt.pipeline.source_signals import SourceSignals

SUFFIX = ".db3"
BATCH = 4096
"""Messages of one topic decoded and stored at a time."""
DEFAULT_DISTRO = "humble"
"""Standard types for a bag without definitions that names no distro: rosbag2 writes the
definitions into the database from Iron on, so such a bag is Humble's or older."""


def is_sqlite_bag_file(path: str | Path) -> bool:
    """Whether ``path`` names a rosbag2 SQLite file (by its ``.db3`` suffix)."""
    return str(path).lower().endswith(SUFFIX)


def read_sqlite_bag(path: str | Path, site: SiteConfig, dbc: str | Path | None,
                    name: str | None = None) -> SourceSignals:
    """Read a rosbag2 folder of SQLite storage, or one ``.db3`` file, as one recording named
    ``name`` (default ``path``); see :func:`adt.pipeline.mcap.reader.read_mcap` for what comes
    back. Raises :class:`InputFileError` for a database that cannot be read and
    :class:`~adt.errors.SignalsMissingError` for signals the bag lacks."""
    from rosbags.rosbag2 import Reader, ReaderError

    from adt.pipeline.mcap.reader import _assemble, _Collector, _topics_for

    p = str(path)
    want_can = any(sm.can is not None for sm in site.signals.values())
    col = _Collector(p, _topics_for(site), site.can_topics, want_can)
    try:
        with Reader(Path(path)) as reader:
            _collect(reader, col, p)
    except ReaderError as exc:  # its text names the file again: said once
        here = str(Path(path))
        why = str(exc).replace(f"{here}/", "").replace(f" '{here}'", "").replace(f" {here}", "")
        raise InputFileError(p, "", f"not a readable rosbag2 SQLite bag: {why}") from exc
    except _sqlite_errors() as exc:  # apsw: not a database, corrupt pages
        raise InputFileError(p, "", f"not a readable SQLite database: "
                             f"{type(exc).__name__}: {exc}") from exc
    col.path = name or p
    src = _assemble(col, site, dbc)
    return SourceSignals(src.path, "rosbag2", src.signals, src.counts, src.truth, src.origin,
                         src.lever_arm)


def _sqlite_errors() -> tuple[type[BaseException], ...]:
    """What the database layer under rosbags (apsw) raises for a bad file."""
    import apsw

    return (apsw.Error,)


def _collect(reader: Any, col: Any, path: str) -> None:
    """Declare every connection on the collector, then feed the wanted ones' messages."""
    stores = _Stores(reader, path)
    wanted = []
    for conn in reader.connections:
        col.declare(conn.id, conn.topic, conn.msgtype, "cdr",
                    lambda conn=conn: stores.decoder(conn))
        if col.channels[conn.id].decode is not None:
            wanted.append(conn)
        else:  # never read: counted as messages on topics the site does not use
            col.counts.read += conn.msgcount
            col.counts.unknown += conn.msgcount
    if not wanted:
        return
    times: dict[int, list[int]] = {}
    payloads: dict[int, list[bytes]] = {}
    for conn, t, data in reader.messages(connections=wanted):
        ts = times.setdefault(conn.id, [])
        ps = payloads.setdefault(conn.id, [])
        ts.append(int(t))
        ps.append(bytes(data))
        if len(ps) >= BATCH:
            col.messages(conn.id, ts, ps)
            col.record += len(ps)
            times[conn.id], payloads[conn.id] = [], []
    for cid, ps in payloads.items():
        if ps:
            col.messages(cid, times[cid], ps)
            col.record += len(ps)


class _Stores:
    """The typestores of one bag: its own definitions, else its distro's standard types."""

    def __init__(self, reader: Any, path: str) -> None:
        self.reader = reader
        self.path = path
        self._bag: Any = None
        self._standard: Any = None

    def decoder(self, conn: Any) -> Callable[[list[bytes]], list[Any]]:
        """A batch decoder of ``conn``'s CDR payloads into rosbags' message dataclasses."""
        from rosbags.interfaces import MessageDefinitionFormat
        from rosbags.serde import SerdeError

        where = f"topic '{conn.topic}'"
        if conn.msgdef.format == MessageDefinitionFormat.NONE:
            store = self._standard_store()
            if conn.msgtype not in store.types:
                raise InputFileError(
                    self.path, where, f"type '{conn.msgtype}' has no definition in the bag and "
                    f"is not a standard ROS 2 type of {self._distro()}")
        else:
            store = self._bag_store(conn)
        msgtype = conn.msgtype
        deserialize = store.deserialize_cdr

        def decode(batch: list[bytes]) -> list[Any]:
            try:
                return [deserialize(raw, msgtype) for raw in batch]
            except SerdeError as exc:  # the collector's decode errors: one by one, counted
                raise ValueError(str(exc)) from None

        return decode

    def _distro(self) -> str:
        distro = self.reader.ros_distro
        return distro if isinstance(distro, str) and distro else DEFAULT_DISTRO

    def _standard_store(self) -> Any:
        from rosbags.typesys import Stores, get_typestore

        if self._standard is None:
            try:
                which = Stores(f"ros2_{self._distro().lower()}")
            except ValueError:  # a distro rosbags does not know: the oldest with definitions
                which = Stores(f"ros2_{DEFAULT_DISTRO}")
            self._standard = get_typestore(which)
        return self._standard

    def _bag_store(self, conn: Any) -> Any:
        """A store of the definitions the bag holds (registered once per type)."""
        from rosbags.interfaces import MessageDefinitionFormat
        from rosbags.typesys import (
            Stores,
            TypesysError,
            get_types_from_idl,
            get_types_from_msg,
            get_typestore,
        )

        if self._bag is None:
            self._bag = get_typestore(Stores.EMPTY)
        if conn.msgtype in self._bag.types:
            return self._bag
        text = conn.msgdef.data
        try:
            if conn.msgdef.format == MessageDefinitionFormat.MSG:
                types = get_types_from_msg(text, conn.msgtype)
            else:
                sep = "=" * 80 + "\n"
                types = {}
                parts = text.split(sep)[1:] if text.startswith(f"{sep}IDL: ") else [text]
                for part in parts:
                    body = part.split("\n", 1)[1] if part.startswith("IDL: ") else part
                    types.update(get_types_from_idl(body))
            self._bag.register(types)
        except (TypesysError, ValueError, IndexError) as exc:
            raise InputFileError(self.path, f"topic '{conn.topic}'", f"the bag's definition of "
                                 f"'{conn.msgtype}' does not parse: {exc}") from exc
        if conn.msgtype not in self._bag.types:
            raise InputFileError(self.path, f"topic '{conn.topic}'", f"the bag's definition of "
                                 f"'{conn.msgtype}' does not define it")
        return self._bag

"""MCAP adapter: the site's topics and fields as SI time series.

Reads sequentially with mcap's non-seeking reader (:mod:`adt.pipeline.mcap.stream`; chunks
emitted whole and parsed here, so only wanted channels are decoded), so a truncated file
yields what it holds up to the cut plus a warning. JSON channels are decoded a chunk at a
time with one ``json.loads``; ROS 2 CDR channels through mcap-ros2-support's decoder factory,
protobuf channels through mcap-protobuf-support's. Fields are site paths
(:mod:`adt.pipeline.fieldpath`: indices, ``[name=...]`` lookups, quaternion yaw); a message
with a ``header.stamp`` is timed by it unless the site says ``time = "log"``. CAN frames in
the file (``can_msgs/msg/Frame`` channels, or the site's ``can_topics``) are decoded with the
DBC by the same vectorised decoder as a CAN log. A rosbag2 folder's split files are read in
order into one :class:`_Collector` (:func:`read_mcap_files`).
JSON is bounded before Python parses it (:data:`JSON_MAX_DEPTH`, :data:`JSON_MAX_DIGITS`): a
message past the bounds is malformed (counted, warned about), never a RecursionError.
"""

from __future__ import annotations

import difflib
import json
import math
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from numpy.typing import NDArray

from adt.errors import ConfigError, InputFileError, SignalsMissingError, first_line, one_line
from adt.numeric import FloatArray
from adt.pipeline.fieldpath import (
    Attr,
    Step,
    extract,
    field_names,
    parse_path,
    resolve,
    stamp_ns,
)
from adt.pipeline.mcap._compiled import (
    JSON_OK,
    JSON_TOO_DEEP,
    JSON_TOO_MANY_DIGITS,
    join_json,
    json_bounds,
    walk_records,
)
from adt.pipeline.mcap.stream import DamagedChunkError, mcap_records
from adt.pipeline.site import SiteConfig
from adt.pipeline.source_signals import ReadCounts, Series, SourceSignals, to_si

#: What a bad message payload raises in the decoders: json (ValueError, UnicodeDecodeError),
#: CDR (struct.error, IndexError, ValueError, RuntimeError) and mcap (McapError). Anything
#: else is a bug of ours and propagates.
_DECODE_ERRORS: tuple[type[BaseException], ...] = (
    ValueError, TypeError, KeyError, IndexError, AttributeError, RuntimeError, struct.error,
    EOFError, McapError, OverflowError,
)
#: What mcap's record parsers raise on a malformed record (lengths past the data, bad UTF-8).
_RECORD_ERRORS: tuple[type[BaseException], ...] = (
    McapError, EOFError, struct.error, ValueError, IndexError, KeyError, OverflowError,
    MemoryError,
)

JSON_MAX_DEPTH = 64
"""Deepest nesting of arrays and objects accepted in a JSON message."""
JSON_MAX_DIGITS = 300
"""Most digits accepted in one JSON number (mantissa and exponent)."""
JSON_MAX_EXPONENT = 308
"""JSON numbers of magnitude 10**308 or more are refused (a float64 would overflow)."""


_MAGIC = b"\x89MCAP0\r\n"
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x03, 0x04, 0x05
_TRUTH_FIELDS = ("x1", "y1", "psi1", "phi", "omega", "vx", "vy", "alpha", "yaw_rate")
RECORDING_METADATA = "adt.recording"
#: Schemas whose messages are CAN frames (ros2_socketcan records can_msgs/msg/Frame).
CAN_FRAME_SCHEMAS = frozenset({"can_msgs/msg/Frame", "can_msgs/Frame"})
STAMP_JUMP_S = 1.0
"""A header stamp this much later than the one before (and 10 periods) is a jump [s]."""
MAX_TOPICS_KEPT = 10_000
"""Most topics (and their types) of a file kept for error messages."""

#: Builds a channel's batch decoder (payloads -> decoded messages); asked only when wanted.
DecoderFactory = Callable[[], Callable[[list[bytes]], list[Any]]]


@dataclass
class _Wanted:
    """Fields wanted from one topic and the samples collected so far (log times, header
    stamps [ns, -1 where none], values per field, and what the paths met)."""

    fields: list[str]
    times: list[NDArray[np.int64]] = field(default_factory=list)
    stamps: list[NDArray[np.int64]] = field(default_factory=list)
    values: dict[str, list[FloatArray]] = field(default_factory=dict)
    seen: bool = False
    steps: dict[str, tuple[Step, ...]] = field(default_factory=dict)
    misses: dict[str, int] = field(default_factory=dict)
    first_miss: dict[str, str] = field(default_factory=dict)
    quaternion: set[str] = field(default_factory=set)
    not_a_number: dict[str, str] = field(default_factory=dict)
    first_fields: list[str] | None = None
    can: bool = False


_CAN_COLUMNS = ("id", "is_extended", "is_rtr", "is_error", "dlc")


@dataclass
class _Channel:
    topic: str
    encoding: str
    decode: Callable[[list[bytes]], list[Any]] | None
    wanted: _Wanted | None
    first_record: int


class JsonBoundsError(ValueError):
    """A JSON message is nested too deep or holds a number too large for a float."""


def _check_json(text: bytes | NDArray[np.uint8], depth: int = JSON_MAX_DEPTH) -> None:
    """Raise :class:`JsonBoundsError` when ``text`` is past the decoder's bounds."""
    buf = np.frombuffer(text, dtype=np.uint8) if isinstance(text, bytes) else text
    at, why = json_bounds(buf, depth, JSON_MAX_DIGITS, JSON_MAX_EXPONENT)
    if why == JSON_OK:
        return
    if why == JSON_TOO_DEEP:
        raise JsonBoundsError(f"nested deeper than {JSON_MAX_DEPTH} (byte {at})")
    if why == JSON_TOO_MANY_DIGITS:
        raise JsonBoundsError(f"number with more than {JSON_MAX_DIGITS} digits (byte {at})")
    raise JsonBoundsError(f"number out of float range (byte {at})")


def _json_batch(payloads: list[bytes]) -> list[Any]:
    text = b"[" + b",".join(payloads) + b"]"
    _check_json(text, JSON_MAX_DEPTH + 1)
    out = json.loads(text)
    if not isinstance(out, list) or len(out) != len(payloads):  # a payload held a ','-list
        raise ValueError("payloads are not one JSON value each")
    return out


def _fast_dict_field(msgs: list[Any], steps: tuple[Step, ...]) -> FloatArray | None:
    """A plain top-level number of JSON dicts in one numpy call, or None (path walk)."""
    if len(steps) != 1 or not isinstance(steps[0], Attr) or not msgs:
        return None
    if not isinstance(msgs[0], dict):
        return None
    name = steps[0].name
    try:
        out = np.array([m[name] for m in msgs], dtype=np.float64)
    except (KeyError, TypeError, ValueError, OverflowError):
        return None  # some message lacks the field or holds no number: one by one
    return out if out.shape == (len(msgs),) else None


class _Collector:
    """Decodes wanted channels as records arrive."""

    def __init__(self, path: str, topics: dict[str, list[str]],
                 can_topics: tuple[str, ...] = (), want_can: bool = False) -> None:
        self.path = path
        self.topics = {t: _Wanted(fields=f, steps={n: parse_path(n) for n in f})
                       for t, f in topics.items()}
        self.can_topics = set(can_topics)
        self.want_can = want_can
        self.can_wanted: dict[str, _Wanted] = {}
        self.can_parts: dict[str, list[Any]] = {k: [] for k in (*_CAN_COLUMNS, "data", "t")}
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, _Channel] = {}
        self.counts = ReadCounts()
        self.metadata: dict[str, str] | None = None
        self.record = 0  # index of the current top-level record
        self._ros2: Any = None
        self._protobuf: Any = None
        self.stamp_checked: set[str] = set()
        self.topic_types: dict[str, str] = {}  # every topic of the recording -> its type
        self.damaged: list[DamagedChunkError] = []  # chunks skipped as damaged

    def next_file(self, path: str) -> None:
        """The next split file of one recording: its own schema and channel ids."""
        self.path = path
        self.schemas.clear()
        self.channels.clear()
        self.record = 0
        self._ros2 = self._protobuf = None  # their decoders are cached by schema id

    # -- records ------------------------------------------------------------------------
    def schema(self, s: Schema) -> None:
        self.schemas[s.id] = s

    def channel(self, c: Channel) -> None:
        if c.id in self.channels:
            return
        schema = self.schemas.get(c.schema_id)
        type_name = schema.name if schema is not None and schema.name else c.message_encoding
        self.declare(c.id, c.topic, type_name, c.message_encoding, lambda: self._decoder(c))

    def declare(self, cid: int, topic: str, type_name: str, encoding: str,
                decoder: DecoderFactory) -> None:
        """Channel ``cid`` of the current file: ``topic`` of ``type_name`` (a schema name
        such as ``sensor_msgs/msg/Imu``) in ``encoding``; ``decoder()`` is called only when
        the topic is wanted. The MCAP records and the rosbag2 SQLite adapter
        (:mod:`adt.pipeline.mcap.rosbag2_sqlite`) both declare channels this way."""
        if cid in self.channels:
            return
        if len(self.topic_types) < MAX_TOPICS_KEPT:
            self.topic_types.setdefault(topic, type_name)
        wanted = self.topics.get(topic)
        if wanted is None and self.want_can and (
                topic in self.can_topics or type_name in CAN_FRAME_SCHEMAS):
            wanted = self.can_wanted.setdefault(topic, _Wanted(fields=[], can=True))
        decode = None
        if wanted is not None:
            decode = decoder()
            wanted.seen = True
        self.channels[cid] = _Channel(topic, encoding, decode, wanted, self.record)

    def _decoder(self, c: Channel) -> Callable[[list[bytes]], list[Any]]:
        enc = c.message_encoding
        if enc == "json":
            return _json_batch
        if enc == "cdr":
            schema = self.schemas.get(c.schema_id)
            if self._ros2 is None:
                from mcap_ros2.decoder import DecoderFactory

                self._ros2 = DecoderFactory()
            try:
                fn = self._ros2.decoder_for(enc, schema)
            except Exception as exc:  # the vendored IDL parser raises many kinds
                raise InputFileError(
                    self.path, f"record {self.record}, channel '{c.topic}'",
                    f"cannot build a ROS 2 decoder: {exc}",
                ) from exc
            if fn is None:
                raise InputFileError(
                    self.path, f"record {self.record}, channel '{c.topic}'",
                    "CDR channel without a ros2msg schema",
                )
            return lambda payloads: [fn(p) for p in payloads]
        if enc == "protobuf":
            return self._protobuf_decoder(c)
        raise InputFileError(
            self.path, f"record {self.record}, channel '{c.topic}'",
            f"unknown message encoding '{enc}' (known: json, cdr, protobuf)",
        )

    def _protobuf_decoder(self, c: Channel) -> Callable[[list[bytes]], list[Any]]:
        schema = self.schemas.get(c.schema_id)
        where = f"record {self.record}, channel '{c.topic}'"
        if schema is None or schema.encoding != "protobuf":
            raise InputFileError(self.path, where, "protobuf channel without a protobuf schema")
        if self._protobuf is None:
            from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders

            self._protobuf = ProtobufDecoders()
        try:
            fn = self._protobuf.decoder_for("protobuf", schema)
        except Exception as exc:  # descriptor parsing raises DecodeError, TypeError, ...
            raise InputFileError(self.path, where, "cannot build a protobuf decoder: "
                                 f"{first_line(exc, 160)}") from exc
        if fn is None:
            raise InputFileError(self.path, where, "protobuf channel without a protobuf schema")
        from google.protobuf.message import DecodeError

        def decode(payloads: list[bytes]) -> list[Any]:
            try:
                return [fn(p) for p in payloads]
            except DecodeError as exc:
                raise ValueError(f"protobuf: {exc}") from None

        return decode

    def messages(self, cid: int, times: list[int], payloads: list[bytes]) -> None:
        """A batch of messages of one channel (in file order)."""
        n = len(payloads)
        self.counts.read += n
        ch = self.channels.get(cid)
        if ch is None:
            self.counts.malformed += n
            self._warn(f"{n} message(s) on undeclared channel id {cid}")
            return
        if ch.wanted is None or ch.decode is None:
            self.counts.unknown += n
            return
        try:
            msgs = ch.decode(payloads)
        except _DECODE_ERRORS:
            msgs, times = self._decode_one_by_one(ch, times, payloads)
        self.counts.decoded += len(msgs)
        if msgs:
            self._store(ch, np.asarray(times, dtype=np.int64), msgs)

    def _decode_one_by_one(
        self, ch: _Channel, times: list[int], payloads: list[bytes]
    ) -> tuple[list[Any], list[int]]:
        assert ch.decode is not None
        good: list[Any] = []
        kept: list[int] = []
        for t, p in zip(times, payloads, strict=True):
            try:
                good.extend(ch.decode([p]))
                kept.append(t)
            except _DECODE_ERRORS as exc:
                self.counts.malformed += 1
                self._warn(f"record {self.record}: message on '{ch.topic}' not decodable: "
                           f"{one_line(exc, 120)}")
        return good, kept

    def _warn(self, text: str) -> None:
        if len(self.counts.warnings) < 50:
            self.counts.warnings.append(text)

    def meta(self, m: Metadata) -> None:
        if m.name == RECORDING_METADATA:
            self.metadata = dict(m.metadata)

    def chunk(self, c: Chunk) -> None:
        """Walk a chunk's records (compiled); decode each wanted channel's messages at once."""
        data = _chunk_data(self.path, self.record, c)
        buf = np.frombuffer(data, dtype=np.uint8)
        n, overrun, ops, body, length, cid, t = walk_records(buf)
        if overrun:
            raise DamagedChunkError(self.path, f"record {self.record} (chunk)",
                                    "a record overruns its chunk")
        ops, body, length, cid, t = ops[:n], body[:n], length[:n], cid[:n], t[:n]
        for k in np.flatnonzero(ops != _OP_MESSAGE).tolist():
            rec = data[body[k]:body[k] + length[k]]
            if ops[k] not in (_OP_SCHEMA, _OP_CHANNEL):
                continue
            try:
                parsed = (Schema if ops[k] == _OP_SCHEMA else Channel).read(
                    ReadDataStream(BytesIO(rec)))
            except _RECORD_ERRORS as exc:
                kind = "schema" if ops[k] == _OP_SCHEMA else "channel"
                raise InputFileError(self.path, f"record {self.record} (chunk)",
                                     f"malformed {kind} record: {type(exc).__name__}") from exc
            if isinstance(parsed, Schema):
                self.schema(parsed)
            else:
                self.channel(parsed)
        is_msg = ops == _OP_MESSAGE
        short = is_msg & (cid < 0)
        if short.any():
            self.counts.read += int(short.sum())
            self.counts.malformed += int(short.sum())
            self._warn(f"record {self.record}: {int(short.sum())} message(s) too short")
        sel = np.flatnonzero(is_msg & (cid >= 0))
        if sel.size == 0:
            return
        order = sel[np.argsort(cid[sel], kind="stable")]
        ids, first = np.unique(cid[order], return_index=True)
        for cid_k, idx in zip(ids.tolist(), np.split(order, first[1:]), strict=True):
            ch = self.channels.get(cid_k)
            if ch is None or ch.wanted is None or ch.decode is None:
                self.unwanted(cid_k, idx.size)
            elif ch.encoding == "json":
                self._json_batch(ch, cid_k, buf, data, t[idx], body[idx], length[idx])
            else:
                self.messages(cid_k, t[idx].tolist(),
                              [data[b + 22:b + n_] for b, n_ in zip(body[idx].tolist(),
                                                                   length[idx].tolist(),
                                                                   strict=True)])

    def _json_batch(
        self, ch: _Channel, cid: int, buf: NDArray[np.uint8], data: bytes,
        times: NDArray[np.int64], body: NDArray[np.int64], length: NDArray[np.int64],
    ) -> None:
        joined = join_json(buf, body, length)
        try:
            _check_json(joined, JSON_MAX_DEPTH + 1)
            msgs = json.loads(joined.tobytes())
            ok = isinstance(msgs, list) and len(msgs) == times.size
        except ValueError:  # JsonBoundsError and JSONDecodeError included
            ok = False
        if not ok:  # find the bad message(s) one by one
            self.messages(cid, times.tolist(),
                          [data[b + 22:b + n] for b, n in zip(body.tolist(), length.tolist(),
                                                              strict=True)])
            return
        self.counts.read += times.size
        self.counts.decoded += times.size
        self._store(ch, times, msgs)

    def _store(self, ch: _Channel, times: NDArray[np.int64], msgs: list[Any]) -> None:
        w = ch.wanted
        assert w is not None
        if w.first_fields is None and msgs:
            w.first_fields = field_names(msgs[0])
        if isinstance(msgs[0], dict) and "header" not in msgs[0]:
            stamps = np.full(len(msgs), -1, dtype=np.int64)
        else:
            stamps = np.array([-1 if (st := stamp_ns(m)) is None else st for m in msgs],
                              dtype=np.int64)
        if w.can:
            self._store_can(ch.topic, times, stamps, msgs)
            return
        w.times.append(times)
        w.stamps.append(stamps)
        for name in w.fields:
            steps = w.steps[name]
            fast = _fast_dict_field(msgs, steps)
            if fast is None:
                got = extract(msgs, steps)
                fast = got.values
                if got.misses:
                    w.misses[name] = w.misses.get(name, 0) + got.misses
                    if got.first_miss is not None:
                        w.first_miss.setdefault(name, got.first_miss)
                if got.quaternion:
                    w.quaternion.add(name)
                if got.not_a_number is not None:
                    w.not_a_number.setdefault(name, got.not_a_number)
            w.values.setdefault(name, []).append(fast)

    def _store_can(self, topic: str, times: NDArray[np.int64], stamps: NDArray[np.int64],
                   msgs: list[Any]) -> None:
        """CAN frame messages as rows of :class:`~adt.pipeline.can.CanFrames` columns."""
        n = len(msgs)
        cols = {k: np.zeros(n, dtype=np.int64) for k in _CAN_COLUMNS}
        data = np.zeros((n, 64), dtype=np.uint8)
        keep = np.ones(n, dtype=bool)
        for k, m in enumerate(msgs):
            try:
                fid = int(resolve(m, (Attr("id"),)))
                raw = resolve(m, (Attr("data"),))
                payload = bytes(raw) if not isinstance(raw, str) else raw.encode("latin-1")
                flags = [_opt_int(m, name) for name in _CAN_COLUMNS[1:4]]
                dlc = _opt_int(m, "dlc", _opt_int(m, "len", len(payload)))
            except Exception:  # a frame message that is not one (bad id, data of no bytes)
                keep[k] = False
                continue
            if not (0 <= fid <= 0x1FFFFFFF and len(payload) <= 64 and 0 <= dlc <= 64):
                keep[k] = False
                continue
            cols["id"][k] = fid
            for name, val in zip(_CAN_COLUMNS[1:4], flags, strict=True):
                cols[name][k] = val
            cols["dlc"][k] = dlc
            data[k, :len(payload)] = np.frombuffer(payload, dtype=np.uint8)
            # a 29-bit id without the flag (Foxglove-style frames carry none) is extended
            if fid > 0x7FF:
                cols["is_extended"][k] = 1
        bad = int((~keep).sum())
        if bad:
            self.counts.malformed += bad
            self._warn(f"{bad} message(s) on '{topic}' are no CAN frame (id, data); skipped")
        t = np.where(stamps >= 0, stamps, times)[keep]
        for name in _CAN_COLUMNS:
            self.can_parts[name].append(cols[name][keep])
        self.can_parts["data"].append(data[keep])
        self.can_parts["t"].append(t)

    def unwanted(self, cid: int, n: int) -> None:
        """``n`` messages of a channel nobody asked for (or not declared yet)."""
        self.counts.read += n
        if cid in self.channels:
            self.counts.unknown += n
        else:
            self.counts.malformed += n
            self._warn(f"{n} message(s) on undeclared channel id {cid}")

    # -- result -------------------------------------------------------------------------
    def series(self, topic: str, name: str) -> tuple[NDArray[np.int64], FloatArray] | None:
        w = self.topics[topic]
        if not w.seen or not w.times:
            return None
        t = np.concatenate(w.times)
        v = np.concatenate(w.values[name])
        return t, v


def _opt_int(msg: Any, name: str, default: int = 0) -> int:
    """An optional integer or boolean field of a frame message (``default`` when absent)."""
    try:
        return int(resolve(msg, (Attr(name),)))
    except LookupError:
        return default


def _chunk_data(path: str, record: int, c: Chunk) -> bytes:
    where = f"record {record} (chunk)"
    try:
        if c.compression == "zstd":
            import zstandard

            data = zstandard.ZstdDecompressor().decompress(c.data, c.uncompressed_size)
        elif c.compression == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(c.data)
        elif c.compression == "":
            data = bytes(c.data)
        else:
            raise InputFileError(path, where, f"unknown chunk compression '{c.compression}'")
    except InputFileError:
        raise
    except Exception as exc:  # zstandard.ZstdError, lz4's RuntimeError
        raise DamagedChunkError(path, where, f"chunk does not decompress: {exc}") from exc
    if len(data) != c.uncompressed_size:
        raise DamagedChunkError(path, where, f"chunk holds {len(data)} bytes, header says "
                                f"{c.uncompressed_size}")
    if c.uncompressed_crc != 0 and zlib.crc32(data) != c.uncompressed_crc:
        raise DamagedChunkError(path, where, "chunk CRC mismatch (corrupt chunk)")
    return data


def _topics_for(site: SiteConfig) -> dict[str, list[str]]:
    topics: dict[str, list[str]] = {}
    for sm in site.signals.values():
        if sm.mcap is not None:
            topics.setdefault(sm.mcap.topic, []).append(sm.mcap.field)
    if site.truth is not None:
        topics.setdefault(site.truth.topic, []).extend(_TRUTH_FIELDS)
    return topics


def read_mcap(path: str | Path, site: SiteConfig, dbc: str | Path | None = None
              ) -> SourceSignals:
    """Read the site's MCAP quantities from ``path`` (``dbc`` decodes CAN frames in it).

    Returns per-quantity :class:`Series` (t [s since epoch], SI values), the truth when the
    file has ``/truth/state``, and the ``adt.recording`` origin and lever arm when present.
    Raises :class:`InputFileError` for a file that cannot be used and
    :class:`~adt.errors.SignalsMissingError` naming every configured field the file lacks
    or cannot give (with the file's topics).
    """
    return read_mcap_files([Path(path)], site, dbc, str(path))


def read_mcap_files(paths: list[Path], site: SiteConfig, dbc: str | Path | None,
                    name: str) -> SourceSignals:
    """Read MCAP files in order as one recording named ``name`` (a rosbag2 folder's split
    files); see :func:`read_mcap`."""
    want_can = any(sm.can is not None for sm in site.signals.values())
    col = _Collector(str(paths[0]), _topics_for(site), site.can_topics, want_can)
    for path in paths:
        p = str(path)
        col.next_file(p)
        try:
            size = Path(path).stat().st_size
            fh = open(path, "rb")  # noqa: SIM115 - closed below
        except OSError as exc:
            raise InputFileError(p, "", f"cannot open: {exc.strerror or exc}") from exc
        with fh:
            if size == 0:
                raise InputFileError(p, "byte 0", "empty file")
            head = fh.read(len(_MAGIC))
            if head != _MAGIC:
                raise InputFileError(p, "byte 0", "not an MCAP file (bad magic)")
            fh.seek(0)
            _pump(col, fh, p)
    if col.damaged and col.counts.read == 0:  # nothing but damaged chunks: say so
        raise col.damaged[0]
    col.path = name
    return _assemble(col, site, dbc)


def _pump(col: _Collector, fh: Any, p: str) -> None:
    records = mcap_records(fh, col._warn)  # damage in the middle: skipped, warned about
    it = iter(records)
    while True:
        try:
            rec = next(it)
        except StopIteration:
            return
        except _RECORD_ERRORS as exc:
            col._warn(f"file truncated or unreadable after record {col.record} "
                      f"({one_line(exc, 120)}); "
                      "kept what came before")
            return
        if isinstance(rec, Chunk):
            try:
                col.chunk(rec)
            except DamagedChunkError as exc:  # its messages are lost, the others kept
                col.damaged.append(exc)
                col._warn(f"damaged chunk at byte {records.offset} ({records.length} bytes, "
                          f"record {col.record}): {exc.reason}; skipped, records before and "
                          "after kept")
        elif isinstance(rec, Message):
            # as the chunks' arrays read it: uint64 as int64 (a time past 2262 is damage
            # that the time checks downstream see as negative, not an OverflowError here)
            t = rec.log_time - (1 << 64) if rec.log_time >= 1 << 63 else rec.log_time
            col.messages(rec.channel_id, [t], [bytes(rec.data)])
        elif isinstance(rec, Schema):
            col.schema(rec)
        elif isinstance(rec, Channel):
            col.channel(rec)
        elif isinstance(rec, Metadata):
            col.meta(rec)
        col.record += 1


def _check_values(p: str, source: str, t_ns: NDArray[np.int64], v: FloatArray) -> None:
    bad = ~np.isfinite(v)
    if bad.any():
        k = int(np.argmax(bad))
        raise InputFileError(p, f"'{source}' message {k}",
                             f"{int(bad.sum())} value(s) NaN, infinite or absent")
    back = t_ns[1:] < t_ns[:-1]  # compared, not subtracted: no int64 overflow on damage
    if back.any():
        k = int(np.argmax(back)) + 1
        step = (float(t_ns[k - 1]) - float(t_ns[k])) / 1e9
        raise InputFileError(p, f"'{source}' message {k}", f"time goes backwards by {step:.6f} s")


def _field_problem(col: _Collector, f: Any) -> str | None:
    """Why the mapped field ``f`` of a topic the file has gives no numbers (a path that
    matches nothing, a field of text or arrays), or None when it gives some."""
    w = col.topics[f.topic]
    name = f.field
    v = np.concatenate(w.values[name])
    n = v.size
    misses = w.misses.get(name, 0)
    if misses and (misses == n or np.isnan(v[: min(n, 10)]).all()):
        why = w.first_miss.get(name, "")
        have = ", ".join(w.first_fields or []) or "none"
        return (f"field '{name}' of topic '{f.topic}' matches nothing ({why}); the message "
                f"has: {have}")
    if not np.isnan(v).all():
        return None
    typ = col.topic_types.get(f.topic, "")
    of = f"field '{name}' of topic '{f.topic}'" + (f" ({typ})" if typ else "")
    kind = w.not_a_number.get(name)
    if kind is None:
        return f"{of} is NaN or absent in every message"
    hint = f" (pick an element: {name}[0])" if kind.startswith("an array") else ""
    return f"{of} is {kind}, not a number{hint}"


def _topic_problem(col: _Collector, topic: str) -> str:
    """Why a topic gave nothing: not in the file (with a close match), or no messages."""
    if topic in col.topic_types:
        return f"topic '{topic}' has no messages"
    close = difflib.get_close_matches(topic, list(col.topic_types), n=1, cutoff=0.6)
    return f"no topic '{topic}' in the file" + (f" (did you mean '{close[0]}'?)" if close
                                                 else "")


def _field_series(col: _Collector, quantity: str, f: Any) -> Series:
    """One mapped field as a :class:`Series` (its :func:`_field_problem` is None):
    quaternions and time checked."""
    p = col.path
    w = col.topics[f.topic]
    name = f.field
    t_log = np.concatenate(w.times)
    v = np.concatenate(w.values[name])
    if name in w.quaternion:
        if quantity != "heading":
            raise InputFileError(p, f"topic '{f.topic}'", f"field '{name}' is a quaternion; "
                                 f"only heading can be mapped to one, not {quantity}")
        if f.unit != "rad" or f.convention != "enu":
            raise InputFileError(p, f"topic '{f.topic}'", f"field '{name}' is a quaternion "
                                 "(its yaw is ENU, rad): set unit = \"rad\", convention = "
                                 "\"enu\"")
    stamps = np.concatenate(w.stamps)
    has = bool(stamps.size) and bool((stamps >= 0).all())
    if f.time == "header" and not has:
        k = int(np.argmax(stamps < 0)) if stamps.size else 0
        raise InputFileError(p, f"'{f.topic}' message {k}",
                             "time = \"header\" but the message has no header.stamp")
    if f.time != "log" and has:
        t_ns = _stamped(col, f.topic, stamps)
        order = np.argsort(t_ns, kind="stable")
        t_ns, v = t_ns[order], v[order]
    else:
        t_ns = t_log
    _check_values(p, f.source, t_ns, v)
    return Series(t_ns / 1e9, to_si(quantity, v, f.unit, f.convention))


def _stamped(col: _Collector, topic: str, stamps: NDArray[np.int64]) -> NDArray[np.int64]:
    """Header stamps [ns] of a topic; their backward steps and jumps become warnings."""
    if topic in col.stamp_checked:
        return stamps
    col.stamp_checked.add(topic)
    d = np.diff(stamps)
    back = np.flatnonzero(d < 0)
    if back.size:
        col._warn(f"'{topic}' header.stamp runs backwards {back.size} time(s) (first at "
                  f"message {int(back[0]) + 1}, by {-d[back[0]] / 1e9:.6f} s); sorted by stamp")
    if d.size > 1:
        period = float(np.median(d[d > 0])) if (d > 0).any() else 0.0
        limit = max(STAMP_JUMP_S * 1e9, 10.0 * period)
        jumps = np.flatnonzero(d > limit)
        if jumps.size:
            col._warn(f"'{topic}' header.stamp jumps {jumps.size} time(s) (largest "
                      f"{d[jumps].max() / 1e9:.3f} s, first at message {int(jumps[0]) + 1})")
    return stamps


def _can_series(col: _Collector, site: SiteConfig, dbc: str | Path | None,
                wanted: dict[str, str]) -> dict[str, Series]:
    """The bag's CAN frames decoded with the DBC (the CAN logs' vectorised decoder)."""
    from adt.pipeline.can.api import decode_frames_checked
    from adt.pipeline.can.frames import frames_from_columns

    parts = col.can_parts
    t_ns = np.concatenate(parts["t"])
    order = np.argsort(t_ns, kind="stable")
    n = int(t_ns.size)
    data = np.concatenate(parts["data"])[order]
    dlc = np.concatenate(parts["dlc"])[order]
    frames = frames_from_columns({
        "timestamp": t_ns[order] / 1e9,
        "arbitration_id": np.concatenate(parts["id"])[order],
        "is_extended": np.concatenate(parts["is_extended"])[order].astype(bool),
        "is_remote": np.concatenate(parts["is_rtr"])[order].astype(bool),
        "is_error": np.concatenate(parts["is_error"])[order].astype(bool),
        "dlc": dlc, "length": np.minimum(dlc, 64), "data": data,
    }, n)
    res = decode_frames_checked(frames, dbc, wanted, col.path)
    out: dict[str, Series] = {}
    for quantity, series in res.signals.items():
        sm = site.signals[quantity]
        assert sm.can is not None
        out[quantity] = Series(np.asarray(series.t, dtype=np.float64),
                               to_si(quantity, np.asarray(series.values, dtype=np.float64),
                                     sm.can.unit, sm.can.convention))
    return out


def _assemble(col: _Collector, site: SiteConfig, dbc: str | Path | None = None
              ) -> SourceSignals:
    p = col.path
    if col.counts.read == 0 and not col.channels:
        raise InputFileError(p, "", "no channels or messages (empty or cut before any data)")
    signals: dict[str, Series] = {}
    from_can: dict[str, str] = {}
    has_can = any(part.size for part in col.can_parts["t"])
    missing: list[tuple[str, str, str]] = []  # every unusable signal, reported at once
    found: list[tuple[str, Any]] = []
    for quantity, sm in site.signals.items():
        f = sm.mcap
        w = col.topics.get(f.topic) if f is not None else None
        if f is not None and w is not None and w.seen and w.times:
            why = _field_problem(col, f)
            if why is None:
                found.append((quantity, f))
            else:
                missing.append((quantity, f.source, why))
        elif sm.can is not None and has_can:
            from_can[quantity] = sm.can.source
        elif sm.required:
            if f is not None:
                missing.append((quantity, f.source, _topic_problem(col, f.topic)))
            elif sm.can is not None:
                missing.append((quantity, sm.can.source, "no CAN frames in the file"))
            else:
                missing.append((quantity, quantity, "the site maps no field for it"))
    can_signals: dict[str, Series] = {}
    if from_can:
        try:
            can_signals = _can_series(col, site, dbc, from_can)
        except SignalsMissingError as exc:
            missing.extend(exc.missing)  # type: ignore[arg-type]
        except ConfigError as exc:  # a site's CAN name the DBC lacks: this file's problem
            raise InputFileError(p, "CAN frames", str(exc)) from exc
    if missing:
        raise SignalsMissingError(p, missing, col.topic_types)
    for quantity, f in found:  # quaternions, NaN, time: once every signal is there
        signals[quantity] = _field_series(col, quantity, f)
    signals.update(can_signals)
    truth = None
    if site.truth is not None:
        tt = col.series(site.truth.topic, "x1")
        if tt is not None:
            truth = {"t": tt[0] / 1e9}
            for name in _TRUTH_FIELDS:
                got = col.series(site.truth.topic, name)
                if got is not None and np.isfinite(got[1]).all():
                    truth[name] = got[1]
    origin, lever = _recording_metadata(col)
    return SourceSignals(p, "mcap", signals, col.counts, truth, origin, lever)


def _recording_metadata(
    col: _Collector,
) -> tuple[tuple[float, float, float] | None, tuple[float, float] | None]:
    md = col.metadata
    if md is None:
        return None, None

    def num(key: str) -> float | None:
        try:
            val = float(md[key])
        except (KeyError, ValueError):
            return None
        return val if math.isfinite(val) else None

    lat, lon, alt = num("origin_latitude"), num("origin_longitude"), num("origin_altitude")
    lx, ly = num("gnss_lever_arm_x"), num("gnss_lever_arm_y")
    origin = (lat, lon, alt or 0.0) if lat is not None and lon is not None else None
    lever = (lx, ly) if lx is not None and ly is not None else None
    return origin, lever

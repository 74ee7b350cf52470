"""MCAP adapter: the site's topics and fields as SI time series.

Reads sequentially with mcap's non-seeking reader (:mod:`adt.pipeline.mcap_stream`; chunks
emitted whole and parsed here, so only wanted channels are decoded), so a truncated file
yields what it holds up to the cut plus a warning. JSON channels are decoded a chunk at a
time with one ``json.loads``; ROS 2 CDR channels through mcap-ros2-support's decoder factory.
JSON is bounded before Python parses it (:data:`JSON_MAX_DEPTH`, :data:`JSON_MAX_DIGITS`): a
message past the bounds is malformed (counted, warned about), never a RecursionError.
"""

from __future__ import annotations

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

from adt.errors import InputFileError, SignalMissingError
from adt.pipeline._mcap_kernel import (
    JSON_OK,
    JSON_TOO_DEEP,
    JSON_TOO_MANY_DIGITS,
    join_json,
    json_bounds,
    walk_records,
)
from adt.pipeline.mcap_stream import mcap_records
from adt.pipeline.signals import ReadCounts, Series, SourceSignals, to_si
from adt.pipeline.site import SiteConfig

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

FloatArray = NDArray[np.float64]

_MAGIC = b"\x89MCAP0\r\n"
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x03, 0x04, 0x05
_TRUTH_FIELDS = ("x1", "y1", "psi1", "phi", "omega", "vx", "vy", "alpha", "yaw_rate")
RECORDING_METADATA = "adt.recording"


@dataclass
class _Wanted:
    """Fields wanted from one topic and the samples collected so far."""

    fields: list[str]
    times: list[NDArray[np.int64]] = field(default_factory=list)
    values: dict[str, list[FloatArray]] = field(default_factory=dict)
    seen: bool = False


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


def _get(msg: Any, path: str) -> Any:
    for part in path.split("."):
        msg = msg[part] if isinstance(msg, dict) else getattr(msg, part)
    return msg


def _extract(msgs: list[Any], name: str) -> FloatArray:
    """Field ``name`` of every message as float64 (NaN where absent or not a number)."""
    if "." not in name and msgs and isinstance(msgs[0], dict):
        try:
            out = np.array([m[name] for m in msgs], dtype=np.float64)
            if out.shape == (len(msgs),):  # not lists of numbers
                return out
        except (KeyError, TypeError, ValueError, OverflowError):
            pass  # some message lacks the field or holds no number: one by one below
    out = np.empty(len(msgs))
    for k, m in enumerate(msgs):
        try:
            out[k] = float(_get(m, name))
        except (KeyError, AttributeError, TypeError, ValueError, OverflowError):
            out[k] = np.nan  # absent or not a number: _check_values refuses it if wanted
    return out


class _Collector:
    """Decodes wanted channels as records arrive."""

    def __init__(self, path: str, topics: dict[str, list[str]]) -> None:
        self.path = path
        self.topics = {t: _Wanted(fields=f) for t, f in topics.items()}
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, _Channel] = {}
        self.counts = ReadCounts()
        self.metadata: dict[str, str] | None = None
        self.record = 0  # index of the current top-level record
        self._ros2: Any = None
        self._missing_field: dict[tuple[str, str], int] = {}

    # -- records ------------------------------------------------------------------------
    def schema(self, s: Schema) -> None:
        self.schemas[s.id] = s

    def channel(self, c: Channel) -> None:
        if c.id in self.channels:
            return
        wanted = self.topics.get(c.topic)
        decode = None
        if wanted is not None:
            decode = self._decoder(c)
            wanted.seen = True
        self.channels[c.id] = _Channel(c.topic, c.message_encoding, decode, wanted, self.record)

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
        raise InputFileError(
            self.path, f"record {self.record}, channel '{c.topic}'",
            f"unknown message encoding '{enc}' (known: json, cdr)",
        )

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
                why = str(exc).splitlines()[0][:120] if str(exc) else ""
                self._warn(f"record {self.record}: message on '{ch.topic}' not decodable: "
                           f"{type(exc).__name__}" + (f": {why}" if why else ""))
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
            raise InputFileError(self.path, f"record {self.record} (chunk)",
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
        w.times.append(times)
        for name in w.fields:
            w.values.setdefault(name, []).append(_extract(msgs, name))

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
        raise InputFileError(path, where, f"chunk does not decompress: {exc}") from exc
    if len(data) != c.uncompressed_size:
        raise InputFileError(path, where, f"chunk holds {len(data)} bytes, header says "
                             f"{c.uncompressed_size}")
    if c.uncompressed_crc != 0 and zlib.crc32(data) != c.uncompressed_crc:
        raise InputFileError(path, where, "chunk CRC mismatch (corrupt chunk)")
    return data


def _topics_for(site: SiteConfig) -> dict[str, list[str]]:
    topics: dict[str, list[str]] = {}
    for sm in site.signals.values():
        if sm.mcap is not None:
            topics.setdefault(sm.mcap.topic, []).append(sm.mcap.field)
    if site.truth is not None:
        topics.setdefault(site.truth.topic, []).extend(_TRUTH_FIELDS)
    return topics


def read_mcap(path: str | Path, site: SiteConfig) -> SourceSignals:
    """Read the site's MCAP quantities from ``path``.

    Returns per-quantity :class:`Series` (t [s since epoch], SI values), the truth when the
    file has ``/truth/state``, and the ``adt.recording`` origin and lever arm when present.
    Raises :class:`InputFileError` for a file that cannot be used and
    :class:`SignalMissingError` for a configured field the file lacks.
    """
    p = str(path)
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
        col = _Collector(p, _topics_for(site))
        _pump(col, fh, p)
    return _assemble(col, site)


def _pump(col: _Collector, fh: Any, p: str) -> None:
    it = iter(mcap_records(fh))
    while True:
        try:
            rec = next(it)
        except StopIteration:
            return
        except _RECORD_ERRORS as exc:
            why = type(exc).__name__ + (f": {str(exc).splitlines()[0][:120]}" if str(exc) else "")
            col._warn(f"file truncated or unreadable after record {col.record} ({why}); "
                      "kept what came before")
            return
        if isinstance(rec, Chunk):
            col.chunk(rec)
        elif isinstance(rec, Message):
            col.messages(rec.channel_id, [rec.log_time], [bytes(rec.data)])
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
    back = np.diff(t_ns) < 0
    if back.any():
        k = int(np.argmax(back)) + 1
        raise InputFileError(p, f"'{source}' message {k}",
                             f"time goes backwards by {(t_ns[k - 1] - t_ns[k]) / 1e9:.6f} s")


def _assemble(col: _Collector, site: SiteConfig) -> SourceSignals:
    p = col.path
    if col.counts.read == 0 and not col.channels:
        raise InputFileError(p, "", "no channels or messages (empty or cut before any data)")
    signals: dict[str, Series] = {}
    for quantity, sm in site.signals.items():
        f = sm.mcap
        if f is None:
            continue
        got = col.series(f.topic, f.field)
        if got is None:
            if sm.required:
                raise SignalMissingError(p, f.source, quantity)
            continue
        t_ns, v = got
        if np.isnan(v).all():
            raise SignalMissingError(p, f.source, quantity)
        _check_values(p, f.source, t_ns, v)
        signals[quantity] = Series(t_ns / 1e9, to_si(quantity, v, f.unit, f.convention))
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

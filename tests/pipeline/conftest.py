"""Fixtures of the pipeline tests: the shared drives written as MCAP and as a CAN log, and
helpers that build MCAP files by hand (good and deliberately broken)."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

from adt.simulator.mcap_writer import write_recording_mcap
from adt.simulator.recording import Recording

EPOCH_NS = 1_767_225_600 * 10**9


@pytest.fixture(scope="session")
def sim_files(
    tmp_path_factory: pytest.TempPathFactory, haul_recording: Recording,
    test_recording: Recording,
) -> dict[str, Path]:
    """``haul.mcap``, ``test.mcap``, ``haul.blf``, ``test.blf`` of the two drives."""
    from adt.simulator.can_writer import write_can_log

    root = tmp_path_factory.mktemp("sim")
    out = {}
    for name, rec in (("haul", haul_recording), ("test", test_recording)):
        write_recording_mcap(rec, root / f"{name}.mcap")
        write_can_log(root / f"{name}.blf", rec.streams, seed=1)
        out[f"{name}.mcap"] = root / f"{name}.mcap"
        out[f"{name}.blf"] = root / f"{name}.blf"
    return out


MessageRows = Iterable[tuple[float, dict[str, Any]]]


def write_json_mcap(
    path: Path,
    channels: dict[str, MessageRows],
    *,
    encoding: str = "json",
    metadata: dict[str, str] | None = None,
    chunk_size: int = 1 << 20,
    compression: CompressionType = CompressionType.ZSTD,
    sort: bool = True,
    enable_crcs: bool = True,
    use_chunking: bool = True,
) -> Path:
    """An MCAP with one JSON channel per topic; rows are (t [s from start], fields)."""
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=chunk_size, compression=compression, enable_crcs=enable_crcs,
                   use_chunking=use_chunking)
        w.start(profile="", library="adt-tests")
        sid = w.register_schema(name="any", encoding="jsonschema", data=b"{}")
        rows: list[tuple[int, int, bytes]] = []
        for topic, msgs in channels.items():
            cid = w.register_channel(topic=topic, message_encoding=encoding, schema_id=sid)
            for t, fields in msgs:
                ns = EPOCH_NS + round(t * 1e9)
                body = {"timestamp": {"sec": ns // 10**9, "nsec": ns % 10**9}, **fields}
                rows.append((ns, cid, json.dumps(body).encode()))
        for ns, cid, data in sorted(rows, key=lambda r: (r[0], r[1])) if sort else rows:
            w.add_message(channel_id=cid, log_time=ns, publish_time=ns, data=data)
        if metadata:
            w.add_metadata("adt.recording", metadata)
        w.finish()
    return path


def recording_channels(rec: Recording) -> dict[str, list[tuple[float, dict[str, Any]]]]:
    """A recording's sensor streams as rows for :func:`write_json_mcap`."""
    out: dict[str, list[tuple[float, dict[str, Any]]]] = {}
    for s in rec.streams:
        names = list(s.fields)
        cols = [np.asarray(s.fields[n]).tolist() for n in names]
        out[s.topic] = [(float(t), dict(zip(names, vals, strict=True)))
                        for t, *vals in zip(s.t.tolist(), *cols, strict=True)]
    return out


@pytest.fixture()
def mcap_builder(tmp_path: Path, haul_recording: Recording) -> Callable[..., Path]:
    """Write the haul drive's first 20 s as JSON MCAP with an edit applied to the rows."""

    def build(name: str = "x.mcap", edit: Callable[[dict[str, Any]], None] | None = None,
              **kw: Any) -> Path:
        ch = recording_channels(haul_recording)
        ch = {k: [r for r in v if r[0] <= 20.0] for k, v in ch.items()}
        if edit is not None:
            edit(ch)
        return write_json_mcap(tmp_path / name, ch, **kw)

    return build

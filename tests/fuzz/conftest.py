"""The fuzz suite's budget and its seed files: small real files written by the project's own
writers (MCAP, BLF, the text CAN logs, a site, a dataset, kernel data), built once per
session and mutated by the tests.

Budget: ``ADT_FUZZ_EXAMPLES`` examples per test (default 60, derandomized so that ``make
test`` is repeatable); ``make fuzz`` sets it higher and lets hypothesis draw freshly.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import can
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from mcap.writer import CompressionType, Writer

_EXAMPLES = os.environ.get("ADT_FUZZ_EXAMPLES", "")
settings.register_profile(
    "adt-fuzz",
    max_examples=int(_EXAMPLES) if _EXAMPLES else 60,
    deadline=None,
    derandomize=not _EXAMPLES,
    database=None if not _EXAMPLES else settings.default.database,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                           HealthCheck.function_scoped_fixture],
    print_blob=True,
)

SECONDS = 4.0
"""Length of the simulated drive behind every seed file [s]."""


class Seeds:
    """The seed files (bytes) and a scratch folder for the mutated copies.

    mcap: the project's writer (zstd chunks with CRCs); mcap_plain: uncompressed chunks
    without CRCs (mutations reach the records); mcap_unchunked; messages: (topic, log time
    [ns], JSON payload); blf: the project's writer (zlib containers); blf_plain: uncompressed
    containers; text: suffix -> CAN log bytes; site_toml; dataset: a dataset folder; scratch.
    """

    def __init__(self, **fields: Any) -> None:
        self.__dict__.update(fields)

    def __repr__(self) -> str:
        return "Seeds(...)"  # the bytes would flood hypothesis's report


def write_raw_mcap(
    path: Path, messages: Iterable[tuple[str, int, bytes]], *, chunked: bool = True,
    compression: CompressionType = CompressionType.NONE, crcs: bool = False,
) -> Path:
    """An MCAP of JSON channels with the payloads given as raw bytes (any content)."""
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=4096, compression=compression, enable_crcs=crcs,
                   use_chunking=chunked)
        w.start(profile="", library="adt-fuzz")
        sid = w.register_schema(name="any", encoding="jsonschema", data=b"{}")
        ids: dict[str, int] = {}
        for topic, ns, data in messages:
            if topic not in ids:
                ids[topic] = w.register_channel(topic=topic, message_encoding="json",
                                                schema_id=sid)
            w.add_message(channel_id=ids[topic], log_time=ns, publish_time=ns, data=data)
        w.finish()
    return path


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        return [(c.topic, m.log_time, bytes(m.data))
                for _, c, m in make_reader(fh).iter_messages(log_time_order=False)]


@pytest.fixture(scope="session")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> Seeds:
    """Seed files of a short simulated drive."""
    from adt.pipeline.ingestion import ingest
    from adt.pipeline.site import load_site
    from adt.simulator.can_writer import write_can_log
    from adt.simulator.mcap_writer import write_recording_mcap
    from adt.simulator.recording import simulate_drive
    from adt.tracks.files import load_track

    root = tmp_path_factory.mktemp("fuzz-seeds")
    rec = simulate_drive(load_track("haul-road"), SECONDS, seed=4)
    write_recording_mcap(rec, root / "drive.mcap")
    msgs = _messages(root / "drive.mcap")
    write_raw_mcap(root / "plain.mcap", msgs)
    write_raw_mcap(root / "flat.mcap", msgs, chunked=False)
    text = {}
    for suffix in (".blf", ".asc", ".log", ".trc", ".csv"):
        write_can_log(root / f"drive{suffix}", rec.streams, seed=1)
        text[suffix] = (root / f"drive{suffix}").read_bytes()
    blf = text.pop(".blf")
    with can.BLFReader(str(root / "drive.blf")) as reader:
        frames = list(reader)
    with can.BLFWriter(str(root / "plain.blf"), compression_level=0) as writer:
        for msg in frames:
            writer.on_message_received(msg)
    site_text = (Path(__file__).parents[2] / "src/adt/data/sites/default.toml").read_text()
    base = load_site()
    # a 4 s drive is too short for the default cleaning; the dataset needs some rows
    site = base.model_copy(update={"cleaning": base.cleaning.model_copy(
        update={"min_segment_s": 0.5, "settle_s": 0.1})})
    res = ingest([root / "drive.mcap"], site, out=root / "dataset")
    assert res.dataset is not None, res.rejected
    scratch = root / "scratch"
    scratch.mkdir()
    return Seeds(
        mcap=(root / "drive.mcap").read_bytes(), mcap_plain=(root / "plain.mcap").read_bytes(),
        mcap_unchunked=(root / "flat.mcap").read_bytes(), messages=msgs, blf=blf,
        blf_plain=(root / "plain.blf").read_bytes(), text=text, site_toml=site_text,
        dataset=res.dataset, scratch=scratch,
    )


@pytest.fixture(scope="session")
def dataset_copy(seeds: Seeds) -> Path:
    """A copy of the seed dataset whose ``metadata.json`` the tests overwrite."""
    target = seeds.scratch / "dataset"
    shutil.copytree(seeds.dataset, target)
    return target


# -- mutations ---------------------------------------------------------------------------
#: Values a hostile length or count field likes to hold.
HOSTILE_INTS = (0, 1, 7, 8, 9, 15, 16, 17, 255, 0xFFFF, 2**31 - 1, 2**31, 2**32 - 1, 2**32,
                2**63 - 1, 2**63, 2**64 - 1)


def byte_mutations(base: bytes, hot: Iterable[int] = ()) -> st.SearchStrategy[bytes]:
    """``base`` with 1-4 edits: truncation, byte flips, overwrites, insertions, deletions,
    and hostile little-endian integers written at ``hot`` offsets (length fields) or
    anywhere."""
    n = len(base)
    hot = sorted(set(hot))
    where = st.one_of(st.integers(0, max(n - 1, 0)), st.sampled_from(hot)) if hot else \
        st.integers(0, max(n - 1, 0))
    edit = st.one_of(
        st.tuples(st.just("cut"), st.integers(0, n)),
        st.tuples(st.just("flip"), where, st.integers(1, 255)),
        st.tuples(st.just("put"), where, st.binary(min_size=1, max_size=16)),
        st.tuples(st.just("insert"), where, st.binary(min_size=1, max_size=16)),
        st.tuples(st.just("delete"), where, st.integers(1, 64)),
        st.tuples(st.just("int"), where, st.sampled_from(HOSTILE_INTS), st.sampled_from((2, 4, 8))),
    )

    def apply(edits: list[tuple[object, ...]]) -> bytes:
        data = bytearray(base)
        for e in edits:
            op = e[0]
            at = min(int(e[1]), len(data))  # type: ignore[call-overload]
            if op == "cut":
                del data[at:]
            elif op == "flip" and at < len(data):
                data[at] ^= int(e[2])  # type: ignore[call-overload]
            elif op == "put":
                chunk = bytes(e[2])  # type: ignore[call-overload]
                data[at:at + len(chunk)] = chunk
            elif op == "insert":
                data[at:at] = bytes(e[2])  # type: ignore[call-overload]
            elif op == "delete":
                del data[at:at + int(e[2])]  # type: ignore[call-overload]
            elif op == "int":
                width = int(e[3])  # type: ignore[call-overload]
                value = int(e[2]) % (1 << (8 * width))  # type: ignore[call-overload]
                data[at:at + width] = value.to_bytes(width, "little")
        return bytes(data)

    return st.lists(edit, min_size=1, max_size=4).map(apply)


def line_mutations(base: bytes, tokens: st.SearchStrategy[str]) -> st.SearchStrategy[bytes]:
    """A text file with 1-4 line edits: a token of a line replaced, a line replaced or
    inserted (from ``tokens``), a line dropped, or the file cut at any byte."""
    lines = base.decode("utf-8").splitlines(keepends=True)
    n = len(lines)
    edit = st.one_of(
        st.tuples(st.just("token"), st.integers(0, n - 1), st.integers(0, 20), tokens),
        st.tuples(st.just("line"), st.integers(0, n - 1), tokens),
        st.tuples(st.just("insert"), st.integers(0, n), tokens),
        st.tuples(st.just("drop"), st.integers(0, n - 1)),
        st.tuples(st.just("cut"), st.integers(0, len(base))),
    )

    def apply(edits: list[tuple[object, ...]]) -> bytes:
        out = list(lines)
        cut: int | None = None
        for e in edits:
            op = e[0]
            if op == "cut":
                cut = int(e[1])  # type: ignore[call-overload]
                continue
            i = min(int(e[1]), len(out) - 1) if out else 0  # type: ignore[call-overload]
            if not out and op != "insert":
                continue
            if op == "token":
                parts = out[i].rstrip("\n").split(" ")
                parts[int(e[2]) % len(parts)] = str(e[3])  # type: ignore[call-overload]
                out[i] = " ".join(parts) + "\n"
            elif op == "line":
                out[i] = str(e[2]) + "\n"
            elif op == "insert":
                out.insert(min(int(e[1]), len(out)), str(e[2]) + "\n")  # type: ignore[call-overload]
            elif op == "drop":
                del out[i]
        data = "".join(out).encode("utf-8", "surrogatepass")
        return data[:cut] if cut is not None else data

    return st.lists(edit, min_size=1, max_size=4).map(apply)


#: Tokens that break number parsers: huge, not finite, signs, hex, empty, odd characters.
NASTY_TOKENS = st.one_of(
    st.sampled_from(["", "-", "+", ".", "nan", "NaN", "inf", "-inf", "1e400", "-1e400", "1e-400",
                     "9" * 400, "0x", "0xFFFFFFFFFFFFFFFFFFFF", "FFFFFFFFFFFFFFFFFFFF", "-1",
                     "18FEF100x", "Rx", "Tx", "d", "8", "64", "255", "256", "99999", "\x00",
                     "²", "１２", "#", ",", ";", "//", "End TriggerBlock", "Begin TriggerBlock",
                     "(1.0)", "can0", "$FILEVERSION=2.1", "$STARTTIME=1e400", ";$COLUMNS=N,O,T"]),
    st.integers(-(2**70), 2**70).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(max_size=30),
)


@pytest.fixture(scope="session")
def mutate() -> object:
    """The mutation strategies, for tests that draw with ``st.data()``."""
    return Mutations()


class Mutations:
    """Namespace of the strategies above (conftest modules are not importable)."""

    def __repr__(self) -> str:
        return "Mutations"

    bytes = staticmethod(byte_mutations)
    lines = staticmethod(line_mutations)
    tokens = NASTY_TOKENS
    write_mcap = staticmethod(write_raw_mcap)

"""Datasets on disk: a folder with ``data.parquet`` and ``metadata.json``.

Written atomically (a temporary folder in the same parent, then ``os.rename``). The metadata
records the sha256 of ``data.parquet``, and the id is a hash of what went in, so a loader
verifies both: a changed, cut or missing file or an edited id is refused. A folder that
already holds the same id is reused once it verifies, rebuilt if it does not; one holding
another id is never overwritten. Temporary folders of killed writers are removed by the next
write into the same parent.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from adt.atomic import atomic_folder, remove_stale_temp_folders
from adt.errors import DatasetError
from adt.pipeline.quality import QualityReport

DATA_FILE = "data.parquet"
METADATA_FILE = "metadata.json"
FORMAT = "adt-dataset/1"
_ID = re.compile(r"^ds-[0-9a-f]{16}$")


class SourceFile(BaseModel):
    """One input file as it was read."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    path: str
    name: str
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    size: int = Field(ge=0, description="[bytes]")
    kind: str


class SegmentEntry(BaseModel):
    """One row of a dataset's segment table: a segment's source, rows and time span."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    segment: int = Field(ge=0)
    source: str = Field(description="file name (the 'source' column)")
    rows: int = Field(ge=0)
    t_start: float = Field(description="[s since the Unix epoch] first row")
    t_end: float = Field(description="[s since the Unix epoch] last row")


class DatasetMetadata(BaseModel):
    """``metadata.json`` of a dataset."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    format: str = FORMAT
    id: str = Field(description="content hash of the inputs, the config and the code version")
    code_version: str
    sources: list[SourceFile]
    dbc_sha256: str | None = None
    site: dict[str, Any]
    ekf: dict[str, Any]
    columns: list[str]
    rows: int
    segments: int
    quality: QualityReport
    data_sha256: str | None = Field(
        None, pattern=r"^[0-9a-f]{64}$",
        description="sha256 of data.parquet (set by write_dataset; required to load)")
    units: dict[str, str] = Field(
        default_factory=dict, description="column -> unit (also in the Parquet schema)")
    time_span: tuple[float, float] | None = Field(
        None, description="[s since the Unix epoch] first and last row (set by write_dataset)")
    segment_table: list[SegmentEntry] | None = Field(
        None, description="per segment: source, rows, time span (set by write_dataset)")


def file_sha256(path: str | Path) -> str:
    """sha256 (hex) of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def dataset_id(
    source_hashes: list[str], site: dict[str, Any], code_version: str, dbc_sha256: str | None
) -> str:
    """``ds-`` + 16 hex digits of sha256 over the inputs' hashes (in order), the site
    config, the DBC's hash and the code version: the same inputs give the same id."""
    doc = json.dumps({"sources": source_hashes, "site": site, "code": code_version,
                      "dbc": dbc_sha256}, sort_keys=True, separators=(",", ":"))
    return "ds-" + hashlib.sha256(doc.encode()).hexdigest()[:16]


class Dataset:
    """A dataset read from disk: ``table`` (pyarrow), ``metadata``, ``column(name)``."""

    def __init__(self, path: Path, table: pa.Table, metadata: DatasetMetadata) -> None:
        self.path = path
        self.table = table
        self.metadata = metadata

    @property
    def id(self) -> str:
        """The dataset id (``ds-...``)."""
        return self.metadata.id

    def has(self, name: str) -> bool:
        """Whether the column exists."""
        return name in self.table.column_names

    def column(self, name: str) -> NDArray[Any]:
        """One column as a 1-D numpy array."""
        if not self.has(name):
            raise DatasetError(f"dataset {self.id}: no column '{name}'")
        return self.table.column(name).to_numpy()

    def __len__(self) -> int:
        return int(self.table.num_rows)


def _read_metadata(folder: Path) -> DatasetMetadata:
    try:
        raw = (folder / METADATA_FILE).read_text(encoding="utf-8")
    except OSError as exc:
        raise DatasetError(f"{folder}: no readable {METADATA_FILE} ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{folder / METADATA_FILE}: not UTF-8 text (byte {exc.start})"
                           ) from exc
    try:
        return DatasetMetadata.model_validate_json(raw)
    except ValidationError as exc:
        raise DatasetError(f"{folder}/{METADATA_FILE}: not dataset metadata: "
                           f"{exc.errors()[0]['msg']}") from exc


def verify_dataset(path: str | Path) -> list[str]:
    """The problems of a dataset folder, one line each naming the file (empty: it verifies).

    Checks that ``metadata.json`` parses, that its id matches the hash of its sources, site,
    DBC and code version, that ``data.parquet`` has the recorded sha256, and then every field
    of the metadata against the data it describes (:func:`content_problems`).
    """
    folder = Path(path)
    try:
        meta = _read_metadata(folder)
    except DatasetError as exc:
        return [str(exc)]
    out = _problems(folder, meta)
    if out:  # the data is not what was written: comparing it to the metadata says nothing
        return out
    try:
        table = pq.read_table(folder / DATA_FILE)
    except (OSError, pa.ArrowException) as exc:
        return [f"{folder / DATA_FILE}: cannot read: {exc}"]
    return content_problems(folder, meta, table)


def content_problems(folder: Path, meta: DatasetMetadata, table: pa.Table) -> list[str]:
    """Every field of ``metadata.json`` that disagrees with ``table`` (its ``data.parquet``),
    one line each naming the field: columns and their order, units (against the Parquet
    schema), rows (``rows``, ``quality.rows``, per file), segments (``segments``,
    ``quality.segments``, per file, numbered 0..n-1 without holes), the time span, the
    segment table, the ``dataset`` and ``source`` columns, the quality totals and status,
    and the EKF settings against the site's."""
    where = folder / METADATA_FILE
    out: list[str] = []

    def bad(field: str, recorded: object, actual: object) -> None:
        out.append(f"{where}: {field} is {recorded!r} but the data has {actual!r}: "
                   "the metadata was edited")

    q = meta.quality
    names = list(table.column_names)
    if meta.columns != names:
        bad("columns", meta.columns, names)
    units = {f.name: f.metadata[b"unit"].decode() for f in table.schema
             if f.metadata and b"unit" in f.metadata}
    if meta.units and meta.units != units:
        bad("units", meta.units, units)
    n = int(table.num_rows)
    for field, value in (("rows", meta.rows), ("quality.rows", q.rows)):
        if value != n:
            bad(field, value, n)
    cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in
            ("t", "segment", "source", "dataset") if c in names}
    if "dataset" in cols and n and not bool(np.all(cols["dataset"] == meta.id)):
        bad("id", meta.id, sorted(set(cols["dataset"].tolist()))[:3])
    if "segment" in cols:
        seg = cols["segment"].astype(np.int64)
        present = np.unique(seg)
        for field, value in (("segments", meta.segments), ("quality.segments", q.segments)):
            if value != present.size:
                bad(field, value, int(present.size))
        if present.size and not np.array_equal(present, np.arange(present.size)):
            out.append(f"{folder / DATA_FILE}: segments are not numbered 0..{present.size - 1}")
    if "t" in cols and n:
        span = (float(cols["t"].min()), float(cols["t"].max()))
        if meta.time_span is not None and tuple(meta.time_span) != span:
            bad("time_span", list(meta.time_span), list(span))
        if "segment" in cols and "source" in cols and meta.segment_table is not None:
            table_now = segment_table(cols["t"], cols["segment"], cols["source"])
            if meta.segment_table != table_now:
                k = next((i for i, (a, b) in enumerate(zip(meta.segment_table, table_now,
                                                            strict=False)) if a != b),
                         min(len(meta.segment_table), len(table_now)))
                recorded = (meta.segment_table[k].model_dump()
                            if k < len(meta.segment_table) else None)
                actual = table_now[k].model_dump() if k < len(table_now) else None
                bad(f"segment_table[{k}]", recorded, actual)
    if "source" in cols:
        src = cols["source"]
        for i, f in enumerate(q.files):
            mine = src == Path(f.path).name
            rows = int(mine.sum())
            if f.rows != rows:
                bad(f"quality.files[{i}].rows", f.rows, rows)
            if "segment" in cols:
                segs = int(np.unique(cols["segment"][mine]).size)
                if f.segments != segs:
                    bad(f"quality.files[{i}].segments", f.segments, segs)
        named = sorted({Path(f.path).name for f in q.files})
        present_src = sorted(set(src.tolist()))
        if named != present_src:
            bad("quality.files (sources)", named, present_src)
    gated = sum(sum(f.outliers_gated.values()) for f in q.files)
    if q.outliers_gated != gated:
        out.append(f"{where}: quality.outliers_gated is {q.outliers_gated} but its files "
                   f"sum to {gated}: the metadata was edited")
    if (q.status == "fail") != bool(q.reasons):
        out.append(f"{where}: quality.status is '{q.status}' with {len(q.reasons)} "
                   "reason(s): the metadata was edited")
    if len(meta.sources) != len(q.files):
        out.append(f"{where}: {len(meta.sources)} sources but {len(q.files)} quality.files:"
                   " the metadata was edited")
    if "ekf" in meta.site and meta.ekf != meta.site["ekf"]:
        out.append(f"{where}: ekf differs from site.ekf: the metadata was edited")
    return out


def segment_table(t: NDArray[Any], segment: NDArray[Any], source: NDArray[Any]
                  ) -> list[SegmentEntry]:
    """The segment table of dataset columns ``t`` [s], ``segment`` and ``source``."""
    seg = np.asarray(segment).astype(np.int64)
    out = []
    for k in np.unique(seg).tolist():
        rows = np.flatnonzero(seg == k)
        ts = np.asarray(t)[rows]
        out.append(SegmentEntry(segment=int(k), source=str(source[rows[0]]),
                                rows=int(rows.size), t_start=float(ts.min()),
                                t_end=float(ts.max())))
    return out


def _problems(folder: Path, meta: DatasetMetadata) -> list[str]:
    out = []
    expected = dataset_id([s.sha256 for s in meta.sources], meta.site, meta.code_version,
                          meta.dbc_sha256)
    if meta.id != expected:
        out.append(f"{folder / METADATA_FILE}: id {meta.id} does not match its content "
                   f"({expected}): the metadata was edited")
    data = folder / DATA_FILE
    if meta.data_sha256 is None:
        out.append(f"{folder / METADATA_FILE}: no data_sha256 (written by an older adt): "
                   "ingest the recordings again")
    elif not data.is_file():
        out.append(f"{data}: missing")
    else:
        actual = file_sha256(data)
        if actual != meta.data_sha256:
            out.append(f"{data}: sha256 {actual[:12]}... is not the recorded "
                       f"{meta.data_sha256[:12]}... ({data.stat().st_size} bytes): the file "
                       "was changed or cut")
    return out


def load_dataset(path: str | Path) -> Dataset:
    """Open a dataset folder (``data.parquet`` + ``metadata.json``, as ``adt ingest`` writes).

    >>> import tempfile
    >>> from pathlib import Path
    >>> from adt.pipeline.ingestion import ingest
    >>> from adt.simulator.mcap_writer import write_recording_mcap
    >>> from adt.pipeline.site import load_site
    >>> from adt.simulator.recording import simulate_drive
    >>> from adt.tracks.files import load_track
    >>> tmp = Path(tempfile.mkdtemp())
    >>> messages = write_recording_mcap(simulate_drive(load_track("haul-road"), 20.0),
    ...                                 tmp / "drive.mcap")
    >>> result = ingest([tmp / "drive.mcap"], load_site("default"), out=tmp / "ds")
    >>> ds = load_dataset(tmp / "ds")
    >>> ds.id.startswith("ds-"), len(ds) > 100, float(ds.column("vx").max()) > 3.0  # m/s
    (True, True, True)
    """
    folder = Path(path)
    if not folder.is_dir():
        raise DatasetError(f"{folder}: no dataset folder there")
    meta = _read_metadata(folder)
    problems = _problems(folder, meta)
    if problems:
        raise DatasetError(problems[0])
    try:
        table = pq.read_table(folder / DATA_FILE)
    except (OSError, pa.ArrowException) as exc:
        raise DatasetError(f"{folder}/{DATA_FILE}: cannot read: {exc}") from exc
    if table.num_rows != meta.rows:
        raise DatasetError(f"{folder}: {table.num_rows} rows, metadata says {meta.rows}")
    problems = content_problems(folder, meta, table)
    if problems:
        raise DatasetError(problems[0])
    return Dataset(folder, table, meta)


def write_dataset(
    folder: str | Path, columns: dict[str, NDArray[Any]], metadata: DatasetMetadata
) -> tuple[Path, bool]:
    """Write the dataset atomically to ``folder``; returns (folder, created).

    An existing folder with the same id is reused (``created`` False); one with another id,
    or not a dataset, raises :class:`DatasetError`.
    """
    target = Path(folder)
    if not _ID.match(metadata.id):
        raise DatasetError(f"unsafe dataset id '{metadata.id}'")
    broken = target.exists() and not _reusable(target, metadata)
    if target.exists() and not broken:
        return target, False
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temp_folders(target.parent)
    try:
        with atomic_folder(target, replace=broken) as tmp:
            _write_files(tmp, columns, metadata)
    except OSError:
        if target.exists() and _reusable(target, metadata):  # another process won
            return target, False
        raise
    return target, True


def _write_files(folder: Path, columns: dict[str, NDArray[Any]], metadata: DatasetMetadata
                 ) -> None:
    table = pa.table({k: pa.array(np.asarray(v)) for k, v in columns.items()})
    table = table.cast(pa.schema([
        f.with_metadata({"unit": metadata.units[f.name]}) if f.name in metadata.units else f
        for f in table.schema]))
    pq.write_table(table, folder / DATA_FILE, compression="zstd")
    t = np.asarray(columns["t"], dtype=np.float64) if "t" in columns else None
    extra: dict[str, Any] = {"data_sha256": file_sha256(folder / DATA_FILE)}
    if t is not None and t.size:
        extra["time_span"] = (float(t.min()), float(t.max()))
        if "segment" in columns and "source" in columns:
            extra["segment_table"] = segment_table(t, columns["segment"], columns["source"])
    meta = metadata.model_copy(update=extra)
    (folder / METADATA_FILE).write_text(meta.model_dump_json(indent=2) + "\n", encoding="utf-8")


def _reusable(target: Path, metadata: DatasetMetadata) -> bool:
    """True for a folder that verifies and holds ``metadata.id``; False for a broken dataset
    of that id (to be rebuilt); raises for anything else, which is never overwritten."""
    if not target.is_dir() or not (target / METADATA_FILE).exists():
        raise DatasetError(f"{target}: exists and is not a dataset; not overwriting it")
    try:
        old = _read_metadata(target)
    except DatasetError:
        return False
    if old.id != metadata.id:
        raise DatasetError(f"{target}: holds dataset {old.id}, not {metadata.id}; "
                           "not overwriting it")
    return not _problems(target, old)

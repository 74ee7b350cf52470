"""Datasets on disk: a folder with ``data.parquet`` and ``metadata.json``.

Written atomically (a temporary folder in the same parent, then ``os.rename``); a folder
that already holds the same id is reused, one holding another id is never overwritten.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError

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
    try:
        return DatasetMetadata.model_validate_json(raw)
    except ValidationError as exc:
        raise DatasetError(f"{folder}/{METADATA_FILE}: not dataset metadata: "
                           f"{exc.errors()[0]['msg']}") from exc


def load_dataset(path: str | Path) -> Dataset:
    """Open a dataset folder (``data.parquet`` + ``metadata.json``, as ``adt ingest`` writes).

    >>> import tempfile
    >>> from pathlib import Path
    >>> from adt.pipeline.ingest import ingest
    >>> from adt.pipeline.mcap_writer import write_recording_mcap
    >>> from adt.pipeline.site import load_site
    >>> from adt.vehicle.recording import simulate_drive
    >>> from adt.vehicle.tracks import load_track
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
    try:
        table = pq.read_table(folder / DATA_FILE)
    except (OSError, pa.ArrowException) as exc:
        raise DatasetError(f"{folder}/{DATA_FILE}: cannot read: {exc}") from exc
    if table.num_rows != meta.rows:
        raise DatasetError(f"{folder}: {table.num_rows} rows, metadata says {meta.rows}")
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
    if target.exists():
        return _reuse(target, metadata), False
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    try:
        table = pa.table({k: pa.array(np.asarray(v)) for k, v in columns.items()})
        pq.write_table(table, tmp / DATA_FILE, compression="zstd")
        (tmp / METADATA_FILE).write_text(metadata.model_dump_json(indent=2) + "\n",
                                         encoding="utf-8")
        try:
            os.rename(tmp, target)
        except OSError:
            if target.exists():  # another process won the race
                shutil.rmtree(tmp, ignore_errors=True)
                return _reuse(target, metadata), False
            raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target, True


def _reuse(target: Path, metadata: DatasetMetadata) -> Path:
    if not (target / METADATA_FILE).exists():
        raise DatasetError(f"{target}: exists and is not a dataset; not overwriting it")
    old = _read_metadata(target)
    if old.id != metadata.id:
        raise DatasetError(f"{target}: holds dataset {old.id}, not {metadata.id}; "
                           "not overwriting it")
    return target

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
import os
import re
import shutil
import socket
import tempfile
import time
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
    data_sha256: str | None = Field(
        None, pattern=r"^[0-9a-f]{64}$",
        description="sha256 of data.parquet (set by write_dataset; required to load)")
    units: dict[str, str] = Field(
        default_factory=dict, description="column -> unit (also in the Parquet schema)")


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
    DBC and code version, and that ``data.parquet`` has the recorded sha256 and row count.
    """
    folder = Path(path)
    try:
        meta = _read_metadata(folder)
    except DatasetError as exc:
        return [str(exc)]
    return _problems(folder, meta)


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
    problems = _problems(folder, meta)
    if problems:
        raise DatasetError(problems[0])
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
    broken = target.exists() and not _reusable(target, metadata)
    if target.exists() and not broken:
        return target, False
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temp_folders(target.parent)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    try:
        (tmp / _OWNER_FILE).write_text(_owner(), encoding="utf-8")
        table = pa.table({k: pa.array(np.asarray(v)) for k, v in columns.items()})
        table = table.cast(pa.schema([
            f.with_metadata({"unit": metadata.units[f.name]}) if f.name in metadata.units else f
            for f in table.schema]))
        pq.write_table(table, tmp / DATA_FILE, compression="zstd")
        meta = metadata.model_copy(update={"data_sha256": file_sha256(tmp / DATA_FILE)})
        (tmp / METADATA_FILE).write_text(meta.model_dump_json(indent=2) + "\n",
                                         encoding="utf-8")
        if broken:  # move the broken folder aside, then put the new one in its place
            aside = Path(tempfile.mkdtemp(prefix=f".{target.name}.broken-", dir=target.parent))
            os.rename(target, aside / target.name)
        try:
            os.rename(tmp, target)
        except OSError:
            if target.exists() and _reusable(target, metadata):  # another process won
                shutil.rmtree(tmp, ignore_errors=True)
                return target, False
            raise
        (target / _OWNER_FILE).unlink()
        if broken:
            shutil.rmtree(aside, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target, True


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


_OWNER_FILE = ".owner"


def _owner() -> str:
    return f"{socket.gethostname()} {os.getpid()}\n"


def remove_stale_temp_folders(parent: Path) -> list[Path]:
    """Remove the temporary folders in ``parent`` that a killed writer on this host left
    (its process is gone); returns what was removed."""
    removed = []
    for tmp in sorted(parent.glob(".*.tmp-*")) + sorted(parent.glob(".*.broken-*")):
        owner = tmp / _OWNER_FILE
        try:
            host, pid = owner.read_text(encoding="utf-8").split()
        except (OSError, ValueError):  # no owner yet (just made) or a folder set aside
            host, pid = "", ""
            if _age_s(tmp) < 60.0:
                continue
        if host == socket.gethostname() and pid.isdigit() and _alive(int(pid)):
            continue
        if host and host != socket.gethostname():
            continue
        shutil.rmtree(tmp, ignore_errors=True)
        removed.append(tmp)
    return removed


def _age_s(path: Path) -> float:
    try:
        return time.time() - path.stat().st_mtime
    except OSError:
        return 0.0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True

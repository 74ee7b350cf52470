"""Ingestion: recordings to one dataset.

Each file is an independent, picklable task (:func:`ingest_file` on a :class:`FileTask`)
returning arrays and counts, so an executor (:class:`adt.parallel.Executor`: a process pool,
or Ray, unchanged) can run them; the results are combined in input order into one dataset.
One bad file never takes the others down: whatever reading it raises, or its worker's death,
becomes its rejection. Inputs with the same content (sha256)
are ingested once, with a warning; the same drive in two formats (its MCAP and its CAN log:
overlapping time, matching speed and articulation) keeps the longer, the other is rejected
with the cause (:func:`~adt.pipeline.plausibility.duplicate_drives`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

import adt
from adt.errors import AdtError, ConfigError, DatasetError, one_line
from adt.parallel import Executor, Outcome
from adt.pipeline.can.dbc import default_dbc_path
from adt.pipeline.can_source import is_can_log, read_can_source
from adt.pipeline.dataset import (
    DatasetMetadata,
    SourceFile,
    dataset_id,
    file_sha256,
    write_dataset,
)
from adt.pipeline.inputs import check_regular
from adt.pipeline.mcap.reader import read_mcap
from adt.pipeline.mcap.rosbag2 import bag_root, bag_sha256, is_rosbag2, read_rosbag2
from adt.pipeline.mcap.rosbag2_sqlite import is_sqlite_bag_file, read_sqlite_bag
from adt.pipeline.plausibility import check_recording, duplicate_drives, failures
from adt.pipeline.quality import FileQuality, QualityReport, Rejection
from adt.pipeline.site import SiteConfig
from adt.pipeline.source_signals import SourceSignals
from adt.pipeline.state_estimation import ESTIMATES, TRUTH_COLUMNS, estimate
from adt.vehicle import KinematicParams

#: Dataset columns in order (truth columns only when some source had truth).
BASE_COLUMNS = ("t", "segment", *ESTIMATES, *(f"{n}_std" for n in ESTIMATES))


@dataclass(frozen=True)
class FileTask:
    """One file to ingest (picklable)."""

    path: str
    site: SiteConfig
    dbc: str | None
    params: KinematicParams
    sha256: str | None = None  # computed by the caller already, or None


@dataclass(frozen=True, eq=False)
class FileResult:
    """The outcome of one task: columns and quality, or a rejection reason."""

    path: str
    source: SourceFile | None
    columns: dict[str, NDArray[Any]] | None
    quality: FileQuality | None
    rejection: str | None
    rejection_details: dict[str, Any] | None = None
    """The rejection as data (:attr:`adt.errors.AdtError.details`), where it has some."""


def read_source(path: str, site: SiteConfig, dbc: str | None) -> SourceSignals:
    """Read one input with the adapter it needs: a folder as a rosbag2 bag, a ``.db3`` as its
    folder's bag (or alone, see :func:`~adt.pipeline.mcap.rosbag2.bag_root`), a CAN log by its
    suffix, anything else as MCAP (``dbc`` decodes CAN logs and CAN frames inside bags)."""
    if is_rosbag2(path):
        return read_rosbag2(path, site, dbc)
    if is_sqlite_bag_file(path):
        root = bag_root(path)
        return read_rosbag2(root, site, dbc) if root else read_sqlite_bag(path, site, dbc)
    if is_can_log(path):
        return read_can_source(path, site, dbc)
    return read_mcap(path, site, dbc)


def input_identity(path: str, sha256: str | None = None) -> tuple[str, int, str]:
    """(sha256, size [bytes], kind) of an input: a rosbag2 folder is hashed over its
    metadata.yaml and split files. Raises OSError, or InputFileError for a bad bag folder."""
    p = Path(path)
    root = bag_root(p) if is_sqlite_bag_file(p) else None
    if is_rosbag2(p) or root is not None:
        digest, size = bag_sha256(root or p)
        return sha256 or digest, size, "rosbag2"
    kind = "can" if is_can_log(path) else "rosbag2" if is_sqlite_bag_file(path) else "mcap"
    return sha256 or file_sha256(p), p.stat().st_size, kind


def ingest_file(task: FileTask) -> FileResult:
    """Read, clean and estimate one file; bad input becomes a rejection, not an exception."""
    path = task.path
    try:
        check_regular(path)  # a FIFO or device is refused before anything opens it
    except AdtError as exc:
        return FileResult(path, None, None, None, str(exc))
    try:
        p = Path(path)
        digest, size, kind = input_identity(path, task.sha256)
        source = SourceFile(path=path, name=p.name, sha256=digest, size=size, kind=kind)
    except OSError as exc:
        return FileResult(path, None, None, None, f"{path}: cannot open: {exc.strerror or exc}")
    except AdtError as exc:  # a folder that is no readable rosbag2 bag
        return FileResult(path, None, None, None, str(exc))
    try:
        src = read_source(path, task.site, task.dbc)
        cols, rep = estimate(src, task.site, task.params)
    except ConfigError:
        raise
    except AdtError as exc:
        return FileResult(path, source, None, None, str(exc), exc.details or None)
    except Exception as exc:  # hostile content (RecursionError, MemoryError, OverflowError)
        # or a reader's bug: this file's rejection, named with its type, never the others' loss
        return FileResult(path, source, None, None, _unexpected(path, exc))
    if not cols:
        why = (f"{path}: no usable segment (gaps: {rep.gaps}, standstills: {rep.standstills},"
               f" segments shorter than {task.site.cleaning.min_segment_s:g} s: "
               f"{rep.segments_dropped_short})")
        return FileResult(path, source, None, None, why)
    seg = cols["segment"]
    windows = [(float(cols["t"][seg == k].min()), float(cols["t"][seg == k].max()))
               for k in range(rep.segments)]
    checks = check_recording(src, windows, task.params, task.site.vehicle_params().phi_max,
                             rep.lever_arm, rep.origin)
    quality = FileQuality(
        path=path, kind=src.kind, read=src.counts.read, decoded=src.counts.decoded,
        unknown=src.counts.unknown, malformed=src.counts.malformed,
        signal_rates_hz={q: round(s.rate_hz, 3) for q, s in src.signals.items()},
        gaps=rep.gaps, standstills=rep.standstills, segments=rep.segments,
        segments_dropped_short=rep.segments_dropped_short, rows=rep.rows,
        rows_dropped=rep.rows_dropped, ekf_steps=rep.ekf_steps, updates=rep.updates,
        outliers_gated=rep.outliers, origin=rep.origin, lever_arm=rep.lever_arm,
        has_truth="truth_alpha" in cols, warnings=list(src.counts.warnings), checks=checks,
    )
    return FileResult(path, source, cols, quality, None)


def _unexpected(path: str, exc: BaseException) -> str:
    """One-line rejection reason for an exception that is not an AdtError."""
    return f"{path}: cannot read ({one_line(exc, 200)})"


@dataclass(frozen=True)
class IngestResult:
    """What :func:`ingest` made."""

    dataset: Path | None
    id: str | None
    created: bool
    rows: int
    segments: int
    files: list[str]
    rejected: list[Rejection]
    metadata: DatasetMetadata | None
    warnings: list[str] = field(default_factory=list)
    """Every warning of the run (duplicates, then each accepted file's), one line each."""


def _combine(results: list[FileResult]) -> tuple[dict[str, NDArray[Any]], int]:
    """Concatenate accepted files' columns; segments renumbered across files."""
    ok = [r for r in results if r.columns is not None]
    with_truth = any("truth_alpha" in (r.columns or {}) for r in ok)
    names = list(BASE_COLUMNS) + (list(TRUTH_COLUMNS) if with_truth else [])
    parts: dict[str, list[NDArray[Any]]] = {n: [] for n in [*names, "source"]}
    offset = 0
    for r in ok:
        cols = r.columns or {}
        n = cols["t"].size
        parts["source"].append(np.full(n, Path(r.path).name, dtype=object))
        for name in names:
            if name == "segment":
                parts[name].append(cols[name] + offset)
            elif name in cols:
                parts[name].append(cols[name])
            else:
                parts[name].append(np.full(n, np.nan))
        offset += int(cols["segment"].max()) + 1
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["time"] = np.round(out["t"] * 1e9).astype("datetime64[ns]")  # UTC, for DuckDB/pandas
    return out, offset


def column_units(names: Sequence[str]) -> dict[str, str]:
    """The unit of each dataset column (``*_std`` as its quantity, ``truth_*`` likewise)."""
    base = {"t": "s since the Unix epoch (UTC)", "time": "UTC", "segment": "index",
            "source": "file name", "dataset": "id", "x1": "m", "y1": "m", "psi1": "rad",
            "phi": "rad", "omega": "rad/s", "vx": "m/s", "vy": "m/s", "alpha": "rad"}
    out = {}
    for name in names:
        key = name.removeprefix("truth_").removesuffix("_std")
        if key in base:
            out[name] = base[key]
    return out


def _rejection(task: FileTask, outcome: Outcome[FileResult]) -> FileResult:
    """A task's result, or its rejection when it raised or its worker died."""
    if outcome.value is not None:
        return outcome.value
    reason = outcome.failure.reason if outcome.failure else "no result"
    return FileResult(task.path, None, None, None, f"{task.path}: {reason}")


def run_file_tasks(executor: Executor, tasks: list[FileTask],
                   progress: Callable[[FileResult], None] | None = None) -> list[FileResult]:
    """One :func:`ingest_file` per task on ``executor``, results in task order
    (``progress`` gets each as it ends): a file whose task raised or whose worker died is
    that file's rejection; a site configuration error stops the run once all have ended."""
    def done(i: int, o: Outcome[Any]) -> None:
        if progress:
            progress(_rejection(tasks[i], o))

    outcomes = executor.map(ingest_file, tasks, on_done=done)
    for o in outcomes:
        if o.failure is not None and isinstance(o.failure.error, ConfigError):
            raise o.failure.error
    return [_rejection(t, o) for t, o in zip(tasks, outcomes, strict=True)]


def ingest(
    paths: Sequence[str | Path],
    site: SiteConfig,
    *,
    dbc: str | Path | None = None,
    out: str | Path | None = None,
    datasets_root: str | Path = Path(".adt") / "datasets",
    params: KinematicParams | None = None,
    strict: bool = False,
    progress: Callable[[FileResult], None] | None = None,
    executor: Executor | None = None,
) -> IngestResult:
    """Ingest recordings into one versioned dataset (EKF and RTS smoother per segment).

    Parameters
    ----------
    paths
        MCAP files, rosbag2 folders and CAN logs (``.blf .asc .log .trc .csv``); the same
        file given twice counts once.
    site
        Which signal is which quantity, the cleaning and the plausibility limits
        (:func:`~adt.pipeline.site.load_site`).
    dbc
        The DBC for the CAN logs (default: the one the site names).
    out
        The dataset folder (default ``datasets_root/<id>``); written atomically, and an
        existing folder of the same id is reused.
    datasets_root
        Where datasets go when ``out`` is not given.
    params
        The kinematic model's parameters for the EKF (Table I by default).
    strict
        Any rejected file or failed check raises :class:`~adt.errors.DatasetError` before
        anything is written.
    progress
        Gets each file's result as it ends.
    executor
        Runs one task per file (:func:`run_file_tasks`: a local process pool, or Ray from
        ``adt.workflows``); without one the files run here, one after another.

    Returns
    -------
    IngestResult
        The dataset folder (``dataset``: None when no file was usable, and nothing is
        written), its ``id``, whether it was ``created``, its ``rows`` and ``segments``, and
        the ``rejected`` files with a one-line reason each. A failed
        plausibility check marks the dataset's quality ``fail`` (training refuses it) and is
        a warning.

    Examples
    --------
    The CLI's ``adt ingest drive.mcap`` is::

        from adt.pipeline import ingest, load_site
        result = ingest(["drive.mcap"], load_site("default"), out="datasets/drive")
        print(result.id, result.rows, result.rejected)
    """
    if not paths:
        raise ConfigError("no input files")
    params = params or KinematicParams()
    dbc_s = str(dbc) if dbc is not None else None
    if (dbc_s is not None and not Path(dbc_s).is_file()
            and any(is_can_log(str(p)) for p in paths)):  # MCAP-only runs need no DBC
        raise ConfigError(f"{dbc_s}: DBC file not found (needed for the CAN logs)")
    tasks, notes = _unique_tasks(paths, site, dbc_s, params)
    results: list[FileResult] = []
    if executor is not None:
        results = run_file_tasks(executor, tasks, progress)
    else:
        for task in tasks:
            res = ingest_file(task)
            results.append(res)
            if progress:
                progress(res)
    for i, (j, why) in duplicate_drives([r.columns for r in results]).items():
        line = (f"{results[i].path}: the same drive as {results[j].path}: {why}; its rows "
                "are not counted twice")  # the same drive in two formats: the longer is kept
        dup = results[i].quality
        notes += [f"{results[i].path}: {w}" for w in (dup.warnings if dup else [])]
        results[i] = FileResult(results[i].path, results[i].source, None, None, line)
        notes.append(line)
    rejected = [Rejection(path=r.path, reason=r.rejection, details=r.rejection_details or {})
                for r in results if r.rejection]
    accepted = [r for r in results if r.rejection is None]
    if strict and rejected:
        raise DatasetError(f"--strict: {len(rejected)} file(s) rejected; first: "
                           f"{rejected[0].reason}")
    if not accepted:
        return IngestResult(None, None, False, 0, 0, [], rejected, None, notes)
    columns, segments = _combine(results)
    site_doc = site.model_dump(mode="json", exclude={"retraining"})  # no effect on the rows
    # the DBC in effect is part of the id whenever it exists: CAN logs and bags with CAN
    # frames decode through it (an MCAP-only run with a missing DBC has none)
    effective_dbc = Path(dbc_s) if dbc_s else default_dbc_path()
    dbc_hash = file_sha256(effective_dbc) if effective_dbc.is_file() else None
    sources = [r.source for r in accepted if r.source is not None]
    ds_id = dataset_id([s.sha256 for s in sources], site_doc, adt.__version__, dbc_hash)
    qualities = [r.quality for r in accepted if r.quality is not None]
    implausible = [f"{q.path}: {line}" for q in qualities for line in failures(q.checks)]
    if strict and implausible:
        raise DatasetError(f"--strict: {len(implausible)} plausibility check(s) failed; first: "
                           f"{implausible[0]}")
    report = QualityReport(
        files=qualities, rejected=rejected, rows=int(columns["t"].size), segments=segments,
        outliers_gated=sum(sum(q.outliers_gated.values()) for q in qualities),
        warnings=notes + [f"{q.path}: {w}" for q in qualities for w in q.warnings]
        + implausible,
        status="fail" if implausible else "ok", reasons=implausible,
    )
    columns["dataset"] = np.full(report.rows, ds_id, dtype=object)  # for globs over many
    meta = DatasetMetadata(
        id=ds_id, code_version=adt.__version__, sources=sources, dbc_sha256=dbc_hash,
        site=site_doc, ekf=site.ekf.model_dump(mode="json"), columns=list(columns),
        rows=report.rows, segments=segments, quality=report, units=column_units(list(columns)),
    )
    target = Path(out) if out is not None else Path(datasets_root) / ds_id
    try:
        folder, created = write_dataset(target, columns, meta)
    except OSError as exc:
        raise DatasetError(f"{target}: cannot write the dataset: {exc}") from exc
    return IngestResult(folder, ds_id, created, report.rows, segments,
                        [r.path for r in accepted], rejected, meta, list(report.warnings))


def _unique_tasks(
    paths: Sequence[str | Path], site: SiteConfig, dbc: str | None, params: KinematicParams
) -> tuple[list[FileTask], list[str]]:
    """One task per distinct content (sha256), in input order, and a warning per duplicate.

    A ``.db3`` file of a bag folder becomes a task for the folder (two of its files, or the
    folder and one of them, are the same bag). A file that cannot be hashed gets its task
    anyway: :func:`ingest_file` reports why.
    """
    tasks: list[FileTask] = []
    notes: list[str] = []
    first: dict[str, str] = {}
    for p in paths:
        path = str(p)
        digest: str | None
        try:
            check_regular(path)  # never hash a FIFO or /dev/zero (ingest_file rejects it)
            root = bag_root(path) if is_sqlite_bag_file(path) else None
            path = str(root) if root is not None else path
            digest = bag_sha256(path)[0] if is_rosbag2(path) else file_sha256(path)
        except (OSError, AdtError):
            digest = None  # ingest_file rejects it with the reason
        if digest is not None and digest in first:
            notes.append(f"{p}: same content (sha256) as {first[digest]}; ingested once")
            continue
        if digest is not None:
            first[digest] = str(p)
        tasks.append(FileTask(path, site, dbc, params, digest))
    return tasks, notes

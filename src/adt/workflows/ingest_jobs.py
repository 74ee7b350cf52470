"""Ingest on an executor (:mod:`adt.workflows.executor`): one task per file. Each task is a
plain function of serialisable inputs returning a serialisable result, so ``local`` and
``ray`` run the same code and give the same results; the dataset is written by this process
after the tasks. It needs no training code (no torch): the depot's ingest runs without the
``train`` extra.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from adt.pipeline import IngestResult, SiteConfig, ingest
from adt.workflows.executor import Executor


def ingest_files(paths: Sequence[str | Path], site: SiteConfig, *, executor: Executor,
                 **options: Any) -> IngestResult:
    """:func:`adt.pipeline.ingestion.ingest` with one task per file on ``executor``
    (:func:`adt.pipeline.ingestion.run_file_tasks`); the dataset is written once, by this
    process, atomically. ``options``: those of ``ingest``."""
    return ingest(paths, site, executor=executor, **options)

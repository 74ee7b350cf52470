"""Ingest on an executor (:mod:`adt.workflows.executor`): one task per file. Each task is a
plain function of serialisable inputs returning a serialisable result, so ``local`` and
``ray`` run the same code and give the same results; the dataset is written by this process
after the tasks. It needs no training code (no torch): the depot's ingest runs without the
``train`` extra.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from adt.errors import ConfigError
from adt.pipeline.ingest import FileResult, FileTask, IngestResult, TaskRunner, ingest, ingest_file
from adt.pipeline.site import SiteConfig
from adt.workflows.executor import Executor, Outcome


def _rejection(task: FileTask, outcome: Outcome[FileResult]) -> FileResult:
    """A task's result, or its rejection when it raised or its worker died."""
    if outcome.value is not None:
        return outcome.value
    reason = outcome.failure.reason if outcome.failure else "no result"
    return FileResult(task.path, None, None, None, f"{task.path}: {reason}")


def file_runner(executor: Executor) -> TaskRunner:
    """The ingest's task runner on ``executor``: a file whose task fails (or whose worker dies)
    is that file's rejection; a site configuration error stops the run."""

    def run(tasks: list[FileTask], progress: Callable[[FileResult], None] | None
            ) -> list[FileResult]:
        def done(i: int, o: Outcome[Any]) -> None:
            if progress:
                progress(_rejection(tasks[i], o))

        outcomes = executor.map(ingest_file, tasks, on_done=done)
        for o in outcomes:
            if o.failure is not None and isinstance(o.failure.error, ConfigError):
                raise o.failure.error
        return [_rejection(t, o) for t, o in zip(tasks, outcomes, strict=True)]

    return run


def ingest_files(paths: Sequence[str | Path], site: SiteConfig, *, executor: Executor,
                 **options: Any) -> IngestResult:
    """:func:`adt.pipeline.ingest.ingest` with one task per file on ``executor``; the dataset
    is written once, by this process, atomically. ``options``: those of ``ingest``."""
    return ingest(paths, site, run_tasks=file_runner(executor), **options)

"""Ingest on an executor (:class:`adt.parallel.LocalExecutor`): the same dataset as one file
after another here, and a worker that dies on a file is that file's rejection, the others
ingested as ever."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from adt.parallel import LocalExecutor
from adt.pipeline.dataset import load_dataset
from adt.pipeline.ingestion import FileResult, ingest
from adt.pipeline.site import load_site

SITE = load_site()


def test_a_pool_gives_the_dataset_of_one_file_after_another(
    sim_files: dict[str, Path], tmp_path: Path
) -> None:
    files = [sim_files["haul.mcap"], sim_files["test.blf"]]
    seen: list[FileResult] = []
    here = ingest(files, SITE, out=tmp_path / "here")
    pooled = ingest(files, SITE, out=tmp_path / "pool", progress=seen.append,
                    executor=LocalExecutor(2, start_method="fork"))
    assert pooled.id == here.id and pooled.rows == here.rows
    assert sorted(r.path for r in seen) == sorted(str(f) for f in files)
    assert here.dataset is not None and pooled.dataset is not None
    a, b = load_dataset(here.dataset), load_dataset(pooled.dataset)
    assert a.table.column_names == b.table.column_names
    for name in ("t", "phi", "alpha", "alpha_std"):
        assert np.array_equal(a.column(name), b.column(name))  # bit for bit


def test_a_worker_dying_on_a_file_is_that_files_rejection(
    sim_files: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import adt.pipeline.ingestion as ingest_mod

    crash = tmp_path / "crash.mcap"
    crash.write_bytes(sim_files["test.mcap"].read_bytes() + b"\0")  # another sha256
    real = ingest_mod.read_source

    def dying(path: str, *args: object) -> object:
        if path.endswith("crash.mcap"):
            os._exit(3)  # as a segfault in a reader would: the process is gone
        return real(path, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(ingest_mod, "read_source", dying)  # forked workers inherit it
    files = [str(sim_files["haul.mcap"]), str(crash), str(sim_files["test.mcap"])]
    res = ingest(files, SITE, out=tmp_path / "ds",
                 executor=LocalExecutor(2, start_method="fork"))
    assert res.files == [files[0], files[2]]
    assert [r.path for r in res.rejected] == [str(crash)]
    assert res.rejected[0].reason.startswith(f"{crash}: worker died")

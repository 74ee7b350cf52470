"""Many processes registering at once, and a process killed in the middle of a registration."""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import runpy
import signal
import sqlite3
import time
from pathlib import Path

import pytest

from adt.registry import PAUSE_ENV, LocalRegistry, ModelMetadata, Registry, open_registry

WORKER = str(Path(__file__).with_name("_worker.py"))
SPAWN = multiprocessing.get_context("spawn")


def _worker(
    root: Path | str, index: int, start: object = None
) -> multiprocessing.process.BaseProcess:
    return SPAWN.Process(
        target=runpy.run_path,
        args=(WORKER,),
        kwargs={
            "init_globals": {"ROOT": str(root), "INDEX": index, "START": start},
            "run_name": "__main__",
        },
    )


def _write_locked(index_path: Path) -> bool:
    """True while another connection holds the index's write lock (it is inside BEGIN IMMEDIATE)."""
    conn = sqlite3.connect(index_path, timeout=0, isolation_level=None)
    try:
        conn.execute("BEGIN IMMEDIATE")
    except sqlite3.OperationalError as exc:
        assert "locked" in str(exc)
        return True
    else:
        conn.execute("ROLLBACK")
        return False
    finally:
        conn.close()


def test_eight_processes_get_consecutive_versions(
    registry: Registry, backing: LocalRegistry
) -> None:
    """Eight writers at once, on the folder or through the server: v1..v8, no duplicates."""
    root = backing.root
    start = SPAWN.Event()
    workers = [_worker(registry.location, i, start) for i in range(8)]
    for worker in workers:
        worker.start()
    start.set()
    for worker in workers:
        worker.join(60)
    assert [w.exitcode for w in workers] == [0] * 8

    assert [v.number for v in registry.list()] == list(range(1, 9))
    registry = LocalRegistry(root)
    versions = registry.list()
    assert [v.number for v in versions] == list(range(1, 9))
    assert sorted(v.metadata.extra["worker"] for v in versions) == list(range(8))
    for v in versions:
        worker = v.metadata.extra["worker"]
        assert registry.read(v, "weights.bin") == f"worker {worker}".encode()
        assert registry.read(v, "notes.json") == b"{}"
    assert registry.verify() == []
    conn = sqlite3.connect(registry.index_path)
    try:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert conn.execute("SELECT COUNT(*) FROM artifacts").fetchone()[0] == 16
    finally:
        conn.close()


def test_killed_registration_leaves_no_half_version(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tmp_path / "registry"
    registry = open_registry(root)
    registry.register({"weights.bin": b"first"}, _metadata_of_worker(-1))
    monkeypatch.setenv(PAUSE_ENV, "30")  # test-only hook, inherited by the child
    child = _worker(root, 7)
    child.start()
    child_object = registry.objects.path(_sha(b"worker 7"))
    deadline = time.monotonic() + 20
    while not (child_object.exists() and _write_locked(registry.index_path)):
        assert time.monotonic() < deadline, "the child never reached the pause"
        assert child.is_alive(), f"the child ended early (exit code {child.exitcode})"
        time.sleep(0.02)
    assert child.pid is not None
    os.kill(child.pid, signal.SIGKILL)
    child.join(10)
    assert child.exitcode == -signal.SIGKILL
    monkeypatch.delenv(PAUSE_ENV)

    # Objects written, version row inserted but never committed: no trace of v2 in the index.
    assert [v.number for v in registry.list()] == [1]
    assert child_object.exists()
    assert registry.verify() == []

    nxt = registry.register({"weights.bin": b"after the crash"}, _metadata_of_worker(8))
    assert nxt.number == 2
    assert registry.resolve("v2").metadata.extra == {"worker": 8}
    assert [v.number for v in open_registry(root).list()] == [1, 2]
    assert child_object in registry.gc(older_than_s=0)
    assert registry.verify() == []


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _metadata_of_worker(index: int) -> ModelMetadata:
    return ModelMetadata(method="exact", labels="truth", git_commit=None, extra={"worker": index})

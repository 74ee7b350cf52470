"""Registry operations: gc (a dry run by default), a verified online backup, a restore, and
an old index (schema 1) that migrates forward."""

from __future__ import annotations

import hashlib
import os
import socket
import sqlite3
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

import pytest

import cli_runner
from adt.errors import ConfigError, IntegrityError
from adt.registry import LocalRegistry, ModelMetadata
from adt.registry.index import SCHEMA_VERSION
from adt.registry.maintenance import backup, garbage, restore
from adt.registry.objects import TEMP_PREFIX
from adt.registry.tokens import add_token


def _meta() -> ModelMetadata:
    return ModelMetadata(method="exact", labels="truth", git_commit=None)


def _filled(root: Path, n: int = 3) -> LocalRegistry:
    reg = LocalRegistry(root)
    for i in range(n):
        reg.register({"weights.bin": f"weights {i}".encode() * 50}, _meta())
    reg.set_alias("v2", "production", who="test")
    return reg


def _age(path: Path, seconds: float) -> None:
    then = time.time() - seconds
    os.utime(path, (then, then))


def test_gc_is_a_dry_run_unless_applied(tmp_path: Path) -> None:
    reg = _filled(tmp_path / "registry")
    orphan = reg.objects.path(reg.objects.put(b"no version refers to me"))
    fresh = reg.objects.path(reg.objects.put(b"a registration in progress"))
    temp = orphan.parent / f"{TEMP_PREFIX}dead-writer"
    temp.write_bytes(b"half")
    _age(orphan, 7200)
    _age(temp, 7200)
    root = str(reg.root)
    listed = cli_runner.run_json("registry", "gc", "--registry", root)
    assert listed["applied"] is False and sorted(listed["paths"]) == sorted(
        [str(orphan), str(temp)]) and listed["bytes"] == len(b"no version refers to me") + 4
    assert orphan.exists() and temp.exists()  # nothing removed by a dry run
    done = cli_runner.run_json("registry", "gc", "--apply", "--registry", root)
    assert done["applied"] is True and len(done["paths"]) == 2
    assert not orphan.exists() and not temp.exists() and fresh.exists()
    assert reg.verify() == [] and len(reg.list()) == 3
    assert garbage(reg).paths == []


def test_a_writable_server_removes_killed_writers_leftovers_at_start(tmp_path: Path) -> None:
    """What kill -9 during uploads leaves (a temp file, an object no version refers to) is
    gone once ``adt serve --tokens`` has started, and it says so; a version's objects stay."""
    reg = _filled(tmp_path / "registry")
    orphan = reg.objects.path(reg.objects.put(b"uploaded, never registered"))
    temp = orphan.parent / f"{TEMP_PREFIX}killed-writer"
    temp.write_bytes(b"half an upload")
    _age(orphan, 7200)
    _age(temp, 7200)
    tokens = tmp_path / "tokens.json"
    add_token(tokens, "training", "write")
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    proc = cli_runner.start("serve", "--registry", str(reg.root), "--tokens", str(tokens),
                            "--port", str(port), stdout=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/v1/health", timeout=2):
                    break
            except OSError:
                assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
                assert time.monotonic() < deadline, "adt serve did not start"
                time.sleep(0.05)
        assert not orphan.exists() and not temp.exists()
        assert reg.verify() == [] and len(reg.list()) == 3
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=20)
    assert "removed 2 leftover file(s) of killed writers" in err, err


def test_backup_while_writers_register_is_consistent_and_verified(tmp_path: Path) -> None:
    reg = _filled(tmp_path / "registry")
    stop = threading.Event()

    def writer() -> None:
        i = 100
        while not stop.is_set():
            LocalRegistry(reg.root).register({"weights.bin": f"w {i}".encode() * 4000}, _meta())
            i += 1

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        time.sleep(0.2)
        copy = backup(reg.root, tmp_path / "backup")
    finally:
        stop.set()
        thread.join(30)
    saved = LocalRegistry(tmp_path / "backup", create=False)
    live = reg.list()
    assert copy.versions == len(saved.list()) >= 3 and copy.schema_version == SCHEMA_VERSION
    assert saved.list() == live[:copy.versions]  # one moment of the live registry
    assert saved.aliases() == {"production": 2} and saved.verify() == []
    assert saved.read(saved.resolve("production"), "weights.bin") == b"weights 1" * 50
    assert saved.alias_history("production")[0].who == "test"
    assert not [p for p in (tmp_path).iterdir() if p.name.startswith(".backup")]
    with pytest.raises(ConfigError, match="new or empty folder"):
        backup(reg.root, tmp_path / "backup")  # never over something there


def test_restore_verifies_and_never_overwrites(tmp_path: Path) -> None:
    reg = _filled(tmp_path / "registry")
    out = cli_runner.run_json("registry", "backup", str(tmp_path / "backup"), "--registry",
                              str(reg.root))
    assert out["versions"] == 3 and out["objects"] == 3
    got = cli_runner.run_json("registry", "restore", str(tmp_path / "backup"), "--registry",
                              str(tmp_path / "restored"))
    assert got["versions"] == 3 and got["aliases"] == 1
    restored = LocalRegistry(tmp_path / "restored", create=False)
    assert restored.list() == reg.list() and restored.aliases() == reg.aliases()
    code, _, err = cli_runner.run("registry", "restore", str(tmp_path / "backup"),
                                  "--registry", str(reg.root))
    assert code == 2 and "new or empty folder" in err and err.count("\n") <= 1
    # a backup whose object was changed is refused, and nothing is made
    bad = next((tmp_path / "backup" / "objects").glob("??/*"))
    bad.chmod(0o644)
    bad.write_bytes(b"tampered")
    with pytest.raises(IntegrityError, match="sha256"):
        restore(tmp_path / "backup", tmp_path / "again")
    assert not (tmp_path / "again").exists()
    code, _, err = cli_runner.run("registry", "gc", "--registry", "http://127.0.0.1:9")
    assert code == 2 and "registry folder, not a URL" in err


SCHEMA_1 = (
    "CREATE TABLE versions (number INTEGER PRIMARY KEY CHECK (number >= 1), "
    "created_at TEXT NOT NULL, metadata TEXT NOT NULL)",
    "CREATE TABLE artifacts (version INTEGER NOT NULL REFERENCES versions(number), "
    "name TEXT NOT NULL, sha256 TEXT NOT NULL, size INTEGER NOT NULL CHECK (size >= 0), "
    "PRIMARY KEY (version, name))",
    "CREATE TABLE aliases (name TEXT PRIMARY KEY, "
    "version INTEGER NOT NULL REFERENCES versions(number))",
    "CREATE TABLE alias_moves (id INTEGER PRIMARY KEY AUTOINCREMENT, name TEXT NOT NULL, "
    "from_version INTEGER REFERENCES versions(number), "
    "to_version INTEGER NOT NULL REFERENCES versions(number), who TEXT NOT NULL, "
    "at_us INTEGER NOT NULL)",
    "PRAGMA user_version = 1",
)


def _schema_1_registry(root: Path) -> bytes:
    """A registry folder as adt wrote it before schema 2 (no registrations table, no token
    column in the alias history): one version, aliased. Returns its artifact's bytes."""
    data = b"an artifact of the first schema"
    digest = hashlib.sha256(data).hexdigest()
    obj = root / "objects" / digest[:2] / digest
    obj.parent.mkdir(parents=True)
    obj.write_bytes(data)
    conn = sqlite3.connect(root / "index.sqlite3")
    for statement in SCHEMA_1:
        conn.execute(statement)
    conn.execute("INSERT INTO versions VALUES (1, '2025-01-01T00:00:00+00:00', ?)",
                 (_meta().model_dump_json(),))
    conn.execute("INSERT INTO artifacts VALUES (1, 'weights.bin', ?, ?)", (digest, len(data)))
    conn.execute("INSERT INTO aliases VALUES ('production', 1)")
    conn.execute("INSERT INTO alias_moves (name, from_version, to_version, who, at_us) "
                 "VALUES ('production', NULL, 1, 'old-adt', 1735689600000000)")
    conn.commit()
    conn.close()
    return data


def _schema(index: Path) -> int:
    conn = sqlite3.connect(index)
    try:
        return int(conn.execute("PRAGMA user_version").fetchone()[0])
    finally:
        conn.close()


def test_an_old_index_migrates_forward(tmp_path: Path) -> None:
    root = tmp_path / "old"
    data = _schema_1_registry(root)
    # a backup of it is a copy of the old schema (the source is only read) ...
    copy = backup(root, tmp_path / "backup")
    assert _schema(root / "index.sqlite3") == 1 and copy.schema_version == SCHEMA_VERSION
    # ... and opening the old registry migrates it in place, keeping what it held
    reg = LocalRegistry(root, create=False)
    assert _schema(root / "index.sqlite3") == SCHEMA_VERSION
    assert reg.read(reg.resolve("production"), "weights.bin") == data
    move = reg.alias_history("production")[0]
    assert move.who == "old-adt" and move.token is None
    assert reg.registered_by(reg.resolve("v1")) is None  # schema 1 did not record it
    v2 = reg.register({"weights.bin": b"new"}, _meta(), request_id="after-migration")
    assert v2.number == 2 and reg.registered_by(v2) is not None
    assert reg.verify() == []

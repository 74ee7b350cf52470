"""Registering, resolving and reading versions."""

from __future__ import annotations

import sqlite3
import subprocess
import sys
from collections.abc import Callable
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import pytest

import adt
from adt.errors import (
    ArtifactNotFoundError,
    InvalidModelError,
    ModelNotFoundError,
    RegistryError,
    RegistryNotFoundError,
)
from adt.registry import LocalRegistry, ModelMetadata, ModelVersion, Registry, open_registry

Make = Callable[..., ModelMetadata]
FILES = {"weights.bin": b"\x93NUMPY fake npz bytes", "notes.json": b'{"n": 3}'}


def test_round_trip(registry: Registry, make_metadata: Make) -> None:
    metadata = make_metadata(extra={"comparison": {"baseline": "v1", "better": True}})
    version = registry.register(FILES, metadata)
    assert version.number == 1
    assert version.name == "v1"
    assert version.sizes == {name: len(data) for name, data in FILES.items()}
    again = open_registry(registry.location).resolve("v1")
    assert again == version
    assert again.metadata == metadata
    for name, data in FILES.items():
        assert registry.read(again, name) == data


def test_metadata_defaults_are_traceable(make_metadata: Make) -> None:
    metadata = ModelMetadata(method="sparse", labels="ekf")
    assert metadata.package_version == adt.__version__
    assert metadata.created_at.tzinfo is not None
    assert metadata.created_at.utcoffset() == timedelta(0)
    assert metadata.git_commit is None or len(metadata.git_commit) == 40
    local = datetime(2026, 3, 1, 12, 0, tzinfo=timezone(timedelta(hours=2)))
    assert make_metadata(created_at=local).created_at == datetime(2026, 3, 1, 10, 0, tzinfo=UTC)


def test_non_finite_metrics_are_refused(registry: Registry, make_metadata: Make) -> None:
    for bad in (float("inf"), float("nan")):
        with pytest.raises(InvalidModelError, match=r"metric.* x not finite"):
            registry.register(FILES, make_metadata(validation_metrics={"x": bad, "y": 1.0}))
    assert registry.list() == []


def test_stored_non_finite_metrics_still_read(make_metadata: Make) -> None:
    """Versions registered before metrics had to be finite keep theirs (Infinity in JSON)."""
    stored = make_metadata(validation_metrics={"x": float("inf")}).model_dump_json()
    assert "Infinity" in stored
    assert ModelMetadata.model_validate_json(stored).validation_metrics["x"] == float("inf")


def test_refs_number_v_number_and_alias(registry: Registry, make_metadata: Make) -> None:
    for i in range(3):
        registry.register({"weights.bin": bytes([i])}, make_metadata())
    registry.set_alias("v2", "production")
    assert registry.resolve("v3").number == 3
    assert registry.resolve("3").number == 3
    assert registry.resolve("production").number == 2
    assert [v.number for v in registry.list()] == [1, 2, 3]
    assert registry.aliases_of(registry.resolve("2")) == ["production"]
    assert registry.aliases_of(registry.resolve("1")) == []


def test_unknown_ref_lists_what_exists(registry: Registry, make_metadata: Make) -> None:
    with pytest.raises(ModelNotFoundError, match="the registry is empty"):
        registry.resolve("v1")
    for _ in range(3):
        registry.register(FILES, make_metadata())
    registry.set_alias("1", "production")
    with pytest.raises(ModelNotFoundError) as info:
        registry.resolve("v9")
    assert str(info.value) == (
        f"no model 'v9' in {registry.location} (have v1..v3; aliases: production)"
    )
    assert isinstance(info.value, LookupError)
    with pytest.raises(ModelNotFoundError, match="'staging'"):
        registry.resolve("staging")
    with pytest.raises(ModelNotFoundError):
        registry.resolve("0")


def test_parent_version_must_exist(registry: Registry, make_metadata: Make) -> None:
    with pytest.raises(ModelNotFoundError, match="parent version 'v4'"):
        registry.register(FILES, make_metadata(parent_version=4))
    assert registry.list() == []
    registry.register(FILES, make_metadata())
    child = registry.register(FILES, make_metadata(parent_version=1))
    assert child.metadata.parent_version == 1


def test_unknown_file_of_a_version(registry: Registry, make_metadata: Make) -> None:
    version = registry.register(FILES, make_metadata())
    with pytest.raises(ArtifactNotFoundError, match=r"has: notes\.json, weights\.bin"):
        registry.read(version, "kernel.npz")


def test_identical_content_is_stored_once(
    registry: Registry, backing: LocalRegistry, make_metadata: Make
) -> None:
    a = registry.register(FILES, make_metadata())
    b = registry.register(FILES, make_metadata())
    assert (a.number, b.number) == (1, 2)
    assert a.files == b.files
    assert len(list(backing.objects.digests())) == len(FILES)


def test_versions_are_immutable_in_the_index(
    registry: Registry, backing: LocalRegistry, make_metadata: Make
) -> None:
    registry.register(FILES, make_metadata())
    conn = sqlite3.connect(backing.index_path)
    try:
        for statement in (
            "UPDATE versions SET metadata = '{}'",
            "DELETE FROM versions",
            "UPDATE artifacts SET sha256 = 'x'",
            "DELETE FROM artifacts",
        ):
            with pytest.raises(sqlite3.DatabaseError, match="immutable"):
                conn.execute(statement)
    finally:
        conn.close()
    assert registry.resolve("1").files == registry.list()[0].files


def test_index_is_wal(registry: Registry, backing: LocalRegistry, make_metadata: Make) -> None:
    registry.register({"weights.bin": b"x"}, make_metadata())  # the first write makes it
    conn = sqlite3.connect(backing.index_path)
    try:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    finally:
        conn.close()


def test_open_without_create(tmp_path: Path) -> None:
    with pytest.raises(RegistryNotFoundError, match="no model registry at"):
        open_registry(tmp_path / "nothing", create=False)
    assert not (tmp_path / "nothing").exists()
    reading = open_registry(tmp_path / "nothing")  # reading never creates a registry
    assert reading.list() == [] and reading.aliases() == {} and reading.verify() == []
    with pytest.raises(ModelNotFoundError, match="the registry is empty"):
        reading.resolve("production")
    assert not (tmp_path / "nothing").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(RegistryError, match="not a folder"):
        open_registry(tmp_path / "file")


def test_register_refuses_bad_input(registry: Registry, make_metadata: Make) -> None:
    with pytest.raises(RegistryError, match="at least one"):
        registry.register({}, make_metadata())
    with pytest.raises(TypeError, match="must be bytes"):
        registry.register({"a.txt": "text"}, make_metadata())  # type: ignore[dict-item]
    with pytest.raises(TypeError, match="ModelMetadata"):
        registry.register(FILES, {"method": "exact"})  # type: ignore[arg-type]


def test_model_version_rejects_unsafe_digests(make_metadata: Make) -> None:
    with pytest.raises(ValueError, match="sha256"):
        ModelVersion(number=1, metadata=make_metadata(), files={"a": "../../etc"}, sizes={})


def test_registry_does_not_import_torch() -> None:
    code = "import sys, adt.registry; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_kept_readers_see_every_commit_of_another_process(tmp_path: Path,
                                                          make_metadata: Make) -> None:
    """A server's registry keeps one read connection per thread: reused, and each read still
    sees what another writer (here a separate process) committed in between."""
    served = LocalRegistry(tmp_path / "registry")
    for _ in range(2):
        served.register({"notes.txt": b"x"}, make_metadata())
    served.set_alias("v1", "production")
    served.keep_readers = True
    assert served.aliases() == {"production": 1}
    kept = served._readers.conn
    script = ("import sys; from adt.registry import LocalRegistry; "
              "LocalRegistry(sys.argv[1]).set_alias('v2', 'production')")
    subprocess.run([sys.executable, "-c", script, str(served.root)], check=True)
    assert served.aliases() == {"production": 2}
    assert served.resolve("production").number == 2
    assert served._readers.conn is kept

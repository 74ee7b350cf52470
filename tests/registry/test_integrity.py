"""Changed or missing artifacts are refused; verify() reports them; gc() removes garbage."""

from __future__ import annotations

import os
from collections.abc import Callable

import pytest

from adt.errors import IntegrityError
from adt.registry import LocalRegistry, ModelMetadata, Registry

Make = Callable[..., ModelMetadata]
FILES = {"weights.bin": b"the weights", "notes.json": b'{"n": 3}'}


def test_tampered_artifact_is_refused(
    registry: Registry, backing: LocalRegistry, make_metadata: Make
) -> None:
    version = registry.register(FILES, make_metadata())
    path = backing.objects.path(version.files["weights.bin"])
    assert not os.access(path, os.W_OK) or os.geteuid() == 0  # stored read-only
    path.chmod(0o644)
    path.write_bytes(b"the weightZ")
    with pytest.raises(IntegrityError) as info:
        registry.read(registry.resolve("v1"), "weights.bin")
    message = str(info.value)
    assert "\n" not in message
    assert "'weights.bin'" in message and "v1" in message and "sha256 mismatch" in message
    assert registry.read(version, "notes.json") == FILES["notes.json"]
    assert registry.verify() == backing.verify()
    assert [p.split(" (")[0] for p in registry.verify()] == [message.split(" (")[0]]


def test_missing_artifact_is_refused(
    registry: Registry, backing: LocalRegistry, make_metadata: Make
) -> None:
    version = registry.register(FILES, make_metadata())
    backing.objects.path(version.files["notes.json"]).unlink()
    with pytest.raises(IntegrityError, match=r"'notes\.json' of v1 is missing"):
        registry.read(version, "notes.json")
    assert len(registry.verify()) == 1


def test_reregistering_repairs_a_damaged_object(
    registry: Registry, backing: LocalRegistry, make_metadata: Make
) -> None:
    version = registry.register(FILES, make_metadata())
    path = backing.objects.path(version.files["weights.bin"])
    path.chmod(0o644)
    path.write_bytes(b"garbage")
    registry.register(FILES, make_metadata())
    assert registry.verify() == []
    assert registry.read(version, "weights.bin") == FILES["weights.bin"]


def test_verify_is_empty_when_all_is_well(registry: Registry, make_metadata: Make) -> None:
    registry.register(FILES, make_metadata())
    registry.register({"other.bin": b"\x00\x01"}, make_metadata())
    assert registry.verify() == []


def test_gc_removes_only_unreferenced_old_files(
    backing: LocalRegistry, make_metadata: Make
) -> None:
    registry = backing
    version = registry.register(FILES, make_metadata())
    orphan = registry.objects.put(b"written by a registration that never committed")
    tmp = registry.objects.path(orphan).parent / ".tmp-interrupted"
    tmp.write_bytes(b"half")
    assert registry.gc() == []  # too young: could belong to a registration in progress
    removed = registry.gc(older_than_s=0)
    assert sorted(removed) == sorted([registry.objects.path(orphan), tmp])
    assert not tmp.exists()
    assert registry.verify() == []
    assert registry.read(version, "weights.bin") == FILES["weights.bin"]

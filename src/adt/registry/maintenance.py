"""Operations on a registry folder: its garbage, a verified backup, a restore.

- :func:`garbage` lists (and with ``apply`` removes) what no version needs: objects no
  version refers to and temporary files of writers that died, older than a grace period (a
  registration in progress keeps its objects). ``adt registry gc``; ``adt serve --service``
  runs it at start.
- :func:`backup` makes a consistent copy while the registry is in use (the folder is only
  read): the index through
  SQLite's online backup API (one snapshot, writers go on), then every object the snapshot
  refers to (objects never change and a referenced one is never removed), then the copy is
  verified (every object re-hashed, the same versions and aliases as the snapshot). It is
  built beside the destination and renamed into place, so a destination exists only whole.
- :func:`restore` copies a backup to a folder that holds no registry yet (never over a live
  one) the same way, and verifies the copy; the backup itself is only read. An older
  backup's index migrates forward in the copy.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
from dataclasses import dataclass
from pathlib import Path

from adt.atomic import atomic_folder
from adt.errors import ConfigError, IntegrityError, RegistryError
from adt.registry.index import SCHEMA_VERSION
from adt.registry.layout import INDEX_FILE, OBJECTS_DIR, object_path
from adt.registry.objects import file_sha256
from adt.registry.store import LocalRegistry
from adt.sqlite import opened


@dataclass(frozen=True)
class Garbage:
    """What :func:`garbage` found (and removed, if ``applied``): paths and their bytes."""

    paths: list[Path]
    bytes: int
    applied: bool


@dataclass(frozen=True)
class Copy:
    """A verified copy of a registry: where, its versions, aliases, objects and bytes, and
    its index's schema version."""

    path: Path
    versions: int
    aliases: int
    objects: int
    bytes: int
    schema_version: int


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


def garbage(registry: LocalRegistry, older_than_s: float = 3600.0, *,
            apply: bool = False) -> Garbage:
    """Objects no version refers to and temporary files of dead writers in ``registry``,
    older than ``older_than_s`` [s]; removed only with ``apply`` (else a dry run)."""
    if not registry.exists():
        raise RegistryError(f"no model registry at {registry.root}")
    sizes = {p: _size(p) for p in registry.gc(older_than_s, dry_run=True)}
    if not apply:
        return Garbage(list(sizes), sum(sizes.values()), False)
    removed = registry.gc(older_than_s)
    return Garbage(removed, sum(sizes.get(p, 0) for p in removed), True)


def _snapshot(source: Path, target: Path) -> None:
    """The index at ``source`` copied to ``target`` as one consistent snapshot (SQLite's
    online backup API: concurrent writers are not blocked; the copy is of one moment)."""
    try:
        with opened(source) as src:
            dst = sqlite3.connect(target)
            try:
                src.backup(dst)
            finally:
                dst.close()
    except sqlite3.Error as exc:
        raise RegistryError(f"cannot back up the index {source}: {exc}") from exc


def _referenced(index: Path) -> set[str]:
    with opened(index) as conn:
        return {d for (d,) in conn.execute("SELECT DISTINCT sha256 FROM artifacts")}


def _copy_objects(digests: set[str], source_objects: Path, target_objects: Path) -> int:
    """Copy the objects ``digests`` (verified while copied); their bytes."""
    total = 0
    for digest in sorted(digests):
        src = object_path(source_objects, digest)
        dst = object_path(target_objects, digest)
        dst.parent.mkdir(parents=True, exist_ok=True)
        try:
            shutil.copyfile(src, dst)
        except FileNotFoundError:
            raise IntegrityError(f"object {digest} is missing ({src}): the registry needs "
                                 "`adt models verify` before a backup") from None
        if file_sha256(dst) != digest:
            raise IntegrityError(f"object {digest} does not match its sha256 ({src})")
        os.chmod(dst, 0o444)
        total += dst.stat().st_size
    return total


def _verified(folder: Path) -> Copy:
    """Check the registry copy at ``folder`` (ours: opening it migrates its index): every
    object of every version present and re-hashed."""
    copy = LocalRegistry(folder, create=False)
    problems = copy.verify()
    if problems:
        raise IntegrityError(f"{folder}: {len(problems)} problem(s), first: {problems[0]}")
    versions, aliases = copy.list(), copy.aliases()
    with opened(folder / INDEX_FILE) as conn:
        (schema,) = conn.execute("PRAGMA user_version").fetchone()
    digests = {d for v in versions for d in v.files.values()}
    size = sum(_size(object_path(folder / OBJECTS_DIR, d)) for d in digests)
    return Copy(folder, len(versions), len(aliases), len(digests), size, int(schema))


def _fresh(dest: Path, what: str) -> None:
    if dest.exists() and (not dest.is_dir() or any(dest.iterdir())):
        raise ConfigError(f"{dest}: {what} must be a new or empty folder")


def backup(root: Path, dest: Path) -> Copy:
    """A verified, consistent copy of the registry folder ``root`` (in use or not) at the new
    folder ``dest``: see the module's docstring. ``root`` is only read (an older index is
    migrated in the copy, not there)."""
    if not (root / INDEX_FILE).is_file():
        raise RegistryError(f"no model registry at {root}")
    _fresh(dest, "a backup's destination")
    with atomic_folder(dest) as work:
        _snapshot(root / INDEX_FILE, work / INDEX_FILE)
        (work / OBJECTS_DIR).mkdir()
        _copy_objects(_referenced(work / INDEX_FILE), root / OBJECTS_DIR, work / OBJECTS_DIR)
        checked = _verified(work)
    return Copy(dest, checked.versions, checked.aliases, checked.objects, checked.bytes,
                checked.schema_version)


def restore(source: Path, dest: Path) -> Copy:
    """The backup at ``source``, verified, copied to ``dest`` (a folder with no registry):
    see the module's docstring. Its index migrates to :data:`SCHEMA_VERSION` on the way."""
    if not (source / INDEX_FILE).is_file():
        raise ConfigError(f"{source}: not a registry backup (no {INDEX_FILE})")
    _fresh(dest, "a restore's destination")
    with atomic_folder(dest) as work:  # the backup itself is only read
        _snapshot(source / INDEX_FILE, work / INDEX_FILE)
        (work / OBJECTS_DIR).mkdir()
        _copy_objects(_referenced(work / INDEX_FILE), source / OBJECTS_DIR,
                      work / OBJECTS_DIR)
        checked = _verified(work)
    if checked.schema_version != SCHEMA_VERSION:
        raise RegistryError(f"{dest}: the restored index has schema {checked.schema_version}, "
                            f"not {SCHEMA_VERSION}")
    return Copy(dest, checked.versions, checked.aliases, checked.objects, checked.bytes,
                checked.schema_version)

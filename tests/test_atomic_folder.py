"""A folder is written whole or not at all (adt.atomic.atomic_folder)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from adt.atomic import OWNER_FILE, atomic_folder


def test_a_clean_exit_puts_the_whole_folder_in_place(tmp_path: Path) -> None:
    target = tmp_path / "out"
    with atomic_folder(target) as work:
        (work / "a.txt").write_text("a")
        assert not target.exists() and (work / OWNER_FILE).exists()
    assert sorted(p.name for p in target.iterdir()) == ["a.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o777 & ~umask


def test_an_exception_leaves_the_old_folder_untouched(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with pytest.raises(RuntimeError), atomic_folder(target, replace=True) as work:
        (work / "new.txt").write_text("new")
        raise RuntimeError("stopped")
    assert [p.name for p in target.iterdir()] == ["old.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_replace_swaps_and_without_it_a_full_folder_stays(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with pytest.raises(OSError), atomic_folder(target) as work:
        (work / "new.txt").write_text("new")
    assert [p.name for p in target.iterdir()] == ["old.txt"]
    with atomic_folder(target, replace=True) as work:
        (work / "new.txt").write_text("new")
    assert [p.name for p in target.iterdir()] == ["new.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]

"""A full disk is exit 2 with one line naming the file, and 507 with a JSON error on the
server: a real 1 MiB tmpfs, filled, under a real registry."""

from __future__ import annotations

import json
import os
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

import cli_runner
from adt.errors import RegistryError
from adt.registry import HttpRegistry, LocalRegistry, ModelMetadata
from adt.registry.server import BackgroundServer

from .conftest import TOKENS, token_store


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 1 MiB tmpfs at ``tmp_path/disk`` (skipped where mounting is not allowed)."""
    root = tmp_path / "disk"
    root.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(root)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root or CAP_SYS_ADMIN): "
                    f"{done.stderr.strip()}")
    try:
        yield root
    finally:
        subprocess.run(["umount", "-l", str(root)], check=False)


def _fill(root: Path, leave: int) -> None:
    """Fill the file system at ``root`` to ENOSPC, then free ``leave`` bytes."""
    fill = root / "fill"
    fd = os.open(fill, os.O_WRONLY | os.O_CREAT)
    try:
        while True:
            os.write(fd, bytes(4096))
    except OSError:
        pass  # ENOSPC: full, as wanted
    finally:
        os.close(fd)
    os.truncate(fill, max(fill.stat().st_size - leave, 0))


def _registry(root: Path) -> LocalRegistry:
    reg = LocalRegistry(root / "registry")
    v = reg.register({"notes.txt": b"hello"}, ModelMetadata(method="exact", labels="truth"))
    reg.set_alias(v.name, "staging")
    return reg


def test_alias_move_on_a_full_disk_is_exit_2_naming_the_index(small_disk: Path) -> None:
    _registry(small_disk)
    _fill(small_disk, 40_000)  # room to open the index, none to write the move
    done = cli_runner.run("models", "alias", "v1", "production", "--registry",
                          str(small_disk / "registry"), expect=2)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr
    assert lines[0].startswith(f"error: {small_disk / 'registry'}")
    assert "disk full" in lines[0] or "disk I/O error" in lines[0]


def test_server_answers_507_with_a_json_error(
    small_disk: Path, served: Callable[..., BackgroundServer]
) -> None:
    server = served(_registry(small_disk), token_store())
    _fill(small_disk, 40_000)
    client = HttpRegistry(server.url, token=TOKENS["admin"])
    with pytest.raises(RegistryError, match="507") as info:
        client.set_alias("v1", "production")
    assert "index.sqlite3" in str(info.value) and "disk full" in str(info.value)
    status, body, _ = client.request(
        "PUT", "/v1/aliases/production", b'{"ref": "v1", "who": null, "only_if_at": "any"}',
        {"Content-Type": "application/json", "Authorization": f"Bearer {TOKENS['admin']}"})
    assert status == 507
    doc = json.loads(body)
    assert doc["type"] == "InsufficientStorage" and "index.sqlite3" in doc["error"]

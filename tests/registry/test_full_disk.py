"""A full disk is exit 2 with one line naming the file, and 507 with a JSON error on the
server: a real 1 MiB tmpfs, filled, under a real registry."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

import cli_runner
from adt.errors import RegistryError
from adt.registry import HttpRegistry, LocalRegistry, ModelMetadata
from adt.registry.server import BackgroundServer
from small_disk import fill, mounted

from .conftest import TOKENS, token_store


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 1 MiB tmpfs at ``tmp_path/disk``."""
    with mounted(tmp_path / "disk", "1m") as root:
        yield root


def _registry(root: Path) -> LocalRegistry:
    reg = LocalRegistry(root / "registry")
    v = reg.register({"notes.txt": b"hello"}, ModelMetadata(method="exact", labels="truth"))
    reg.set_alias(v.name, "staging")
    return reg


def test_alias_move_on_a_full_disk_is_exit_2_naming_the_index(small_disk: Path) -> None:
    _registry(small_disk)
    fill(small_disk, 40_000)  # room to open the index, none to write the move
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
    fill(small_disk, 40_000)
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

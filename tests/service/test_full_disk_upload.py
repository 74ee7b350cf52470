"""A recording pushed onto a full disk stores nothing: a real 16 MiB tmpfs under the
service's home, filled, and a real upload through the HTTP route."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from adt.errors import ServiceError
from adt.parallel import LocalExecutor
from service_home import make_home, running_service
from small_disk import fill, mounted


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 16 MiB tmpfs at ``tmp_path/disk``."""
    with mounted(tmp_path / "disk", "16m") as root:
        yield root


def test_an_upload_onto_a_full_disk_is_507_and_keeps_nothing(small_disk: Path,
                                                             tmp_path: Path) -> None:
    home = make_home(small_disk)
    recording = tmp_path / "big.mcap"
    recording.write_bytes(os.urandom(6 << 20))  # 6 MiB: more than is left
    with LocalExecutor(1) as pool, running_service(home, pool) as run:
        filler = fill(small_disk, leave=1 << 20)
        with pytest.raises(ServiceError, match=r"507|[Nn]o space left"):
            run.client.push(recording, "quarry")
        store = run.home / "service" / "recordings"
        assert not any((store / ".incoming").glob("*")), "the upload's temp file is left"
        assert not [p for p in store.glob("*") if not p.name.startswith(".")]
        assert run.service.db.recordings(None) == [] and run.client.jobs() == []
        # room again: the same push is taken, whole
        filler.unlink()
        receipt = run.client.push(recording, "quarry")
        assert receipt.created and receipt.recording.size == 6 << 20
        assert receipt.recording.sha256 == hashlib.sha256(recording.read_bytes()).hexdigest()

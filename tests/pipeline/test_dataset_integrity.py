"""Datasets are verified on load and before reuse: changed, cut or missing data, an edited
id; stale temporary folders of killed writers are removed by the next write."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from adt.atomic import remove_stale_temp_folders
from adt.errors import DatasetError
from adt.pipeline.dataset import DATA_FILE, METADATA_FILE, load_dataset, verify_dataset
from adt.pipeline.ingestion import ingest
from adt.pipeline.site import load_site

SITE = load_site("default")


@pytest.fixture()
def dataset(tmp_path: Path, sim_files: dict[str, Path]) -> Path:
    res = ingest([sim_files["haul.mcap"]], SITE, out=tmp_path / "ds")
    assert res.created and res.dataset is not None
    return res.dataset


def test_a_fresh_dataset_verifies(dataset: Path) -> None:
    assert verify_dataset(dataset) == []
    meta = json.loads((dataset / METADATA_FILE).read_text())
    assert len(meta["data_sha256"]) == 64


def test_flipped_bytes_are_refused(dataset: Path) -> None:
    data = bytearray((dataset / DATA_FILE).read_bytes())
    mid = len(data) // 2
    data[mid:mid + 200] = bytes(b ^ 0xFF for b in data[mid:mid + 200])
    (dataset / DATA_FILE).write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=r"sha256 .* was changed or cut"):
        load_dataset(dataset)


def test_missing_data_is_refused(dataset: Path) -> None:
    (dataset / DATA_FILE).unlink()
    with pytest.raises(DatasetError, match="missing"):
        load_dataset(dataset)


def test_edited_id_is_refused(dataset: Path) -> None:
    meta = json.loads((dataset / METADATA_FILE).read_text())
    meta["id"] = "ds-0123456789abcdef"
    (dataset / METADATA_FILE).write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="the metadata was edited"):
        load_dataset(dataset)


def test_reingest_rebuilds_a_cut_dataset(dataset: Path, sim_files: dict[str, Path]) -> None:
    (dataset / DATA_FILE).write_bytes(b"")
    again = ingest([sim_files["haul.mcap"]], SITE, out=dataset)
    assert again.created
    assert verify_dataset(dataset) == []
    assert len(load_dataset(dataset)) == again.rows
    same = ingest([sim_files["haul.mcap"]], SITE, out=dataset)
    assert not same.created  # a verified folder is reused
    assert [p.name for p in dataset.parent.iterdir()] == [dataset.name]


def test_stale_temp_folders_of_dead_writers_go_live_ones_stay(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    host = socket.gethostname()
    for name, owner in ((".ds-a.tmp-1", f"{host} {dead}"), (".ds-b.tmp-2", f"{host} {os.getpid()}"),
                        (".ds-c.tmp-3", None), (".ds-d.tmp-4", f"otherhost {dead}")):
        (tmp_path / name).mkdir()
        if owner:
            (tmp_path / name / ".owner").write_text(owner)
    old = time.time() - 3600
    os.utime(tmp_path / ".ds-c.tmp-3", (old, old))
    removed = remove_stale_temp_folders(tmp_path)
    assert sorted(p.name for p in removed) == [".ds-a.tmp-1", ".ds-c.tmp-3"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".ds-b.tmp-2", ".ds-d.tmp-4"]
    shutil.rmtree(tmp_path / ".ds-b.tmp-2")


def test_a_killed_ingest_leaves_nothing_the_next_one_keeps(
    tmp_path: Path, sim_files: dict[str, Path]
) -> None:
    code = ("import sys, os, signal\n"
            "import adt.pipeline.dataset as d\n"
            "real = d.file_sha256\n"
            "def die(p):\n"
            "    os.kill(os.getpid(), signal.SIGKILL)\n"
            "d.file_sha256 = lambda p: die(p) if str(p).endswith('data.parquet') else real(p)\n"
            "from adt.pipeline.ingestion import ingest\nfrom adt.pipeline.site import load_site\n"
            f"ingest([r'{sim_files['haul.mcap']}'], load_site('default'), "
            f"out=r'{tmp_path / 'ds'}')\n")
    proc = subprocess.run([sys.executable, "-c", code], check=False)
    assert proc.returncode == -9
    left = [p.name for p in tmp_path.iterdir()]
    assert len(left) == 1 and left[0].startswith(".ds.tmp-")
    res = ingest([sim_files["haul.mcap"]], SITE, out=tmp_path / "ds")
    assert res.created
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]

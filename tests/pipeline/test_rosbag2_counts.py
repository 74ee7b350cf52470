"""rosbag2 ``metadata.yaml`` message counts that disagree with the split files are a warning
at ingest naming the key (the total, a topic's, a file's); a bag whose counts agree has none.
MCAP storage counts come from each split file's summary, SQLite storage from its table."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from adt.pipeline.ingestion import ingest
from adt.pipeline.site import parse_site
from adt.simulator.recording import Recording
from ros2_bags import mcap_to_sqlite, ros2_site_text, write_rosbag2

SITE = parse_site(ros2_site_text(), "ros2.toml")
Info = dict[str, Any]


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory, haul_recording: Recording
         ) -> dict[str, Path]:
    """An MCAP bag of one split file and its SQLite twin (counts written by rosbags)."""
    root = tmp_path_factory.mktemp("counts")
    mcap_bag = write_rosbag2(root / "haul_mcap", haul_recording, splits=1)
    return {"mcap": mcap_bag, "sqlite": mcap_to_sqlite(mcap_bag, root / "haul_db3")}


def _copy(bags: dict[str, Path], kind: str, tmp: Path, edit: Callable[[Info], None] | None
          ) -> Path:
    out = Path(shutil.copytree(bags[kind], tmp / bags[kind].name))
    if edit is not None:
        meta = yaml.safe_load((out / "metadata.yaml").read_text())
        edit(meta["rosbag2_bagfile_information"])
        (out / "metadata.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return out


def _count_warnings(folder: Path, tmp: Path) -> list[str]:
    res = ingest([folder], SITE, out=tmp / "ds")
    assert res.dataset is not None and not res.rejected, res.rejected
    return [w for w in res.warnings if "metadata.yaml" in w]


@pytest.mark.parametrize("kind", ["mcap", "sqlite"])
def test_counts_that_agree_give_no_warning(bags: dict[str, Path], tmp_path: Path,
                                           kind: str) -> None:
    assert _count_warnings(_copy(bags, kind, tmp_path, None), tmp_path) == []


def _total(info: Info) -> None:
    info["message_count"] = 10**12


def _topic(info: Info) -> None:
    info["topics_with_message_count"][0]["message_count"] += 1


def _file(info: Info) -> None:
    for f in info["files"]:
        f["message_count"] = 3


def _not_a_count(info: Info) -> None:
    info["message_count"] = "lots"


@pytest.mark.parametrize(("edit", "expect"), [
    (_total, "message_count is 1000000000000 but the split files hold"),
    (_topic, "topics_with_message_count[0]"),
    (_file, "files[0].message_count"),
    (_not_a_count, "'lots' is not a message count"),
])
@pytest.mark.parametrize("kind", ["mcap", "sqlite"])
def test_counts_that_disagree_are_a_warning(
    bags: dict[str, Path], tmp_path: Path, kind: str, edit: Callable[[Info], None],
    expect: str,
) -> None:
    found = _count_warnings(_copy(bags, kind, tmp_path, edit), tmp_path)
    assert any(expect in w for w in found), found
    assert len(found) == 1, found

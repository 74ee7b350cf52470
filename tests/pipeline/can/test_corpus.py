"""Every file of the python-can corpus is read or refused with a reason, in one call."""

from __future__ import annotations

from pathlib import Path

from adt.pipeline.can import read_can_files

CORPUS = Path(__file__).resolve().parents[2] / "data" / "corpus" / "python-can"


def test_corpus_read_or_refused(tmp_path: Path) -> None:
    paths = sorted(CORPUS.iterdir())
    empty = tmp_path / "empty.asc"
    empty.write_text("")
    damaged = tmp_path / "damaged.blf"
    damaged.write_bytes(b"LOGG" + bytes(200))  # a BLF signature, then nothing
    results, rejected = read_can_files([*paths, empty, damaged])
    # python-can's own logs all read, in the order given; only the two made here are refused
    assert [r.path for r in results] == [str(p) for p in paths]
    assert sorted(rejected) == sorted([str(empty), str(damaged)])
    assert rejected[str(empty)] == f"{empty}: file is empty"
    for path, reason in rejected.items():
        assert "\n" not in reason and reason.startswith(f"{path}: "), reason
    for r in results:
        c = r.counts
        assert c.frames >= 1 and c.data_frames + c.error_frames + c.remote_frames == c.frames, r
        assert c.fd_frames <= c.frames and c.extended_frames <= c.frames
    counts = {Path(r.path).name: r.counts for r in results}
    assert counts["issue_1256.asc"].data_frames == 1457  # the one long log
    assert (counts["logfile.asc"].error_frames, counts["logfile.asc"].remote_frames) == (4, 4)
    assert counts["test_CanMessage.asc.gz"] == counts["test_CanMessage.asc"]  # gzip is unwrapped

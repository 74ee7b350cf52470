"""Every file of the python-can corpus is read or refused with a reason, in one call."""

from __future__ import annotations

from pathlib import Path

from adt.pipeline.can import read_can_files

CORPUS = Path(__file__).resolve().parents[2] / "data" / "corpus" / "python-can"


def test_corpus_read_or_refused(tmp_path: Path) -> None:
    paths = sorted(CORPUS.iterdir())
    empty = tmp_path / "empty.asc"
    empty.write_text("")
    results, rejected = read_can_files([*paths, empty])
    assert len(results) + len(rejected) == len(paths) + 1
    assert str(empty) in rejected
    for reason in rejected.values():
        assert ("\n" not in reason and reason.startswith(str(tmp_path))) or ":" in reason
    by_name = {Path(r.path).name: r for r in results}
    assert by_name["issue_1256.asc"].counts.frames == 1457
    assert by_name["test_CanMessage.asc.gz"].counts.frames == 2
    assert by_name["logfile_errorframes.asc"].counts.error_frames == 3
    assert by_name["test_CanFdMessage64.blf"].counts.fd_frames == 2
    assert by_name["test_CanRemoteMessage.asc"].counts.remote_frames == 3
    assert sum(r.counts.frames for r in results) > 1500

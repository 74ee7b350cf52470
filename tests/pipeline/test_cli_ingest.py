"""``adt ingest`` end to end: JSON output, rejections, --strict, exit codes."""

from __future__ import annotations

import json
import re
from pathlib import Path

from cli_runner import run


def test_ingest_default_site_no_flags(
    sim_files: dict[str, Path], tmp_path: Path
) -> None:
    code, out, _ = run("ingest", str(sim_files["haul.mcap"]), "--home", str(tmp_path),
                        "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["id"].startswith("ds-") and doc["rows"] > 400 and doc["segments"] == 1
    assert Path(doc["dataset"]) == tmp_path / "datasets" / doc["id"]
    assert doc["files"] == [str(sim_files["haul.mcap"])] and doc["rejected"] == []


def test_bad_files_are_rejected_others_go_on(
    sim_files: dict[str, Path], tmp_path: Path
) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello world, not mcap")
    cut = tmp_path / "cut.mcap"
    raw = sim_files["test.mcap"].read_bytes()
    cut.write_bytes(raw[: len(raw) * 3 // 4])
    args = ["ingest", str(empty), str(sim_files["haul.mcap"]), str(junk), str(cut),
            "--home", str(tmp_path), "--json", "--jobs", "2"]
    code, out, _ = run(*args)
    assert code == 0
    doc = json.loads(out)
    assert doc["files"] == [str(sim_files["haul.mcap"]), str(cut)]
    reasons = {r["path"]: r["reason"] for r in doc["rejected"]}
    assert reasons[str(empty)] == f"{empty} (byte 0): empty file"
    assert reasons[str(junk)].startswith(f"{junk} (byte 0): not an MCAP file")
    meta = json.loads((Path(doc["dataset"]) / "metadata.json").read_text())
    assert any("truncated" in w for w in meta["quality"]["warnings"])
    assert len(meta["quality"]["rejected"]) == 2

    code, out, err = run(*args, "--strict")
    assert code == 2 and json.loads(out)["exit_code"] == 2  # --json: the error on stdout
    assert err.strip().startswith("error: --strict: 2 file(s) rejected; first:")
    assert len(err.strip().splitlines()) == 1  # one line, nothing written


def test_every_file_rejected_exits_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 3)
    code, out, err = run("ingest", str(bad), "--home", str(tmp_path), "--json")
    assert code == 2 and json.loads(out)["exit_code"] == 2
    assert "every input file was rejected" in err
    assert "Traceback" not in err


def test_missing_file_and_bad_site(tmp_path: Path) -> None:
    code, _, err = run("ingest", str(tmp_path / "nope.mcap"), "--home", str(tmp_path))
    assert code == 2 and "nope.mcap" in err and "cannot open" in err
    site = tmp_path / "s.toml"
    site.write_text("[signals]\n")
    code, _, err = run("ingest", str(tmp_path / "x.mcap"), "--site-file", str(site))
    assert code == 2 and "signals missing" in err


CORPUS = Path(__file__).resolve().parents[1] / "data" / "corpus" / "python-can"


def test_real_can_logs_each_read_or_refused(
    tmp_path: Path
) -> None:
    """Logs from other tools (ASC, BLF, TRC 1.0-2.1, CAN FD, error/remote frames, gzip) in
    one call: each is read and, lacking the site's J1939 signals, refused with its reason."""
    files = sorted(p for p in CORPUS.iterdir() if p.is_file())
    code, out, err = run("ingest", *map(str, files), "--home", str(tmp_path))
    assert code == 2 and out == ""
    lines = [ln for ln in err.splitlines() if ln.startswith("rejected: ")]
    assert len(lines) == len(files)
    for f, line in zip(files, lines, strict=True):
        assert line.startswith(f"rejected: {f}")
        assert "not found" in line or "(" in line
    assert "every input file was rejected" in err


def test_ingest_names_its_stages(
    sim_files: dict[str, Path], tmp_path: Path
) -> None:
    """Stamped stage lines (adt.cli._stages) without a terminal too; none under --json."""
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    args = ["ingest", str(sim_files["haul.mcap"]), str(junk), "--home", str(tmp_path)]
    code, out, err = run(*args)
    assert code == 0 and out == ""
    lines = err.splitlines()
    stamp = r"^\[ {0,6}\d+\.\d s\] ingest: "
    assert re.match(stamp + r"reading 2 input\(s\) with site 'default' \(local executor\)$",
                    lines[0])
    assert re.match(stamp + r"haul\.mcap: \d{3,} rows, 1 segment\(s\)$", lines[1])
    assert re.match(stamp + r"junk\.mcap: rejected \(reason below\)$", lines[2])
    assert lines[3].startswith(f"rejected: {junk} (byte 0)")
    assert lines[4].startswith("wrote ") and len(lines) == 5
    code, out, err = run(*args, "--json")
    assert code == 0 and json.loads(out)["rows"] > 400
    assert err.splitlines() == [f"rejected: {junk} (byte 0): not an MCAP file (bad magic)"]

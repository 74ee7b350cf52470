"""Trust in data: hostile content is one file's rejection or warning, never the run's end;
truncation warns on stderr; duplicate inputs are ingested once."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from mcap.writer import Writer

from adt.pipeline import ingestion as ingest_mod
from adt.pipeline.can import read_can_file
from adt.pipeline.ingestion import FileTask, ingest, ingest_file
from adt.pipeline.mcap.reader import read_mcap
from adt.pipeline.site import load_site
from adt.vehicle.params import KinematicParams
from cli_runner import run

SITE = load_site()


def _with_payload(good: Path, out: Path, payload: bytes, index: int = 40) -> Path:
    """``good`` rewritten with the ``index``-th /articulation message's payload replaced."""
    from mcap.reader import make_reader

    with open(good, "rb") as fh:
        msgs = [(c.topic, m.log_time, bytes(m.data))
                for _, c, m in make_reader(fh).iter_messages(log_time_order=False)]
    k = [i for i, (t, _, _) in enumerate(msgs) if t == "/articulation"][index]
    msgs[k] = (msgs[k][0], msgs[k][1], payload)
    with open(out, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="adt-tests")
        sid = w.register_schema(name="any", encoding="jsonschema", data=b"{}")
        ids: dict[str, int] = {}
        for topic, ns, data in msgs:
            if topic not in ids:
                ids[topic] = w.register_channel(topic=topic, message_encoding="json",
                                                schema_id=sid)
            w.add_message(channel_id=ids[topic], log_time=ns, publish_time=ns, data=data)
        w.finish()
    return out


@pytest.mark.parametrize("payload, why", [
    (b'{"angle": 1' + b"0" * 400 + b"}", "more than 300 digits"),
    (b'{"angle": 1e400}', "out of float range"),
    (b"[" * 100_000 + b"]" * 100_000, "nested deeper than 64"),
    (b'{"a":' * 100_000 + b"1" + b"}" * 100_000, "nested deeper than 64"),
])
def test_hostile_json_is_one_malformed_message(
    mcap_builder: Any, tmp_path: Path, payload: bytes, why: str
) -> None:
    good = mcap_builder("good.mcap")
    bad = _with_payload(good, tmp_path / "bad.mcap", payload)
    full, part = read_mcap(good, SITE), read_mcap(bad, SITE)
    assert part.counts.malformed == 1
    assert any(why in w and "/articulation" in w for w in part.counts.warnings)
    assert len(part.signals["articulation"]) == len(full.signals["articulation"]) - 1


def test_hostile_json_in_ingest_keeps_the_good_files(
    sim_files: dict[str, Path], mcap_builder: Any, tmp_path: Path
) -> None:
    deep = _with_payload(mcap_builder("g.mcap"), tmp_path / "deep.mcap",
                         b"[" * 100_000 + b"]" * 100_000)
    code, out, err = run("ingest", str(deep), str(sim_files["haul.mcap"]), "--home",
                          str(tmp_path), "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert str(sim_files["haul.mcap"]) in doc["files"]
    assert f"{deep}: record" in err and "nested deeper than 64" in err


def test_truncated_blf_warns_on_stderr(
    sim_files: dict[str, Path], tmp_path: Path
) -> None:
    raw = sim_files["haul.blf"].read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(raw[: len(raw) // 2])
    warnings: list[str] = []
    frames = read_can_file(cut, warnings=warnings)
    assert len(frames) > 0 and len(warnings) == 1 and "truncated" in warnings[0]
    code, out, err = run("ingest", str(cut), "--home", str(tmp_path), "--json")
    assert code == 0, err
    assert f"warning: {cut}: " in err and "truncated" in err
    doc = json.loads(out)
    assert any(w.startswith(f"{cut}: ") and "truncated" in w for w in doc["warnings"])
    meta = json.loads((Path(doc["dataset"]) / "metadata.json").read_text())
    assert any("truncated" in w for w in meta["quality"]["warnings"])


def test_truncated_mcap_warns_on_stderr(
    sim_files: dict[str, Path], tmp_path: Path
) -> None:
    raw = sim_files["haul.mcap"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[: len(raw) * 3 // 4])
    code, _, err = run("ingest", str(cut), "--home", str(tmp_path), "--quiet")
    assert code == 0 and f"warning: {cut}: file truncated" in err


@pytest.mark.parametrize("suffix", [".asc", ".log", ".trc", ".csv"])
def test_text_log_cut_inside_a_line_warns(
    haul_recording: Any, tmp_path: Path, suffix: str
) -> None:
    from adt.simulator.can_writer import write_can_log

    path = tmp_path / f"drive{suffix}"
    write_can_log(path, haul_recording.streams, seed=1)
    raw = path.read_bytes()
    cut = tmp_path / f"cut{suffix}"
    cut.write_bytes(raw[: len(raw) // 2 + 7])
    warnings: list[str] = []
    frames, whole = read_can_file(cut, warnings=warnings), read_can_file(path)
    assert 0 < len(frames) < len(whole)
    assert len(warnings) == 1 and ("no line end" in warnings[0] or "TriggerBlock" in warnings[0])


def test_asc_without_end_triggerblock_warns(haul_recording: Any, tmp_path: Path) -> None:
    from adt.simulator.can_writer import write_can_log

    path = tmp_path / "drive.asc"
    write_can_log(path, haul_recording.streams, seed=1)
    lines = path.read_text().splitlines(keepends=True)
    cut = tmp_path / "cut.asc"
    cut.write_text("".join(lines[: len(lines) // 2]))
    warnings: list[str] = []
    read_can_file(cut, warnings=warnings)
    assert warnings == ["no 'End TriggerBlock' line: file truncated?"]
    clean: list[str] = []
    read_can_file(path, warnings=clean)
    assert clean == []


def test_same_file_twice_is_ingested_once(
    sim_files: dict[str, Path], tmp_path: Path
) -> None:
    src = sim_files["haul.mcap"]
    copy = tmp_path / "copy.mcap"
    copy.write_bytes(src.read_bytes())
    once = ingest([src], SITE, out=tmp_path / "once")
    twice = ingest([src, copy, src], SITE, out=tmp_path / "twice")
    assert twice.rows == once.rows and twice.files == [str(src)] and twice.id == once.id
    assert twice.warnings[:2] == [f"{copy}: same content (sha256) as {src}; ingested once",
                                  f"{src}: same content (sha256) as {src}; ingested once"]
    code, _, err = run("ingest", str(src), str(copy), "--home", str(tmp_path), "--quiet")
    assert code == 0 and f"warning: {copy}: same content (sha256) as {src}" in err


@pytest.mark.parametrize("exc", [RecursionError("maximum recursion depth exceeded"),
                                 MemoryError(), OverflowError("int too large")])
def test_any_reader_failure_is_that_files_rejection(
    sim_files: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    exc: BaseException,
) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(sim_files["test.mcap"].read_bytes() + b"x")
    real = ingest_mod.read_source

    def read_source(path: str, site: Any, dbc: Any) -> Any:
        if path == str(bad):
            raise exc
        return real(path, site, dbc)

    monkeypatch.setattr(ingest_mod, "read_source", read_source)
    one = ingest_file(FileTask(str(bad), SITE, None, KinematicParams()))
    assert one.rejection is not None and one.rejection.startswith(
        f"{bad}: cannot read ({type(exc).__name__}")
    res = ingest([bad, sim_files["haul.mcap"]], SITE, out=tmp_path / "ds")
    assert res.files == [str(sim_files["haul.mcap"])]
    assert [r.path for r in res.rejected] == [str(bad)]



def test_a_missing_dbc_blocks_only_can_logs(tmp_path: Path, sim_files: dict[str, Path]) -> None:
    from adt.errors import ConfigError
    from adt.pipeline.ingestion import ingest
    from adt.pipeline.site import load_site

    site = load_site("default")
    missing = tmp_path / "truck.dbc"
    res = ingest([sim_files["haul.mcap"]], site, dbc=missing, out=tmp_path / "ds")
    assert res.rows > 0
    with pytest.raises(ConfigError, match="DBC file not found"):
        ingest([sim_files["haul.blf"]], site, dbc=missing, out=tmp_path / "ds2")


def test_an_unknown_dbc_signal_names_the_dbc_and_close_matches() -> None:
    from adt.errors import ConfigError
    from adt.pipeline.can.dbc import load_dbc
    from adt.pipeline.can.decode import resolve_signal

    with pytest.raises(ConfigError, match=r"not in the DBC /x\.dbc; close matches: "
                                          r"ADT_ARTIC\.ArticulationAngle"):
        resolve_signal(load_dbc(), "ARTIC_STATUS.ArtAngle", "the DBC /x.dbc")


def test_a_site_dbc_missing_a_signal_is_named_in_the_error(
    tmp_path: Path, sim_files: dict[str, Path]
) -> None:
    import shutil

    from adt.errors import ConfigError
    from adt.pipeline.can import default_dbc_path
    from adt.pipeline.site import load_site_file

    dbc = tmp_path / "truck.dbc"
    shutil.copy(default_dbc_path(), dbc)
    site_file = tmp_path / "pit-3.toml"
    site_file.write_text(f'name = "pit-3"\nextends = "default"\ndbc = "{dbc}"\n'
                         '[signals.articulation]\n'
                         'can = { message = "ARTIC_STATUS", signal = "ArtAngle", unit = "deg" }\n')
    site = load_site_file(site_file)
    with pytest.raises(ConfigError, match=rf"not in the DBC {dbc}; close matches: ADT_ARTIC"):
        ingest([sim_files["haul.blf"]], site, dbc=site.dbc, out=tmp_path / "ds")

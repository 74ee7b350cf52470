"""The depot's day, through the real server: recordings of two sites pushed, ingested, each
site retrained and gated as its policy says; a drop folder gives the same; bad input is
refused with one reason and nothing half-stored."""

from __future__ import annotations

import http.client
import shutil
import socket
import time
from collections.abc import Callable
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from adt.errors import AdtError, InputFileError
from adt.pipeline import ingest, load_site
from adt.service.client import ServiceClient, identify, wait_for
from adt.service.watch import DropFolder
from service_home import READ_TOKEN, WRITE_TOKEN, Running

WAIT_S = 600.0


def _all_jobs_done(run: Running) -> list:
    """Wait until no job is queued or running (retrains are queued by ingests' ends)."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        jobs = run.client.jobs()
        if jobs and all(j.state in ("succeeded", "failed", "cancelled") for j in jobs):
            time.sleep(0.3)  # an ingest's end may queue a retrain: look once more
            again = run.client.jobs()
            if len(again) == len(jobs) and all(
                    j.state in ("succeeded", "failed", "cancelled") for j in again):
                return again
        time.sleep(0.2)
    raise AssertionError(f"jobs still open: {run.client.jobs()}")


def test_two_sites_pushed_ingested_and_gated_by_their_policies(
        start_service: Callable[..., Running], service_drives: dict[str, Path]) -> None:
    run = start_service()
    first = run.client.push(service_drives["quarry"], "quarry")
    mud = run.client.push(service_drives["mud"], "mud")
    assert first.created and mud.created and first.job and mud.job
    again = run.client.push(service_drives["quarry"], "quarry")  # held: not stored twice
    assert not again.created and again.recording.id == first.recording.id
    assert len(list((run.home / "service" / "recordings").glob("*/*"))) == 2

    jobs = _all_jobs_done(run)
    assert [(j.kind, j.state) for j in jobs if j.kind == "ingest"] == [("ingest", "succeeded")] * 2
    retrains = {j.site: j for j in jobs if j.kind == "retrain"}
    assert set(retrains) == {"quarry", "mud"}, jobs
    assert all(j.state == "succeeded" and j.inputs["trigger"] == "policy"
               for j in retrains.values()), retrains

    # the datasets are what adt ingest makes of the same files (ids from content)
    for site in ("quarry", "mud"):
        res = ingest([service_drives[site]], load_site(site, run.home / "sites"),
                     out=run.home / "check" / site)
        status = run.client.site(site)
        assert status.datasets == [res.id]
        assert (run.home / "datasets" / str(res.id)).is_dir()
        assert status.new_minutes == 0.0

    aliases = run.service.registry.aliases()
    quarry, mud_v = retrains["quarry"].outputs, retrains["mud"].outputs
    assert quarry["promoted"] and aliases["site-quarry"] == int(quarry["version"][1:])
    assert not mud_v["promoted"] and "site-mud" not in aliases  # promote = false
    assert "promote = false" in mud_v["reason"]
    assert "production" not in aliases  # the service never moves production
    assert len(run.service.registry.list()) == 2
    assert run.client.site("quarry").last_decision["version"] == quarry["version"]

    kinds = [e.kind for e in run.client.events()]
    for kind in ("recording.accepted", "dataset.created", "retrain.triggered",
                 "version.registered", "alias.moved", "retrain.decided"):
        assert kind in kinds, kinds
    assert kinds.count("alias.moved") == 1  # quarry's only
    assert any("dataset" in line for line in run.client.logs(first.job))

    # a manual retrain of quarry on the same data gives back the same version, not a new one
    manual = run.client.submit_retrain("quarry")
    (done,) = wait_for(run.client, [manual.id], WAIT_S)
    assert done.state == "succeeded" and done.outputs["version"] == quarry["version"]
    assert not done.outputs["promoted"] and len(run.service.registry.list()) == 2


def test_bad_input_is_refused_with_one_reason_and_nothing_half_stored(
        start_service: Callable[..., Running], service_drives: dict[str, Path],
        tmp_path: Path) -> None:
    run = start_service()
    store = run.home / "service" / "recordings"
    good = service_drives["quarry"]
    sha, _ = identify(good)

    def put(query: str, body: bytes, token: str, length: int | None = None) -> tuple[int, str]:
        parts = urlsplit(run.url)
        conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=30)
        conn.request("PUT", f"/v1/recordings?{query}", body=body, headers={
            "Authorization": f"Bearer {token}", "Content-Length": str(length or len(body))})
        ans = conn.getresponse()
        return ans.status, ans.read().decode()

    data = good.read_bytes()
    lying = "0" * 64
    status, text = put(f"site=quarry&name=a.mcap&sha256={lying}", data, WRITE_TOKEN)
    assert status == 422 and "not the announced" in text
    status, text = put(f"site=nowhere&name=a.mcap&sha256={sha}", data, WRITE_TOKEN)
    assert status == 400 and "unknown site 'nowhere'" in text
    status, text = put(f"site=quarry&name=a.mcap&sha256={sha}", data, READ_TOKEN)
    assert status == 403 and "may not write" in text

    # a cut connection: half the bytes, then the socket closes
    parts = urlsplit(run.url)
    with socket.create_connection((parts.hostname, parts.port)) as sock:
        sock.sendall((f"PUT /v1/recordings?site=quarry&name=cut.mcap&sha256={sha} HTTP/1.1\r\n"
                      f"Host: x\r\nAuthorization: Bearer {WRITE_TOKEN}\r\n"
                      f"Content-Length: {len(data)}\r\n\r\n").encode() + data[: len(data) // 2])
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any((store / ".incoming").glob("*")):
        time.sleep(0.05)
    assert not any((store / ".incoming").glob("*")), "the cut upload's temp file is left"
    assert not [p for p in store.glob("*") if not p.name.startswith(".")]  # nothing kept
    assert run.client.jobs() == []

    # a bag folder missing a split is refused before anything is sent, naming the file
    from adt.simulator.recording import simulate_drive
    from adt.tracks.files import load_track
    from ros2_bags import write_rosbag2

    rec = simulate_drive(load_track("haul-road", seed=3, length=300.0), 30.0, seed=3)
    bag = write_rosbag2(tmp_path / "bag_a", rec, splits=2)
    (bag / "bag_a_1.mcap").unlink()
    with pytest.raises(InputFileError, match=r"bag_a_1\.mcap"):
        run.client.push(bag, "quarry")

    # a recording that fails the quality checks: its ingest fails, with the reason
    bad = run.client.push(good, "badunits")
    (job,) = wait_for(run.client, [bad.job], WAIT_S)
    assert job.state == "failed" and "failed its quality checks" in str(job.error)
    assert "wheel" in str(job.error)
    assert run.client.site("badunits").rejected == 1
    assert run.client.jobs(kind="retrain") == []

    events = run.client.events()
    refused = [e.subject["reason"] for e in events if e.kind == "recording.refused"]
    assert any("not the announced" in r for r in refused)
    assert any("unknown site" in r for r in refused)
    assert any("may not write" in r for r in refused)
    assert any("cut.mcap: the upload was cut after" in r for r in refused)
    assert [e.subject["recording"] for e in events if e.kind == "recording.rejected"] == [
        bad.recording.id]
    assert any(e.kind == "job.failed" and e.subject["job"] == bad.job for e in events)


def test_a_drop_folder_gives_what_a_push_gives(
        start_service: Callable[..., Running], service_drives: dict[str, Path],
        tmp_path: Path) -> None:
    from adt.simulator.recording import simulate_drive
    from adt.tracks.files import load_track
    from ros2_bags import ros2_site_text, write_rosbag2

    run = start_service()
    (run.home / "sites" / "bags.toml").write_text(ros2_site_text())
    drop = tmp_path / "drop"
    (drop / "quarry").mkdir(parents=True)
    (drop / "bags").mkdir()
    watcher = DropFolder(drop, run.service, settle_s=0.0)
    shutil.copy(service_drives["quarry"], drop / "quarry" / "day1.mcap")
    assert watcher.scan() == []  # seen once: not yet known to be complete
    (taken,) = watcher.scan()
    assert taken.source == "drop" and taken.site == "quarry"
    assert watcher.scan() == []  # taken once

    # a bag folder is taken only once its metadata.yaml is there
    rec = simulate_drive(load_track("haul-road", seed=3, length=300.0), 30.0, seed=3)
    staging = write_rosbag2(tmp_path / "bag_b", rec, splits=2)
    bag = drop / "bags" / "bag_b"
    bag.mkdir()
    for f in staging.glob("*.mcap"):
        shutil.copy(f, bag / f.name)
    assert watcher.scan() == [] and watcher.scan() == []
    shutil.copy(staging / "metadata.yaml", bag / "metadata.yaml")
    watcher.scan()
    (bag_rec,) = watcher.scan()
    assert bag_rec.kind == "rosbag2" and bag_rec.sha256 == identify(staging)[0]
    assert (drop / "bags" / "bag_b" / "metadata.yaml").is_file()  # the original is left

    jobs = wait_for(run.client, [j.id for j in run.client.jobs(kind="ingest")], WAIT_S)
    assert [j.state for j in jobs] == ["succeeded", "succeeded"], jobs
    expected = ingest([staging], load_site("bags", run.home / "sites"),
                      out=tmp_path / "check").id
    assert run.client.site("bags").datasets == [expected]
    # pushing what the drop folder took is recognised, a bag folder as one recording
    assert not run.client.push(service_drives["quarry"], "quarry").created
    pushed = run.client.push(staging, "bags")
    assert not pushed.created and pushed.recording.id == bag_rec.id
    other = run.client.push(write_rosbag2(tmp_path / "bag_c", rec, splits=1), "bags")
    assert other.created and other.recording.kind == "rosbag2" and other.job
    (done,) = wait_for(run.client, [other.job], WAIT_S)
    assert done.state == "succeeded", done


@pytest.mark.usefixtures("ray_session")
@pytest.mark.xdist_group("ray")
def test_jobs_run_on_ray_with_the_same_results(
        start_service: Callable[..., Running], service_drives: dict[str, Path]) -> None:
    from adt.workflows.executor import RayExecutor

    with RayExecutor(2) as ray_pool:
        run = start_service(ray_pool)
        run.client.push(service_drives["quarry"], "quarry")
        jobs = _all_jobs_done(run)
        assert [(j.kind, j.state) for j in jobs] == [("ingest", "succeeded"),
                                                     ("retrain", "succeeded")], jobs
        expected = ingest([service_drives["quarry"]], load_site("quarry", run.home / "sites"),
                          out=run.home / "check").id
        assert run.client.site("quarry").datasets == [expected]
        assert run.service.registry.aliases()["site-quarry"] == 1


def test_a_service_error_names_the_server(service_drives: dict[str, Path]) -> None:
    client = ServiceClient("http://127.0.0.1:9", "x")  # nothing listens on the discard port
    with pytest.raises(AdtError, match="cannot reach"):
        client.jobs()

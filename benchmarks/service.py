"""Benchmark of the training service against the same work done by the CLI in sequence.

    python benchmarks/service.py                      # 20 x 10 min, 2 sites, 10 kills, 1 GB
    python benchmarks/service.py --quick              # 4 x 2 min, 3 kills, 100 MB

One run prints, each as a row:
1. the depot's day: ``--recordings`` drives of ``--minutes`` (half on a default-ground site,
   half on soft ground), pushed by 4 clients at once to ``adt serve --service --workers 2``;
   each site's policy (``min_new_minutes`` just under its whole driving) triggers one
   retrain, gated, its alias moved as the gate says. Wall time from the first push to the
   last job's end, beside the CLI sequence (``adt ingest`` per file, then ``adt retrain``
   per site) on the same files: the ratio service / CLI (target <= 1.2);
2. the same day with the service killed with SIGKILL (its process group) at ``--kills``
   random moments, each followed by a restart; the clients push again what was refused by
   the dead server. The final datasets, versions (by site, datasets and artifact sha256) and
   aliases against the uninterrupted run's; every job's end; leftovers (temporary files);
3. one upload of ``--upload-mb`` on loopback: throughput [MB/s] (target >= 200) end to end and
   after the client's own sha256 pass (it hashes before it sends), and the
   server's peak memory growth (VmHWM, target < 100 MB);
4. bad input: a lying sha256, a cut upload, an unknown site, a bag folder missing a split,
   a push with a read token, a recording that fails its quality checks: each one's answer.
Recordings are simulated once into ``--cache``; ``--parts`` picks rows. Ends with the report
as JSON.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import socket
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from served import Served, free_port  # benchmarks/served.py: adt serve --service, started

_ADT = str(Path(sys.executable).with_name("adt"))
SITES = {"quarry": "default", "mud": "soft-ground"}


def _hwm_mib(pid: int) -> float:
    """Peak RSS (VmHWM) of a process [MiB]."""
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


def _rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


def simulate(folder: Path, n: int, minutes: float) -> dict[str, list[Path]]:
    """``n`` drives of ``minutes``, half per site (seeds 20, 21, ...), cached."""
    folder.mkdir(parents=True, exist_ok=True)
    out: dict[str, list[Path]] = {s: [] for s in SITES}
    todo = []
    for k in range(n):
        site = list(SITES)[k % 2]
        path = folder / f"{site}-{minutes:g}min-seed{20 + k}.mcap"
        out[site].append(path)
        if not path.exists():
            todo.append([_ADT, "simulate", "--track", "haul-road", "--duration",
                         str(minutes * 60), "--seed", str(20 + k), "--site", SITES[site],
                         "--out", str(path), "--quiet"])
    with ThreadPoolExecutor(2) as pool:
        list(pool.map(lambda cmd: subprocess.run(cmd, check=True), todo))
    return out


def make_home(root: Path, per_site: int, minutes: float) -> Path:
    """A workspace with the two sites and their policies."""
    home = root / "home"
    (home / "sites").mkdir(parents=True)
    threshold = minutes * (per_site - 0.5)  # all of a site's drives, not one fewer
    for site, base in SITES.items():
        (home / "sites" / f"{site}.toml").write_text(
            f'extends = "{base}"\nname = "{site}"\n[retraining]\n'
            f"min_new_minutes = {threshold}\n")
    return home


def push_all(url: str, token: str, drives: dict[str, list[Path]], clients: int = 4) -> None:
    """Every drive pushed by ``clients`` threads at once; a refused push (the server was
    killed) is tried again until it is taken."""
    from adt.service.client import ServiceClient

    items = [(site, p) for site, paths in drives.items() for p in paths]

    def push(item: tuple[str, Path]) -> None:
        client = ServiceClient(url, token, timeout_s=120)
        while True:
            try:
                client.push(item[1], item[0])
                return
            except Exception:  # the server is down or restarting: again
                time.sleep(0.5)

    with ThreadPoolExecutor(clients) as pool:
        list(pool.map(push, items))


def wait_done(url: str, token: str, retrains: int, timeout_s: float = 7200.0,
              on_poll: Any = None) -> list[Any]:
    """The jobs once every one has ended and ``retrains`` retrains have succeeded."""
    from adt.service.client import ServiceClient

    client = ServiceClient(url, token, timeout_s=30)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if on_poll is not None:
            on_poll()
        try:
            jobs = client.jobs(limit=10_000)
        except Exception:
            time.sleep(0.5)
            continue
        ended = all(j.state in ("succeeded", "failed", "cancelled") for j in jobs)
        if ended and sum(j.kind == "retrain" and j.state == "succeeded"
                         for j in jobs) >= retrains:
            return jobs
        time.sleep(0.5)
    raise SystemExit("the service's jobs did not end in time")


def outcome(home: Path) -> dict[str, Any]:
    """Datasets, versions by content, aliases by content."""
    from adt.registry import LocalRegistry

    reg = LocalRegistry(home / "registry")
    by = {v.number: v for v in reg.list()}

    def key(v: Any) -> list[Any]:
        return [v.metadata.site, sorted(v.metadata.dataset_ids), sorted(v.files.items())]

    return {"datasets": sorted(p.name for p in (home / "datasets").iterdir()
                               if not p.name.startswith(".")),
            "versions": sorted(key(v) for v in by.values()),
            "aliases": {a: key(by[n]) for a, n in sorted(reg.aliases().items())}}


def leftovers(home: Path) -> list[str]:
    return [str(p) for p in [*(home / "service" / "recordings" / ".incoming").glob("*"),
                             *(home / "datasets").glob(".*"),
                             *(home / "registry").rglob(".tmp-*")]]


def service_day(root: Path, drives: dict[str, list[Path]], minutes: float, kills: int,
                rng: random.Random, expected_s: float | None) -> dict[str, Any]:
    from adt.registry.tokens import add_token

    home = make_home(root, len(drives["quarry"]), minutes)
    tokens = root / "tokens.json"
    token = add_token(tokens, "depot", "write")
    served = Served(home, tokens, free_port(), timeout_s=60)
    moments = sorted(rng.uniform(0.02, 0.95) * (expected_s or 0) for _ in range(kills))
    killed: list[float] = []
    t0 = time.perf_counter()

    def maybe_kill() -> None:
        if moments and time.perf_counter() - t0 >= moments[0]:
            moments.pop(0)
            killed.append(round(time.perf_counter() - t0, 2))
            served.restart()

    pusher = threading.Thread(target=push_all, args=(served.url, token, drives))
    pusher.start()
    while pusher.is_alive():
        maybe_kill()
        time.sleep(0.1)
    pusher.join()
    jobs = wait_done(served.url, token, retrains=2, on_poll=maybe_kill)
    wall = time.perf_counter() - t0
    served.stop()
    return {"wall_s": round(wall, 2), "killed_at_s": killed, "outcome": outcome(home),
            "jobs": {s: sum(j.state == s for j in jobs) for s in
                     ("succeeded", "failed", "cancelled")},
            "retried_jobs": sum(j.attempts > 1 for j in jobs),
            "failed": [f"{j.id} {j.kind}: {j.error}" for j in jobs if j.state != "succeeded"],
            "leftovers": leftovers(home), "home": str(home)}


def cli_day(root: Path, drives: dict[str, list[Path]], minutes: float) -> dict[str, Any]:
    home = make_home(root, len(drives["quarry"]), minutes)
    env = {**os.environ, "ADT_HOME": str(home)}
    env.pop("ADT_REGISTRY", None)
    t0 = time.perf_counter()
    ids: dict[str, list[str]] = {s: [] for s in drives}
    for site, paths in drives.items():
        for p in paths:
            out = subprocess.run([_ADT, "ingest", str(p), "--site", site, "--json"],
                                 env=env, capture_output=True, text=True, check=True)
            ids[site].append(json.loads(out.stdout)["id"])
    for site in drives:  # in id order, as the service gives a site's datasets (not arrival)
        subprocess.run([_ADT, "retrain", "--site", site, "--data", *sorted(ids[site]),
                        "--quiet"],
                       env=env, check=True, capture_output=True)
    return {"wall_s": round(time.perf_counter() - t0, 2), "outcome": outcome(home)}


def upload(root: Path, megabytes: int) -> dict[str, Any]:
    """One upload of ``megabytes`` (not a recording: its ingest is refused, which is not
    timed) and the server's memory."""
    from adt.registry.tokens import add_token
    from adt.service.client import ServiceClient, identify

    home = make_home(root, 1, 1.0)
    tokens = root / "tokens.json"
    token = add_token(tokens, "depot", "write")
    big = root / "big.bin"
    block = os.urandom(1 << 20)
    h = hashlib.sha256()
    with open(big, "wb") as fh:
        for _ in range(megabytes):
            fh.write(block)
            h.update(block)
    served = Served(home, tokens, free_port(), timeout_s=60)
    time.sleep(1.0)
    before = _rss_mib(served.proc.pid)
    t0 = time.perf_counter()
    identify(big)  # the client's own sha256 pass, which push makes again before sending
    hashed = time.perf_counter() - t0
    t0 = time.perf_counter()
    ServiceClient(served.url, token, timeout_s=600).push(big, "quarry")
    took = time.perf_counter() - t0
    peak = _hwm_mib(served.proc.pid)
    served.stop()
    big.unlink()
    size_mb = megabytes * (1 << 20) / 1e6
    return {"megabytes": round(size_mb, 1), "seconds": round(took, 2),
            "mb_per_s": round(size_mb / took, 1), "client_sha256_s": round(hashed, 2),
            "sent_mb_per_s": round(size_mb / max(took - hashed, 1e-9), 1),
            "rss_before_mib": round(before, 1), "peak_growth_mib": round(peak - before, 1)}


def bad_input(root: Path, drive: Path) -> dict[str, str]:
    """Each bad push's answer (status and reason) or job error."""
    import http.client

    from adt.registry.tokens import add_token
    from adt.service.client import ServiceClient, identify, wait_for

    home = make_home(root, 1, 100.0)
    (home / "sites" / "badunits.toml").write_text(
        'extends = "default"\nname = "badunits"\n[signals.wheel_speed]\nmcap = { topic = '
        '"/wheel_speed", field = "speed", unit = "km/h" }\n')
    tokens = root / "tokens.json"
    write = add_token(tokens, "depot", "write")
    read = add_token(tokens, "truck", "read")
    served = Served(home, tokens, free_port(), timeout_s=60)
    data = drive.read_bytes()
    sha, _ = identify(drive)
    out: dict[str, str] = {}

    def put(label: str, query: str, token: str) -> None:
        conn = http.client.HTTPConnection("127.0.0.1", served.port, timeout=60)
        conn.request("PUT", f"/v1/recordings?{query}", body=data,
                     headers={"Authorization": f"Bearer {token}"})
        ans = conn.getresponse()
        out[label] = f"{ans.status} {json.loads(ans.read()).get('error')}"

    put("lying sha256", f"site=quarry&name=a.mcap&sha256={'0' * 64}", write)
    put("unknown site", f"site=nowhere&name=a.mcap&sha256={sha}", write)
    put("read token", f"site=quarry&name=a.mcap&sha256={sha}", read)
    with socket.create_connection(("127.0.0.1", served.port)) as sock:
        sock.sendall((f"PUT /v1/recordings?site=quarry&name=cut.mcap&sha256={sha} HTTP/1.1\r\n"
                      f"Host: x\r\nAuthorization: Bearer {write}\r\nContent-Length: "
                      f"{len(data)}\r\n\r\n").encode() + data[: len(data) // 2])
    time.sleep(1.0)
    client = ServiceClient(served.url, write)
    cut = [e for e in client.events() if "cut" in str(e.subject.get("reason", ""))]
    out["cut upload"] = cut[0].subject["reason"] if cut else "no event"
    bag = root / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: mcap\n"
        "  relative_file_paths: [bag_0.mcap]\n  topics_with_message_count: []\n")
    try:
        client.push(bag, "quarry")
        out["bag missing a split"] = "accepted"
    except Exception as exc:
        out["bag missing a split"] = f"refused before sending: {exc}"
    job = client.push(drive, "badunits").job
    (done,) = wait_for(client, [int(job or 0)], 600)
    out["fails its quality checks"] = f"job {done.id} {done.state}: {done.error}"
    kept = [p for p in (home / "service" / "recordings").glob("*") if p.name != ".incoming"]
    out["kept afterwards"] = (f"{len(kept)} recording(s) (the quality one), "
                              f"{len(client.jobs())} job(s)")
    served.stop()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recordings", type=int, default=20)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--kills", type=int, default=10)
    ap.add_argument("--upload-mb", type=int, default=1024)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="4 x 2 min, 3 kills, 100 MB")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/adt-bench-service"))
    ap.add_argument("--out", type=Path, default=Path("/tmp/adt-bench-service-run"))
    ap.add_argument("--parts", default="day,kills,upload,bad",
                    help="which rows, comma-separated (kills needs day)")
    a = ap.parse_args()
    if a.quick:
        a.recordings, a.minutes, a.kills, a.upload_mb = 4, 2.0, 3, 100
    parts = set(a.parts.split(","))
    import shutil

    shutil.rmtree(a.out, ignore_errors=True)
    a.out.mkdir(parents=True)
    rng = random.Random(a.seed)
    report: dict[str, Any] = {"load_avg": os.getloadavg()}
    if "day" in parts or "bad" in parts:
        drives = simulate(a.cache, a.recordings, a.minutes)
    if "day" in parts:
        cli = cli_day(a.out / "cli", drives, a.minutes)
        served = service_day(a.out / "service", drives, a.minutes, 0, rng, None)
        ratio = served["wall_s"] / cli["wall_s"]
        matches = served["outcome"] == cli["outcome"]
        print(f"depot's day: {a.recordings} x {a.minutes:g} min, 2 sites: service "
              f"{served['wall_s']:.1f} s, CLI in sequence {cli['wall_s']:.1f} s: ratio "
              f"{ratio:.2f} (target <= 1.2); same datasets and versions as the CLI: "
              f"{matches}", flush=True)
        report.update({"cli": cli, "service": served, "ratio": round(ratio, 3),
                       "service_matches_cli": matches})
    if "kills" in parts and "day" in parts:
        killed = service_day(a.out / "killed", drives, a.minutes, a.kills, rng,
                             served["wall_s"])
        same = killed["outcome"] == served["outcome"]
        print(f"killed {len(killed['killed_at_s'])} times (at {killed['killed_at_s']} s): "
              f"final state identical to the uninterrupted run: {same}; jobs "
              f"{killed['jobs']}, {killed['retried_jobs']} run again; leftovers: "
              f"{len(killed['leftovers'])}", flush=True)
        report.update({"killed": killed, "killed_identical": same})
    if "upload" in parts:
        up = upload(a.out / "upload", a.upload_mb)
        print(f"upload of {up['megabytes']} MB: {up['mb_per_s']} MB/s end to end, "
              f"{up['sent_mb_per_s']} MB/s after the client's own sha256 pass "
              f"({up['client_sha256_s']} s) (target >= 200); server peak memory growth "
              f"{up['peak_growth_mib']} MiB (target < 100)", flush=True)
        report["upload"] = up
    if "bad" in parts:
        bad = bad_input(a.out / "bad", drives["quarry"][0])
        for label, answer in bad.items():
            print(f"bad input, {label}: {answer}", flush=True)
        report["bad_input"] = bad
    print(json.dumps(report, indent=1, default=str))


if __name__ == "__main__":
    main()

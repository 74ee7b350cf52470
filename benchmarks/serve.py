"""A fleet's day against the served registry, ours and the peer (MLflow's tracking server with
``--serve-artifacts``) over the same model, in one run on loopback; then writers and a crash.

The model is the default 2000-point one as ``adt train`` stores it (default GpSettings on
4000 synthetic rows: its compact variance factor), v1 in production; v2 (another seed) is
registered before the day and promoted in the middle of it.

1. The morning: T trucks start within M seconds (evenly spread), each with an empty cache,
   resolve ``production`` (one request, timed), then pull and verify it into its cache
   (ours: ``adt.sideslip.fetch.fetch_kernel``, the truck's own code, timed whole; the peer:
   the alias, each file from the artifact proxy, sha256 against the version's tags).
   Targets: p99 resolve < 100 ms, p99 pull-and-verify < 2 s, zero errors.
2. The day: the T trucks, caches warm, check every P seconds for D seconds (ours: the
   truck's fetch, a conditional request answered 304 while nothing changed; the peer: the
   alias, 200, compared with the cached version). Target: p99 < 50 ms, zero errors, over
   the polls that found the version unchanged (the one poll per truck that pulls the
   promoted version is timed apart: the promotion's ``p99_pull_ms``). Beside them the
   server's CPU time over the day per poll (its process and their descendants, so MLflow's
   workers count) and the machine's 1-minute load average at the day's start and end: on a
   shared machine the latencies measure the machine as much as the server.
3. Mid-day (at D/2) ``production`` moves to v2: every truck has v2, verified, within 2 poll
   periods (the lag from the move to each truck's first verified v2); bytes that failed
   their sha256 are counted (target: none loaded).
4. writers: 8 processes register through HTTP at once: versions contiguous, no duplicates.
5. crash: ``adt serve`` killed with SIGKILL inside an upload's commit, restarted; the
   client's retry registers the next number; no half version.

    python benchmarks/serve.py [--trucks 100] [--morning 60] [--day 60] [--poll 1]
                               [--mlflow /path/to/venv/bin/mlflow | --skip-peer]

The peer needs the full ``mlflow`` package (its server: flask and more), not only
``mlflow-skinny``: ``--mlflow`` names its ``mlflow`` executable (default: the one on PATH;
a separate virtual environment will do). The client side here speaks MLflow's REST API.
"""

from __future__ import annotations

import argparse
import hashlib
import http.client
import json
import multiprocessing
import os
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any
from urllib.parse import quote

from adt.atomic import write_atomic
from adt.registry import PAUSE_ENV, HttpRegistry, LocalRegistry, ModelMetadata
from adt.registry.tokens import add_token
from adt.sideslip.fetch import fetch_kernel
from adt.sideslip.kernel_format import JSON_NAME, NPZ_NAME

NAMES = (NPZ_NAME, JSON_NAME)
MODEL = "adt-sideslip"


def default_model(seed: int) -> dict[str, bytes]:
    """kernel.npz and kernel.json of the default 2000-point model as ``adt train`` stores
    it (default GpSettings on 4000 synthetic rows of ``seed``)."""
    from adt.gp_training import GpSettings, train_model
    from adt.gp_training.synthetic import synthetic_dataset

    return train_model(synthetic_dataset(4000, seed=seed), GpSettings()).kernel.to_bytes()


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def wait_http(port: int, path: str, proc: subprocess.Popen[bytes], timeout_s: float = 120.0
              ) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=2)
            conn.request("GET", path)
            conn.getresponse().read()
            conn.close()
            return
        except OSError:
            if proc.poll() is not None:
                raise RuntimeError("server exited") from None
            time.sleep(0.1)
    raise RuntimeError("server did not start")


def start_ours(root: Path, tokens: Path, port: int, **env: str) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "adt.cli.main", "serve", "--registry", str(root), "--tokens",
         str(tokens), "--port", str(port), "--quiet"], env={**os.environ, **env})
    wait_http(port, "/v1/health", proc)
    return proc


def stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        proc.wait(20)


def _get(port: int, path: str, headers: dict[str, str]) -> tuple[int, bytes]:
    """One GET on a fresh connection (as the truck's fetch does per request)."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    try:
        conn.request("GET", path, headers=headers)
        response = conn.getresponse()
        return response.status, response.read()
    finally:
        conn.close()


# -- the trucks --------------------------------------------------------------------------


class OursTruck:
    """A truck of ours: the real fetch into its own cache (every object sha256-checked)."""

    def __init__(self, port: int, token: str, cache: Path) -> None:
        self.port, self.token, self.cache = port, token, cache
        self.url = f"http://127.0.0.1:{port}"

    def resolve(self) -> None:
        status, _ = _get(self.port, "/v1/models/production",
                         {"Authorization": f"Bearer {self.token}"})
        if status != 200:
            raise RuntimeError(f"resolve: HTTP {status}")

    def fetch(self) -> int:
        got = fetch_kernel(self.url, "production", NAMES, cache=self.cache, token=self.token,
                           timeout_s=10.0)
        for name in NAMES:  # what the runtime would load: verified again, counted if not
            if hashlib.sha256(got.data[name]).hexdigest() != got.files[name]:
                raise ValueError(f"unverified bytes of {name}")
        return got.number


class PeerTruck:
    """A truck of the peer: the alias from MLflow's registry, the files from its artifact
    proxy, each sha256-checked against the version's tags before it is kept."""

    def __init__(self, port: int, cache: Path) -> None:
        self.port, self.cache = port, cache
        self.version: int | None = None
        cache.mkdir(parents=True, exist_ok=True)

    def _alias(self) -> dict[str, Any]:
        status, body = _get(self.port, "/api/2.0/mlflow/registered-models/alias?name="
                            f"{MODEL}&alias=production", {})
        if status != 200:
            raise RuntimeError(f"resolve: HTTP {status}")
        mv: dict[str, Any] = json.loads(body)["model_version"]
        return mv

    def resolve(self) -> None:
        self._alias()

    def fetch(self) -> int:
        mv = self._alias()
        number = int(mv["version"])
        if number == self.version:
            return number
        tags = {t["key"]: t["value"] for t in mv.get("tags", [])}
        base = mv["source"].removeprefix("mlflow-artifacts:").strip("/")
        for name in NAMES:
            digest = tags[f"sha256.{name}"]
            target = self.cache / digest
            if target.is_file():
                continue
            status, data = _get(self.port, "/api/2.0/mlflow-artifacts/artifacts/"
                                f"{quote(base)}/{name}", {})
            if status != 200:
                raise RuntimeError(f"download {name}: HTTP {status}")
            if hashlib.sha256(data).hexdigest() != digest:
                raise ValueError(f"unverified bytes of {name}")
            write_atomic(target, data)
        self.version = number
        return number


def _truck_thread(make: Any, index: int, spec: dict[str, Any], out: dict[str, Any]) -> None:
    truck = make(index)
    rec: dict[str, Any] = {"resolve": [], "pull": [], "poll": [], "switch": [], "errors": [],
                           "unverified": 0, "got_new_at": None}
    held: int | None = None  # the version this truck holds, verified
    out[index] = rec
    while time.time() < spec["morning_at"] + spec["offsets"][index]:
        time.sleep(0.005)
    try:  # the morning: an empty cache
        t0 = time.perf_counter()
        truck.resolve()
        t1 = time.perf_counter()
        held = truck.fetch()
        rec["resolve"].append(t1 - t0)
        rec["pull"].append(time.perf_counter() - t1)
    except ValueError:
        rec["unverified"] += 1
    except Exception as exc:
        rec["errors"].append(f"morning: {type(exc).__name__}: {exc}")
    while time.time() < spec["day_at"]:
        time.sleep(0.005)
    next_at = spec["day_at"] + spec["offsets"][index] * spec["poll_s"] / spec["morning_s"]
    while next_at < spec["day_at"] + spec["day_s"]:  # the day: every poll_s
        while time.time() < next_at:
            time.sleep(0.002)
        try:
            t0 = time.perf_counter()
            number = truck.fetch()
            # a poll that found the version unchanged (ours: answered 304), or the one that
            # pulled the promoted version: kept apart, the day's target is about the former
            rec["poll" if number == held else "switch"].append(time.perf_counter() - t0)
            held = number
            if number == spec["new_version"] and rec["got_new_at"] is None:
                rec["got_new_at"] = time.time()
        except ValueError:
            rec["unverified"] += 1
        except Exception as exc:
            rec["errors"].append(f"day: {type(exc).__name__}: {exc}")
        next_at += spec["poll_s"]


def _truck_process(kind: str, port: int, token: str | None, cache_root: str,
                   indices: list[int], spec: dict[str, Any], queue: Any) -> None:
    def make(i: int) -> Any:
        cache = Path(cache_root) / f"truck-{i}"
        return OursTruck(port, token or "", cache) if kind == "ours" else PeerTruck(port, cache)

    out: dict[int, Any] = {}
    threads = [threading.Thread(target=_truck_thread, args=(make, i, spec, out))
               for i in indices]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    queue.put(out)


def tree_cpu_s(pid: int) -> float:
    """CPU time [s] of process ``pid`` and all its descendants (Linux /proc; 0 elsewhere)."""
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    parents: dict[int, int] = {}
    times: dict[int, float] = {}
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # gone meanwhile
        parents[int(entry.name)] = int(fields[1])
        times[int(entry.name)] = sum(int(f) for f in fields[11:15]) / tick
    tree, grown = {pid}, True
    while grown:
        more = {c for c, p in parents.items() if p in tree} - tree
        tree |= more
        grown = bool(more)
    return sum(times.get(p, 0.0) for p in tree)


def _p(values: list[float], q: float) -> float:
    s = sorted(values)
    return 1e3 * s[min(len(s) - 1, int(q * (len(s) - 1) + 0.5))] if s else float("nan")


def fleet(kind: str, port: int, token: str | None, trucks: int, morning_s: float,
          day_s: float, poll_s: float, promote: Any, new_version: int, server_pid: int,
          processes: int = 4) -> dict[str, Any]:
    """The morning, the day and the promotion for ``trucks`` trucks of ``kind``; the
    server's CPU time over the day (``server_pid`` and its descendants)."""
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    now = time.time()
    spec = {"morning_at": now + 5.0, "morning_s": morning_s, "poll_s": poll_s,
            "offsets": [morning_s * i / trucks for i in range(trucks)],
            "day_s": day_s, "new_version": new_version}
    spec["day_at"] = spec["morning_at"] + morning_s + 5.0
    cache_root = tempfile.mkdtemp(prefix=f"adt-fleet-{kind}-")
    groups = [list(range(trucks))[i::processes] for i in range(processes)]
    procs = [ctx.Process(target=_truck_process, args=(kind, port, token, cache_root, g,
                                                      spec, queue)) for g in groups if g]
    for p in procs:
        p.start()
    while time.time() < spec["day_at"]:
        time.sleep(0.01)
    cpu_at_dawn = tree_cpu_s(server_pid)
    load = [os.getloadavg()[0]]  # how busy the machine was (its other work included)
    while time.time() < spec["day_at"] + day_s / 2:
        time.sleep(0.01)
    promoted_at = time.time()
    promote()
    while time.time() < spec["day_at"] + day_s:
        time.sleep(0.01)
    day_cpu_s = tree_cpu_s(server_pid) - cpu_at_dawn
    load.append(os.getloadavg()[0])
    results: dict[int, Any] = {}
    for _ in procs:
        results.update(queue.get(timeout=morning_s + day_s + 300))
    for p in procs:
        p.join(30)
    shutil.rmtree(cache_root, ignore_errors=True)
    recs = list(results.values())
    resolve = [x for r in recs for x in r["resolve"]]
    pull = [x for r in recs for x in r["pull"]]
    poll = [x for r in recs for x in r["poll"]]
    switch = [x for r in recs for x in r["switch"]]
    errors = [e for r in recs for e in r["errors"]]
    lags = [r["got_new_at"] - promoted_at for r in recs if r["got_new_at"] is not None]
    return {
        "morning": {"trucks": len(pull), "p50_resolve_ms": round(_p(resolve, 0.5), 1),
                    "p99_resolve_ms": round(_p(resolve, 0.99), 1),
                    "p50_pull_verify_ms": round(_p(pull, 0.5), 1),
                    "p99_pull_verify_ms": round(_p(pull, 0.99), 1),
                    "errors": sum(e.startswith("morning") for e in errors)},
        "day": {"polls": len(poll), "p50_ms": round(_p(poll, 0.5), 1),
                "p99_ms": round(_p(poll, 0.99), 1), "max_ms": round(_p(poll, 1.0), 1),
                "errors": sum(e.startswith("day") for e in errors),
                "server_cpu_ms_per_poll": round(1e3 * day_cpu_s / max(1, len(poll) + len(switch)),
                                                2),
                "load_avg_1min": [round(x, 1) for x in load], "cpus": os.cpu_count()},
        "promotion": {"trucks_with_new": len(lags), "of": len(recs),
                      "max_lag_s": round(max(lags), 2) if lags else None,
                      "within_2_polls": len(lags) == len(recs) and max(lags) <= 2 * poll_s,
                      "p99_pull_ms": round(_p(switch, 0.99), 1),
                      # bytes a truck's fetch handed on that did not match their sha256
                      # (ours: checked again after fetch_kernel; the peer: before keeping)
                      "sha256_failures_caught": sum(r["unverified"] for r in recs)},
        "first_errors": errors[:3],
    }


# -- the peer: MLflow's tracking server with --serve-artifacts ---------------------------


def start_mlflow(executable: str, folder: Path, port: int) -> subprocess.Popen[bytes]:
    folder.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen(
        [executable, "server", "--backend-store-uri", f"sqlite:///{folder / 'mlflow.db'}",
         "--serve-artifacts", "--artifacts-destination", str(folder / "artifacts"),
         "--host", "127.0.0.1", "--port", str(port)],
        cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_http(port, "/health", proc)
    return proc


def _mlflow(port: int, method: str, path: str, body: dict[str, Any] | bytes
            ) -> dict[str, Any]:
    """One call of MLflow's REST API (JSON, or raw bytes for an artifact upload)."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    try:
        data = body if isinstance(body, bytes) else json.dumps(body).encode()
        kind = "application/octet-stream" if isinstance(body, bytes) else "application/json"
        conn.request(method, path, body=data, headers={"Content-Type": kind})
        response = conn.getresponse()
        raw = response.read()
        if response.status != 200:
            raise RuntimeError(f"mlflow {method} {path}: HTTP {response.status}: {raw[:200]!r}")
        answer: dict[str, Any] = json.loads(raw) if raw.strip() else {}
        return answer
    finally:
        conn.close()


def mlflow_register(port: int, files: dict[str, bytes]) -> int:
    """Log ``files`` as a run's artifacts through the server's proxy and register them as
    the next version of MODEL, each file's sha256 a tag (MLflow's REST API, as its client
    does it); its number."""
    api = "/api/2.0/mlflow"
    now_ms = int(time.time() * 1e3)
    run = _mlflow(port, "POST", f"{api}/runs/create",
                  {"experiment_id": "0", "start_time": now_ms})["run"]["info"]
    base = run["artifact_uri"].removeprefix("mlflow-artifacts:").strip("/")
    for name, data in files.items():
        _mlflow(port, "PUT", f"/api/2.0/mlflow-artifacts/artifacts/{quote(base)}/kernel/{name}",
                data)
    _mlflow(port, "POST", f"{api}/runs/update",
            {"run_id": run["run_id"], "status": "FINISHED", "end_time": now_ms})
    try:
        _mlflow(port, "POST", f"{api}/registered-models/create", {"name": MODEL})
    except RuntimeError as exc:
        if "RESOURCE_ALREADY_EXISTS" not in str(exc):
            raise
    mv = _mlflow(port, "POST", f"{api}/model-versions/create", {
        "name": MODEL, "source": f"{run['artifact_uri']}/kernel", "run_id": run["run_id"],
        "tags": [{"key": f"sha256.{n}", "value": hashlib.sha256(d).hexdigest()}
                 for n, d in files.items()]})["model_version"]
    return int(mv["version"])


def mlflow_alias(port: int, version: int) -> None:
    _mlflow(port, "POST", "/api/2.0/mlflow/registered-models/alias",
            {"name": MODEL, "alias": "production", "version": str(version)})


# -- the three targets ------------------------------------------------------------------


def _register_one(url: str, token: str, index: int, start: Any) -> None:
    start.wait(30)
    HttpRegistry(url, token=token).register(
        {"weights.bin": f"writer {index}".encode()},  # not kernel data: any bytes
        ModelMetadata(method="exact", labels="truth", git_commit=None, extra={"w": index}))


def writers(url: str, token: str, local: LocalRegistry) -> dict[str, Any]:
    before = [v.number for v in local.list()]
    ctx = multiprocessing.get_context("spawn")
    start = ctx.Event()
    procs = [ctx.Process(target=_register_one, args=(url, token, i, start)) for i in range(8)]
    for p in procs:
        p.start()
    time.sleep(2.0)  # let the children import adt
    t0 = time.perf_counter()
    start.set()
    for p in procs:
        p.join(60)
    wall = time.perf_counter() - t0
    numbers = [v.number for v in local.list()][len(before):]
    first = (before[-1] if before else 0) + 1
    workers = sorted(v.metadata.extra.get("w", -1) for v in local.list()[len(before):])
    return {"exit_codes": [p.exitcode for p in procs], "new_versions": numbers,
            "contiguous": numbers == list(range(first, first + 8)),
            "distinct_writers": workers == list(range(8)), "wall_s": round(wall, 2)}


def crash(root: Path, tokens: Path, token: str, port: int, local: LocalRegistry
          ) -> dict[str, Any]:
    before = [v.number for v in local.list()]
    proc = start_ours(root, tokens, port, **{PAUSE_ENV: "30"})
    client = HttpRegistry(f"http://127.0.0.1:{port}", token=token, retries=60)
    done: dict[str, Any] = {}
    payload = default_model(2)

    def upload() -> None:
        try:
            done["version"] = client.register(payload, ModelMetadata(
                method="exact", labels="truth", git_commit=None))
        except Exception as exc:
            done["error"] = repr(exc)

    thread = threading.Thread(target=upload)
    thread.start()
    digest = hashlib.sha256(payload["kernel.npz"]).hexdigest()
    deadline = time.monotonic() + 30
    while True:
        locked = False
        if local.objects.path(digest).exists():
            conn = sqlite3.connect(local.index_path, timeout=0, isolation_level=None)
            try:
                conn.execute("BEGIN IMMEDIATE")
                conn.execute("ROLLBACK")
            except sqlite3.OperationalError:
                locked = True
            conn.close()
        if locked:
            break
        if time.monotonic() > deadline:
            raise RuntimeError("the upload never reached its commit")
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    after_kill = [v.number for v in LocalRegistry(root).list()]
    t0 = time.perf_counter()
    proc = start_ours(root, tokens, port)
    restart_s = time.perf_counter() - t0
    thread.join(120)
    stop(proc)
    after = [v.number for v in local.list()]
    return {"versions_before": before[-1:], "after_kill": after_kill[-1:],
            "half_version": after_kill != before, "restart_s": round(restart_s, 2),
            "retry": done.get("error") or done["version"].name,
            "next_is_next": after == [*before, before[-1] + 1], "verify": local.verify()}


def _verdict(report: dict[str, Any], poll_s: float) -> list[str]:
    m, d, p = report["morning"], report["day"], report["promotion"]
    return [f"p99 resolve {m['p99_resolve_ms']} ms (< 100: "
            f"{'met' if m['p99_resolve_ms'] < 100 else 'MISSED'})",
            f"p99 pull-and-verify {m['p99_pull_verify_ms']} ms (< 2000: "
            f"{'met' if m['p99_pull_verify_ms'] < 2000 else 'MISSED'})",
            f"morning errors {m['errors']}, day errors {d['errors']}",
            f"day p99 {d['p99_ms']} ms (< 50: {'met' if d['p99_ms'] < 50 else 'MISSED'}), "
            f"server CPU {d['server_cpu_ms_per_poll']} ms per poll",
            f"promotion: {p['trucks_with_new']}/{p['of']} trucks have v2, max lag "
            f"{p['max_lag_s']} s (<= {2 * poll_s:g}: "
            f"{'met' if p['within_2_polls'] else 'MISSED'}), sha256 failures "
            f"{p['sha256_failures_caught']}"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trucks", type=int, default=100)
    parser.add_argument("--morning", type=float, default=60.0, help="start spread [s]")
    parser.add_argument("--day", type=float, default=60.0, help="the day's length [s]")
    parser.add_argument("--poll", type=float, default=1.0, help="poll period [s]")
    parser.add_argument("--mlflow", default=shutil.which("mlflow") or "mlflow",
                        help="the peer's mlflow executable (the full mlflow package)")
    parser.add_argument("--skip-peer", action="store_true")
    parser.add_argument("--skip-writers", action="store_true",
                        help="skip the writers and the crash")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="adt-serve-bench-"))
    try:
        t0 = time.perf_counter()
        v1_files, v2_files = default_model(0), default_model(1)
        size = sum(len(b) for b in v1_files.values())
        print(f"model: the default 2000-point model, {size / 1e6:.3f} MB ("
              + ", ".join(f"{k} {len(v)} B" for k, v in v1_files.items())
              + f"), trained twice in {time.perf_counter() - t0:.0f} s; {args.trucks} trucks, "
              f"morning {args.morning:g} s, day {args.day:g} s, poll {args.poll:g} s",
              flush=True)
        report: dict[str, Any] = {"model_bytes": size, "trucks": args.trucks,
                                  "morning_s": args.morning, "day_s": args.day,
                                  "poll_s": args.poll}
        root = work / "registry"
        local = LocalRegistry(root)
        meta = ModelMetadata(method="exact", labels="truth", git_commit=None)
        v1 = local.register(v1_files, meta)
        v2 = local.register(v2_files, meta)
        local.set_alias(v1.name, "production", who="bench")
        tokens = work / "tokens.json"
        admin = add_token(tokens, "bench", "admin")
        truck = add_token(tokens, "trucks", "read")
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        proc = start_ours(root, tokens, port)
        try:
            def promote_ours() -> None:
                HttpRegistry(url, token=admin).set_alias(v2.name, "production", who="bench")

            report["ours"] = fleet("ours", port, truck, args.trucks, args.morning, args.day,
                                   args.poll, promote_ours, v2.number, proc.pid)
            print("ours (adt serve):", json.dumps(report["ours"]), flush=True)
        finally:
            stop(proc)
        if not args.skip_peer:
            peer_port = free_port()
            peer = start_mlflow(args.mlflow, work / "mlflow", peer_port)
            try:
                n1 = mlflow_register(peer_port, v1_files)
                n2 = mlflow_register(peer_port, v2_files)
                mlflow_alias(peer_port, n1)
                report["peer"] = fleet("peer", peer_port, None, args.trucks, args.morning,
                                       args.day, args.poll,
                                       lambda: mlflow_alias(peer_port, n2), n2, peer.pid)
                print("peer (mlflow server --serve-artifacts):", json.dumps(report["peer"]),
                      flush=True)
            finally:
                stop(peer)
        print("\ntargets")
        for side in ("ours", "peer"):
            if side in report:
                print(f"  {side}: " + "; ".join(_verdict(report[side], args.poll)))
        if not args.skip_writers:
            proc = start_ours(root, tokens, port)
            try:
                report["writers"] = writers(url, admin, local)
                print("8 writers through HTTP:", report["writers"], flush=True)
            finally:
                stop(proc)
            report["crash"] = crash(root, tokens, admin, port, local)
            print("SIGKILL during an upload, restart, retry:", report["crash"], flush=True)
        print(json.dumps(report, indent=1, default=str))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()

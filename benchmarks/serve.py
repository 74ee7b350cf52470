"""The served registry's targets, on loopback, peer and ours in one run.

1. load: C concurrent clients (processes x threads, keep-alive) resolve ``production`` and
   download its artifacts (a 2000-point exact model) for D seconds, against ``adt serve``
   (ours) and against Python's static ``http.server`` over the same files (the peer);
   p50/p99 latency of one resolve+download, errors, throughput. Also the served download
   (one client, ``HttpRegistry``: sha256 checked) against reading the local folder
   (``LocalRegistry``: sha256 checked), and the cached truck's pattern (resolve, then a
   conditional GET answered 304).
2. writers: 8 processes register through HTTP at once: versions contiguous, no duplicates.
3. crash: ``adt serve`` killed with SIGKILL inside an upload's commit, restarted; the
   client's retry registers the next number; no half version.

    python benchmarks/serve.py [--clients 100] [--duration 20] [--points 2000]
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

import numpy as np

from adt.registry import PAUSE_ENV, HttpRegistry, LocalRegistry, ModelMetadata
from adt.registry.tokens import add_token
from adt.sideslip.kernel_format import encode


def kernel_files(n: int, seed: int = 0) -> dict[str, bytes]:
    """Kernel data of an exact GP on n points (var_neg = L^-1, lower triangular)."""
    rng = np.random.default_rng(seed)
    arrays = {"support": rng.uniform(-1, 1, (n, 3)), "weights": rng.normal(0, 0.05, n),
              "mean": np.array(0.0), "length_scales": np.ones(3),
              "signal_variance": np.array(1.0), "noise_variance": np.array(1e-3),
              "input_offset": np.zeros(3), "input_scale": np.ones(3),
              "var_neg": np.tril(rng.normal(size=(n, n))), "var_pos": np.zeros((0, n)),
              "box_min": -np.ones(3), "box_max": np.ones(3)}
    return encode(arrays, {"sideslip_lag_s": 0.3})


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def wait_http(port: int, path: str, proc: subprocess.Popen[bytes], timeout_s: float = 30.0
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
            time.sleep(0.05)
    raise RuntimeError("server did not start")


def start_ours(root: Path, tokens: Path, port: int, **env: str) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "adt.cli.main", "serve", "--registry", str(root), "--tokens",
         str(tokens), "--port", str(port), "--quiet"], env={**os.environ, **env})
    wait_http(port, "/v1/health", proc)
    return proc


def start_peer(folder: Path, port: int) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen([sys.executable, "-m", "http.server", str(port), "--bind",
                             "127.0.0.1", "--directory", str(folder)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_http(port, "/v1/health", proc)
    return proc


def stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        proc.wait(10)


# -- load clients ---------------------------------------------------------------------


def _client_thread(port: int, token: str | None, deadline: float, think_s: float,
                   conditional: bool, out: list[float], errors: list[str]) -> None:
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    etags: dict[str, str] = {}

    def get(path: str, extra: dict[str, str] | None = None) -> tuple[int, bytes, Any]:
        nonlocal conn
        conn.request("GET", path, headers={**headers, **(extra or {})})
        response = conn.getresponse()
        body = response.read()
        if response.will_close:
            conn.close()
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
        return response.status, body, response

    while time.monotonic() < deadline:
        t0 = time.perf_counter()
        warm_up = conditional and not etags  # a cold cache's first, full download: not timed
        try:
            status, body, _ = get("/v1/models/production")
            if status != 200:
                raise RuntimeError(f"resolve: HTTP {status}")
            files = json.loads(body)["files"]
            for digest in files.values():
                extra = {"If-None-Match": etags[digest]} if conditional and digest in etags \
                    else {}
                status, data, response = get(f"/v1/objects/{digest}", extra)
                if status == 304:
                    continue
                if status != 200 or len(data) == 0:
                    raise RuntimeError(f"download: HTTP {status}")
                etags[digest] = response.getheader("etag") or f'"{digest}"'
            if not warm_up:
                out.append(time.perf_counter() - t0)
        except Exception as exc:
            errors.append(f"{type(exc).__name__}: {exc}")
            conn.close()
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
        if think_s:
            time.sleep(think_s)
    conn.close()


def _client_process(port: int, token: str | None, threads: int, start_at: float,
                    duration_s: float, think_s: float, conditional: bool,
                    queue: Any) -> None:
    out: list[float] = []
    errors: list[str] = []
    while time.time() < start_at:
        time.sleep(0.001)
    deadline = time.monotonic() + duration_s
    workers = [threading.Thread(target=_client_thread, args=(port, token, deadline, think_s,
                                                             conditional, out, errors))
               for _ in range(threads)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    queue.put((out, errors))


def load(port: int, token: str | None, clients: int, duration_s: float, *,
         think_s: float = 0.0, conditional: bool = False, processes: int = 4
         ) -> dict[str, Any]:
    """Latency of resolve + download over ``clients`` concurrent keep-alive clients."""
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    start_at = time.time() + 3.0
    per = [clients // processes + (1 if i < clients % processes else 0)
           for i in range(processes)]
    procs = [ctx.Process(target=_client_process, args=(port, token, n, start_at, duration_s,
                                                       think_s, conditional, queue))
             for n in per if n]
    for p in procs:
        p.start()
    results = [queue.get(timeout=duration_s + 120) for _ in procs]
    for p in procs:
        p.join(30)
    lat = sorted(x for out, _ in results for x in out)
    errors = [e for _, errs in results for e in errs]
    if not lat:
        return {"requests": 0, "errors": len(errors), "first_error": errors[:1]}
    return {"iterations": len(lat), "errors": len(errors), "first_error": errors[:1],
            "p50_ms": 1e3 * lat[len(lat) // 2], "p99_ms": 1e3 * lat[int(0.99 * (len(lat) - 1))],
            "max_ms": 1e3 * lat[-1], "per_s": len(lat) / duration_s}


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
    payload = kernel_files(200, seed=99)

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=100)
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per load run")
    parser.add_argument("--points", type=int, default=2000)
    parser.add_argument("--think", type=float, default=0.0,
                        help="pause of each client between iterations [s] (0: closed loop)")
    parser.add_argument("--skip-peer", action="store_true")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="adt-serve-bench-"))
    try:
        root = work / "registry"
        local = LocalRegistry(root)
        files = kernel_files(args.points)
        version = local.register(files, ModelMetadata(method="exact", labels="truth",
                                                      git_commit=None))
        local.set_alias(version.name, "production", who="bench")
        size_mb = sum(len(b) for b in files.values()) / 1e6
        print(f"model: {args.points} points, {size_mb:.1f} MB "
              f"({', '.join(f'{k} {len(v)} B' for k, v in files.items())})", flush=True)
        tokens = work / "tokens.json"
        admin = add_token(tokens, "bench", "admin")
        port = free_port()
        url = f"http://127.0.0.1:{port}"

        # peer: the same bytes as static files
        static = work / "static"
        (static / "v1" / "models").mkdir(parents=True)
        (static / "v1" / "objects").mkdir(parents=True)
        (static / "v1" / "health").write_text("ok")
        (static / "v1" / "models" / "production").write_text(
            local.resolve("production").model_dump_json())
        for digest in version.files.values():
            shutil.copy(local.objects.path(digest), static / "v1" / "objects" / digest)

        report: dict[str, Any] = {"model_mb": round(size_mb, 2), "clients": args.clients,
                                  "duration_s": args.duration, "think_s": args.think}
        proc = start_ours(root, tokens, port)
        try:
            client = HttpRegistry(url, token=admin)
            n = 20
            t0 = time.perf_counter()
            for _ in range(n):
                v = local.resolve("production")
                for name in v.files:
                    local.read(v, name)
            t_local = (time.perf_counter() - t0) / n
            t0 = time.perf_counter()
            for _ in range(n):
                v = client.resolve("production")
                for name in v.files:
                    client.read(v, name)
            t_served = (time.perf_counter() - t0) / n
            report["single_client"] = {"local_folder_ms": round(1e3 * t_local, 1),
                                       "served_ms": round(1e3 * t_served, 1),
                                       "ratio": round(t_served / t_local, 2)}
            print("single client (resolve + download, sha256 checked):",
                  report["single_client"], flush=True)
            report["ours_full_download"] = load(port, admin, args.clients, args.duration,
                                                think_s=args.think)
            print("ours, full downloads:", report["ours_full_download"], flush=True)
            report["ours_cached_truck"] = load(port, admin, args.clients, args.duration,
                                               think_s=args.think, conditional=True)
            print("ours, resolve + conditional GET (304):", report["ours_cached_truck"],
                  flush=True)
        finally:
            stop(proc)
        if not args.skip_peer:
            peer_port = free_port()
            peer = start_peer(static, peer_port)
            try:
                report["peer_full_download"] = load(peer_port, None, args.clients,
                                                    args.duration, think_s=args.think)
                print("peer (python -m http.server), full downloads:",
                      report["peer_full_download"], flush=True)
            finally:
                stop(peer)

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

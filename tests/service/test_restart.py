"""A real ``adt serve --service`` killed with SIGKILL (its whole process group: the service
and its workers, as a machine losing power) while its jobs run, and started again: it
resumes, and ends with the datasets and versions of a run never interrupted; the CLI's
``adt jobs`` and ``adt sites`` read it."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

import cli_runner
from adt.parallel import LocalExecutor
from adt.registry import LocalRegistry
from adt.registry.tokens import add_token
from adt.service.client import ServiceClient
from service_home import make_home, running_service

WAIT_S = 600.0


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _serve(home: Path, tokens: Path, port: int) -> subprocess.Popen[str]:
    proc = cli_runner.start("serve", "--home", str(home), "--tokens", str(tokens), "--service",
                            "--port", str(port), "--workers", "2", "--quiet",
                            stdout=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 60
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=1) as sock:
                sock.sendall(b"GET /v1/health HTTP/1.0\r\n\r\n")
                if sock.recv(100).startswith(b"HTTP/1.1 200"):
                    return proc
        except OSError:
            pass
        if proc.poll() is not None:
            raise AssertionError(proc.stderr.read() if proc.stderr else "")
        assert time.monotonic() < deadline, "adt serve --service did not start"
        time.sleep(0.1)


def _kill(proc: subprocess.Popen[str]) -> None:
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(10)


def _outcome(home: Path) -> dict[str, Any]:
    """What a run leaves: datasets, versions by content, aliases by content."""
    reg = LocalRegistry(home / "registry")
    versions = reg.list()
    by_number = {v.number: v for v in versions}

    def key(v: Any) -> tuple[str, tuple[str, ...], tuple[tuple[str, str], ...]]:
        return (str(v.metadata.site), tuple(v.metadata.dataset_ids),
                tuple(sorted(v.files.items())))

    return {"datasets": sorted(p.name for p in (home / "datasets").iterdir()),
            "versions": sorted(key(v) for v in versions),
            "aliases": {a: key(by_number[n]) for a, n in reg.aliases().items()}}


def _leftovers(home: Path) -> list[Path]:
    return [*(home / "service" / "recordings" / ".incoming").glob("*"),
            *(home / "datasets").glob(".*"), *(home / "registry").rglob(".tmp-*")]


def test_killed_twice_it_resumes_and_ends_as_an_uninterrupted_run(
        tmp_path: Path, service_drives: dict[str, Path]) -> None:
    sites = {"quarry": service_drives["quarry"], "mud": service_drives["mud"]}
    reference_home = make_home(tmp_path / "reference")
    with LocalExecutor(2) as pool, running_service(reference_home, pool) as ref:
        for site, path in sites.items():
            ref.client.push(path, site)
        deadline = time.monotonic() + WAIT_S
        while len(ref.client.jobs(kind="retrain", state="succeeded")) < 2:
            assert time.monotonic() < deadline
            time.sleep(0.2)
    expected = _outcome(reference_home)
    assert len(expected["versions"]) == 2 and set(expected["aliases"]) == {"site-quarry"}

    home = make_home(tmp_path / "killed")
    tokens = tmp_path / "tokens.json"
    token = add_token(tokens, "depot", "write")
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    proc = _serve(home, tokens, port)
    client = ServiceClient(url, token)
    try:
        for site, path in sites.items():
            client.push(path, site)
        kills = 0
        deadline = time.monotonic() + WAIT_S
        while kills < 2:  # once while a retrain runs, once right after the restart
            running = client.jobs(state="running")
            if any(j.kind == "retrain" for j in running) or (kills == 1 and running):
                _kill(proc)
                kills += 1
                proc = _serve(home, tokens, port)
            assert time.monotonic() < deadline, client.jobs()
            time.sleep(0.1)
        while True:
            jobs = client.jobs()
            done = [j for j in jobs if j.state in ("succeeded", "failed", "cancelled")]
            if len(jobs) == 4 and len(done) == 4:
                break
            assert time.monotonic() < deadline, jobs
            time.sleep(0.2)
        assert all(j.state == "succeeded" for j in jobs), [(j.id, j.error) for j in jobs]
        assert max(j.attempts for j in jobs) >= 2  # something did run twice

        listed = cli_runner.run_json("jobs", "list", "--registry", url,
                                     env={"ADT_REGISTRY_TOKEN": token})
        assert [j["state"] for j in listed["jobs"]] == ["succeeded"] * 4
        site = cli_runner.run_json("sites", "show", "quarry", "--registry", url,
                                   env={"ADT_REGISTRY_TOKEN": token})
        assert site["version"] is not None and site["last_decision"]["promoted"]
        waited = cli_runner.run("jobs", "wait", "--registry", url, "--timeout", "5",
                                env={"ADT_REGISTRY_TOKEN": token})
        assert waited.code == 0, waited.stderr
    finally:
        _kill(proc)
    assert _outcome(home) == expected  # same ids, same artifact sha256, no duplicate version
    assert _leftovers(home) == []

    # the home's own database, without a server: the same jobs; a failed one exits 3
    local = cli_runner.run_json("jobs", "list", "--home", str(home), "--registry",
                                str(home / "registry"))
    assert [j["id"] for j in local["jobs"]] == [j.id for j in jobs]
    db = home / "service" / "service.sqlite3"
    import sqlite3

    with sqlite3.connect(db) as conn:
        conn.execute("UPDATE jobs SET state = 'failed', error = 'made to fail' WHERE id = 1")
    failed = cli_runner.run("jobs", "wait", "1", "2", "--home", str(home), "--registry",
                            str(home / "registry"))
    assert failed.code == 3 and "job 1 (ingest, " in failed.stderr
    assert "made to fail" in failed.stderr
    shown = json.loads(cli_runner.run("jobs", "show", "1", "--json", "--home", str(home),
                                      "--registry", str(home / "registry")).stdout)
    assert shown["error"] == "made to fail"

"""What the service benchmarks share (not a benchmark itself): a free port on loopback, and
``adt serve --service`` on a workspace in its own process group, started and waited for until
``GET /v1/health`` answers 200.

    from served import Served, free_port   # benchmarks/service.py, telemetry.py, ...
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

#: The ``adt`` command of this interpreter.
ADT = [sys.executable, "-m", "adt.cli.main"]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _healthy(port: int) -> bool:
    """Whether ``GET /v1/health`` on ``port`` answers 200 now."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1) as sock:
            sock.sendall(b"GET /v1/health HTTP/1.0\r\n\r\n")
            return sock.recv(100).startswith(b"HTTP/1.1 200")
    except OSError:
        return False


class Served:
    """``adt serve --service`` on ``home`` (with ``tokens``, or read-only without) on ``port``,
    ``workers`` job processes, in its own process group; ``stderr`` None shows its log.
    Started here; :class:`SystemExit` if it ends or does not answer within ``timeout_s``."""

    def __init__(self, home: Path, tokens: Path | None, port: int, *, workers: int = 2,
                 timeout_s: float = 120.0, stderr: int | None = subprocess.DEVNULL) -> None:
        self.home, self.tokens, self.port, self.workers = home, tokens, port, workers
        self.timeout_s, self.stderr = timeout_s, stderr
        self.url = f"http://127.0.0.1:{port}"
        self.proc = self.start()

    def start(self) -> subprocess.Popen[bytes]:
        """A new server process, once it answers."""
        tokens = [] if self.tokens is None else ["--tokens", str(self.tokens)]
        proc = subprocess.Popen(
            [*ADT, "serve", "--home", str(self.home), *tokens, "--service", "--port",
             str(self.port), "--workers", str(self.workers), "--quiet"],
            stdout=subprocess.DEVNULL, stderr=self.stderr, start_new_session=True)
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            if _healthy(self.port):
                return proc
            if proc.poll() is not None:
                raise SystemExit("adt serve --service ended at its start")
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
        raise SystemExit(f"adt serve --service did not start within {self.timeout_s:g} s")

    def kill(self) -> None:
        """SIGKILL to the server's process group (a crash)."""
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)

    def restart(self) -> None:
        """Kill it, then start it again on the same workspace and port."""
        self.kill()
        self.proc = self.start()

    def stop(self) -> None:
        """SIGTERM and wait up to 60 s (then kill)."""
        os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(60)
        except subprocess.TimeoutExpired:
            self.kill()

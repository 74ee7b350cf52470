"""A Ray address where nothing listens is refused in one line and exit 2 within seconds (Ray's
own connect retries for minutes), from the library and from the real `adt` command."""

from __future__ import annotations

import socket
import time

import pytest

import cli_runner
from adt.errors import ConfigError
from adt.workflows.executor import RAY_ADDRESS_ENV, RayExecutor, check_ray_address


def _closed_port() -> int:
    """A port on 127.0.0.1 that nothing listens on (bound, then released)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_a_closed_port_is_refused_at_once() -> None:
    port = _closed_port()
    t0 = time.monotonic()
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        with pytest.raises(ConfigError, match=f"cannot reach the Ray cluster at {address}: "
                           f"connection refused at 127.0.0.1:{port}"):
            RayExecutor(address=address)
    assert time.monotonic() - t0 < 30.0  # at once, not after ray.init's minutes of retries


def test_a_listening_port_passes_the_check() -> None:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen(1)
        check_ray_address(f"127.0.0.1:{sock.getsockname()[1]}", timeout_s=2.0)


@pytest.mark.parametrize("address", ["host:port", "ray://:10001", "http://"])
def test_an_address_that_is_no_host_and_port_is_refused(address: str) -> None:
    with pytest.raises(ConfigError, match="not host:port"):
        check_ray_address(address)


@pytest.mark.parametrize("via", ["option", "environment"])
def test_the_command_gives_up_in_one_line_and_exit_2(tmp_path: object, via: str) -> None:
    port = _closed_port()
    address = f"127.0.0.1:{port}"
    env: dict[str, str | None] = {}
    args = ["sweep", "--controllers", "kinematic", "--duration", "5", "--executor", "ray",
            "--json"]
    if via == "option":
        args += ["--ray-address", address]
    else:
        env[RAY_ADDRESS_ENV] = address
    t0 = time.monotonic()
    # a process: all that Ray's client prints there is on its stderr, which must be one line
    proc = cli_runner.run(*args, home=tmp_path, env=env, process=True, timeout=60)
    assert time.monotonic() - t0 < 60.0  # at once, not after minutes of retries
    assert proc.code == 2, proc.stderr
    assert proc.stderr.splitlines() == [
        f"error: cannot reach the Ray cluster at {address}: connection refused at {address}"]
    assert proc.json()["exit_code"] == 2

"""The served registry's bounds, probed as a hostile client would on 127.0.0.1 (raw sockets):
header size and count, the request line, slow headers and bodies, connections at once; TLS
with a certificate made here (a real handshake; a plain-HTTP client gets nothing); `adt
serve`'s refusals (a non-PEM certificate, tokens in clear text beyond loopback)."""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import ipaddress
import json
import socket
import ssl
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest

import cli_runner
from adt.cli.serve import _check_plain_http
from adt.http_transport import Transport
from adt.registry import LocalRegistry
from adt.registry.bounds import KNOWN_VERSIONS, ServerLimits, uvicorn_version
from adt.registry.server import BackgroundServer
from adt.registry.tokens import add_token

from .conftest import TOKENS, token_store

LIMITS = ServerLimits(max_request_line=1024, max_header_bytes=4096, max_headers=20,
                      header_timeout_s=2.0, body_idle_timeout_s=1.0, max_connections=8)


def test_installed_uvicorn_is_a_known_version() -> None:
    assert uvicorn_version() in KNOWN_VERSIONS, (
        "uvicorn is not tested with adt.registry.bounds: check HttpToolsProtocol's callbacks, "
        "then extend KNOWN_VERSIONS and pyproject's bound")


def _address(server: BackgroundServer) -> tuple[str, int]:
    host, port = server.url.split("//", 1)[1].rsplit(":", 1)
    return host, int(port)


def _exchange(server: BackgroundServer, data: bytes, timeout_s: float = 10.0) -> bytes:
    """Send ``data`` on a fresh connection, then what comes back until it is closed."""
    with socket.create_connection(_address(server), timeout=timeout_s) as sock:
        # refused while sending: the answer may still be there
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            sock.sendall(data)
        out = b""
        try:
            while chunk := sock.recv(65536):
                out += chunk
        except (TimeoutError, ConnectionResetError):
            pass
    return out


def _status(answer: bytes) -> int:
    return int(answer.split(b" ", 2)[1]) if answer.startswith(b"HTTP/1.1 ") else 0


@pytest.fixture
def bounded(tmp_path: Path, served: Callable[..., BackgroundServer]) -> BackgroundServer:
    return served(LocalRegistry(tmp_path / "registry"), token_store(), limits=LIMITS)


GET = b"GET /v1/health HTTP/1.1\r\nHost: x\r\n"


def test_a_well_formed_request_is_answered(bounded: BackgroundServer) -> None:
    answer = _exchange(bounded, GET + b"Connection: close\r\n\r\n")
    assert _status(answer) == 200 and answer.endswith(b'"read_only":false}')


def test_headers_too_large_or_too_many_are_431_and_never_kept(
        bounded: BackgroundServer) -> None:
    huge = _exchange(bounded, GET + b"X-Big: " + b"a" * 2_000_000 + b"\r\n\r\n")
    assert _status(huge) == 431 and b"at most 4096 bytes" in huge
    many = _exchange(bounded, GET + b"".join(b"X-%d: 1\r\n" % i for i in range(30)) + b"\r\n")
    assert _status(many) == 431 and b"at most 20 headers" in many
    assert json.loads(many.split(b"\r\n\r\n", 1)[1])["type"] == "HttpLimit"
    line = _exchange(bounded, b"GET /v1/" + b"a" * 5000 + b" HTTP/1.1\r\nHost: x\r\n\r\n")
    assert _status(line) == 414


def test_a_client_sending_a_header_line_every_5_s_is_cut_off(bounded: BackgroundServer) -> None:
    t0 = time.monotonic()
    with socket.create_connection(_address(bounded), timeout=15) as sock:
        sock.sendall(GET)
        answer = b""
        for i in range(3):
            sock.settimeout(5.0)
            try:
                answer = sock.recv(65536)
            except TimeoutError:
                sock.sendall(b"X-Slow-%d: 1\r\n" % i)  # the next line, 5 s later
                continue
            break
    assert _status(answer) == 408, answer
    assert time.monotonic() - t0 < 5.0  # at the 2 s header timeout, before the next line


def test_an_idle_connection_is_closed(bounded: BackgroundServer) -> None:
    t0 = time.monotonic()
    with socket.create_connection(_address(bounded), timeout=10) as sock:
        assert sock.recv(100) == b""  # closed by the server, nothing sent
    assert 1.5 < time.monotonic() - t0 < 6.0


def test_a_body_that_stops_coming_is_408(bounded: BackgroundServer) -> None:
    digest = hashlib.sha256(b"z" * 1000).hexdigest()
    head = (f"PUT /v1/objects/{digest} HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer "
            f"{TOKENS['training']}\r\nContent-Length: 1000\r\n\r\n").encode()
    t0 = time.monotonic()
    answer = _exchange(bounded, head + b"z" * 100)
    assert _status(answer) == 408 and b"body paused" in answer
    assert time.monotonic() - t0 < 5.0


def test_connections_beyond_the_limit_are_503(bounded: BackgroundServer) -> None:
    held = [socket.create_connection(_address(bounded), timeout=5)
            for _ in range(LIMITS.max_connections)]
    try:
        time.sleep(0.2)
        assert _status(_exchange(bounded, GET + b"\r\n")) == 503
    finally:
        for sock in held:
            sock.close()
    time.sleep(0.2)
    assert _status(_exchange(bounded, GET + b"Connection: close\r\n\r\n")) == 200


# -- TLS --------------------------------------------------------------------------------


def _certificate(folder: Path) -> tuple[Path, Path]:
    """A self-signed certificate for 127.0.0.1 and its key (PEM files)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "adt test registry")])
    now = datetime.datetime.now(datetime.UTC)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=1))
            .add_extension(x509.SubjectAlternativeName(
                [x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), critical=False)
            .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
            .sign(key, hashes.SHA256()))
    cert_path, key_path = folder / "cert.pem", folder / "key.pem"
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                           serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    return cert_path, key_path


def test_tls_handshake_and_plain_http_refused(tmp_path: Path,
                                              served: Callable[..., BackgroundServer],
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    cert, key = _certificate(tmp_path)
    server = served(LocalRegistry(tmp_path / "registry"), token_store(),
                    server_options={"ssl_certfile": str(cert), "ssl_keyfile": str(key)})
    assert server.url.startswith("https://127.0.0.1:")
    context = ssl.create_default_context(cafile=str(cert))
    with socket.create_connection(_address(server), timeout=10) as raw, \
            context.wrap_socket(raw, server_hostname="127.0.0.1") as tls:
        assert tls.version() in ("TLSv1.2", "TLSv1.3")
        tls.sendall(GET + b"Connection: close\r\n\r\n")
        answer = b""
        while chunk := tls.recv(65536):
            answer += chunk
    assert _status(answer) == 200
    # the client's trust store: without the certificate the handshake fails
    with pytest.raises(ssl.SSLCertVerificationError), \
            socket.create_connection(_address(server), timeout=10) as raw, \
            ssl.create_default_context().wrap_socket(raw, server_hostname="127.0.0.1"):
        pass
    # a plain-HTTP client gets no HTTP answer (and no token travels in clear text)
    assert not _exchange(server, GET + b"Authorization: Bearer x\r\n\r\n").startswith(b"HTTP/")
    # the truck's transport: a site's certificate trusted through SSL_CERT_FILE
    monkeypatch.setenv("SSL_CERT_FILE", str(cert))
    assert Transport(server.url, timeout_s=5).request("GET", "/v1/health",
                                                      limit=1000).status == 200


# -- adt serve's refusals ---------------------------------------------------------------


def test_a_certificate_that_is_not_pem_is_one_line_exit_2(tmp_path: Path) -> None:
    junk = tmp_path / "cert.pem"
    junk.write_bytes(b"\x30\x82\x01\x0a not a certificate")
    code, _, err = cli_runner.run("serve", "--registry", str(tmp_path / "r"), "--create",
                                  "--port", "0", "--ssl-certfile", str(junk),
                                  "--ssl-keyfile", str(junk))
    assert code == 2 and err.count("\n") <= 1 and "not a PEM certificate" in err, err


def test_tokens_in_clear_text_beyond_loopback_need_a_flag(tmp_path: Path) -> None:
    tokens = tmp_path / "tokens.json"
    add_token(tokens, "truck-1", "read")
    code, _, err = cli_runner.run("serve", "--registry", str(tmp_path / "r"), "--create",
                                  "--tokens", str(tokens), "--host", "0.0.0.0", "--port", "0")
    assert code == 2 and "clear text" in err and "--allow-plain-http" in err, err
    assert err.count("\n") <= 1
    # with the flag it serves, saying why first (checked without binding beyond loopback)
    note = _check_plain_http("0.0.0.0", tokens=True, tls=False, allowed=True)
    assert note is not None and note.startswith("warning:") and "clear text" in note
    for host in ("127.0.0.1", "localhost", "::1", "[::1]"):
        assert _check_plain_http(host, tokens=True, tls=False, allowed=False) is None
    assert _check_plain_http("10.0.0.5", tokens=False, tls=False, allowed=False) is None
    assert _check_plain_http("10.0.0.5", tokens=True, tls=True, allowed=False) is None


# -- bounded memory for large artifacts (a real `adt serve` process) ----------------------


def _peak_rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmHWM in /proc")


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc")
def test_large_artifacts_stream_both_ways_in_bounded_memory(tmp_path: Path) -> None:
    """A 96 MiB artifact uploaded, registered and downloaded three times at once grows the
    server's peak memory by far less than the artifact (it held each whole before)."""
    import http.client
    import threading

    size = 96 << 20
    block = hashlib.sha256(b"seed").digest() * (1 << 15)  # 1 MiB
    digest = hashlib.sha256(block * (size // len(block))).hexdigest()
    tokens = tmp_path / "tokens.json"
    token = add_token(tokens, "training", "write")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    proc = cli_runner.start("serve", "--registry", str(tmp_path / "r"), "--create",
                            "--tokens", str(tokens), "--port", str(port), "--quiet",
                            stdout=subprocess.DEVNULL)
    auth = {"Authorization": f"Bearer {token}"}

    def request(method: str, path: str, body: object = None,
                headers: dict[str, str] | None = None) -> tuple[int, int]:
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
        try:
            conn.request(method, path, body=body, headers={**auth, **(headers or {})})  # type: ignore[arg-type]
            response = conn.getresponse()
            got = 0
            while chunk := response.read(1 << 20):
                got += len(chunk)
            return response.status, got
        finally:
            conn.close()

    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                if request("GET", "/v1/health")[0] == 200:
                    break
            except OSError:
                assert time.monotonic() < deadline and proc.poll() is None
                time.sleep(0.05)
        small = b"warm-up"
        request("PUT", f"/v1/objects/{hashlib.sha256(small).hexdigest()}", small)
        before = _peak_rss_mib(proc.pid)
        chunks = (block for _ in range(size // len(block)))
        status, _ = request("PUT", f"/v1/objects/{digest}", chunks,
                            {"Content-Length": str(size)})
        assert status == 201
        body = json.dumps({"files": {"weights.bin": digest}, "metadata": {
            "method": "exact", "labels": "truth", "git_commit": None}}).encode()
        assert request("POST", "/v1/models", body,
                       {"Content-Type": "application/json"})[0] == 201
        got: list[tuple[int, int]] = []
        threads = [threading.Thread(target=lambda: got.append(
            request("GET", f"/v1/objects/{digest}"))) for _ in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
        assert got == [(200, size)] * 3
        grown = _peak_rss_mib(proc.pid) - before
        print(f"peak memory grew by {grown:.1f} MiB")
        assert grown < 24, f"the server's peak memory grew by {grown:.0f} MiB"
    finally:
        proc.terminate()
        proc.wait(10)

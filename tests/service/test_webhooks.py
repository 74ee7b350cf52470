"""Webhooks against real receivers on 127.0.0.1 (``http.server`` threads on free ports): the
signature a receiver checks, retries and what is never retried, a hanging hook that holds up
nothing else, event filtering, the bounded queue, stop, the webhooks file, and the service's
events reaching a hook."""

from __future__ import annotations

import contextlib
import json
import re
import socket
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError

from adt.cli._service_run import start_service
from adt.errors import AdtError, ConfigError
from adt.registry import LocalRegistry
from adt.registry.server import BackgroundServer
from adt.service.client import ServiceClient
from adt.service.webhooks import (
    DeliveryResult,
    WebhookConfig,
    WebhookDispatcher,
    load_webhooks,
    sign,
    verify_signature,
)
from service_home import TOKENS, WRITE_TOKEN, make_home

SECRET = "s3cret-key-of-16+chars"
FAST: dict[str, Any] = {"backoff_s": 0.01, "max_backoff_s": 0.05}  # tests' back-off [s]


@dataclass(frozen=True)
class Received:
    """One request a receiver got: its headers (names as sent) and body, when [s, monotonic]."""

    headers: dict[str, str]
    body: bytes
    at_s: float


class Receiver:
    """An HTTP server on 127.0.0.1 that records each POST and answers the next of
    ``answers`` (status and extra headers; 200 once they run out)."""

    def __init__(self, answers: Sequence[tuple[int, dict[str, str]]] = ()) -> None:
        self.received: list[Received] = []
        self._answers = list(answers)
        self._changed = threading.Condition()
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                body = self.rfile.read(int(self.headers.get("Content-Length", "0")))
                with receiver._changed:
                    status, extra = receiver._answers.pop(0) if receiver._answers else (200, {})
                    receiver.received.append(Received(dict(self.headers), body, time.monotonic()))
                    receiver._changed.notify_all()
                self.send_response(status)
                for name, value in extra.items():
                    self.send_header(name, value)
                self.send_header("Content-Length", "2")
                self.end_headers()
                self.wfile.write(b"ok")

            def log_message(self, format: str, *args: Any) -> None:  # quiet
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/hook?site=a"
        self._thread = threading.Thread(target=self.server.serve_forever, args=(0.02,),
                                        daemon=True)
        self._thread.start()

    def wait_for(self, count: int, timeout_s: float = 5.0) -> bool:
        """Whether ``count`` requests arrived within ``timeout_s`` [s]."""
        with self._changed:
            return self._changed.wait_for(lambda: len(self.received) >= count, timeout_s)

    def stop(self) -> None:
        self.server.shutdown()
        self.server.server_close()


class HangingReceiver:
    """Accepts connections on 127.0.0.1 and never answers (until closed)."""

    def __init__(self) -> None:
        self._sock = socket.create_server(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self._sock.getsockname()[1]}/"
        self.connections: list[socket.socket] = []
        self.accepted = threading.Event()
        self._thread = threading.Thread(target=self._accept, daemon=True)
        self._thread.start()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self._sock.accept()
            except OSError:  # the socket was closed: the receiver is done
                return
            self.connections.append(conn)
            self.accepted.set()

    def stop(self) -> None:
        self._sock.close()
        for conn in self.connections:
            conn.close()


@pytest.fixture
def receiver() -> Iterator[Callable[..., Receiver]]:
    """Start receivers (stopped at the end of the test)."""
    started: list[Receiver] = []

    def start(*answers: int | tuple[int, dict[str, str]]) -> Receiver:
        rec = Receiver([a if isinstance(a, tuple) else (a, {}) for a in answers])
        started.append(rec)
        return rec

    yield start
    for rec in started:
        rec.stop()


@pytest.fixture
def hanging() -> Iterator[HangingReceiver]:
    rec = HangingReceiver()
    yield rec
    rec.stop()


@pytest.fixture
def dispatcher() -> Iterator[Callable[..., tuple[WebhookDispatcher, list[DeliveryResult]]]]:
    """Make started dispatchers that record their results (stopped at the end of the test)."""
    made: list[WebhookDispatcher] = []

    def make(hooks: Sequence[WebhookConfig], start: bool = True, **options: Any
             ) -> tuple[WebhookDispatcher, list[DeliveryResult]]:
        results: list[DeliveryResult] = []
        disp = WebhookDispatcher(hooks, on_result=results.append, **{**FAST, **options})
        made.append(disp)
        if start:
            disp.start()
        return disp, results

    yield make
    for disp in made:  # a thread inside a hanging POST ends when its receiver closes
        disp.stop(timeout_s=0.2)


def hook(url: str, **options: Any) -> WebhookConfig:
    return WebhookConfig(url=url, secret=SECRET, **options)


def wait_until(condition: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


# -- signing and delivery --


def test_a_delivery_arrives_signed_and_the_signature_fails_for_a_changed_body(
        receiver: Callable[..., Receiver], dispatcher: Callable[..., Any]) -> None:
    rec = receiver()
    disp, results = dispatcher([hook(rec.url)])
    body = b'{"kind": "dataset.created", "dataset": "ds-1"}'
    disp.send("dataset.created", "delivery-1", body)
    assert rec.wait_for(1)
    got = rec.received[0]
    assert got.body == body
    assert got.headers["Content-Type"] == "application/json"
    assert got.headers["User-Agent"] == "adt-webhook"
    assert got.headers["X-Adt-Event"] == "dataset.created"
    assert got.headers["X-Adt-Delivery"] == "delivery-1"
    signature = got.headers["X-Adt-Signature-256"]
    assert signature == sign(body, SECRET) and signature.startswith("sha256=")
    assert verify_signature(got.body, SECRET, signature)
    assert not verify_signature(got.body.replace(b"ds-1", b"ds-2"), SECRET, signature)
    assert not verify_signature(got.body, SECRET + "x", signature)
    assert not verify_signature(got.body, SECRET, None)
    assert not verify_signature(got.body, SECRET, "sha256=\u00e9")
    assert wait_until(lambda: len(results) == 1)
    assert results[0] == DeliveryResult(rec.url, "delivery-1", "dataset.created",
                                        delivered=True, attempts=1, status=200, error=None)
    assert disp.stats()[0].delivered == 1


def test_two_answers_of_500_then_200_deliver_on_the_third_attempt(
        receiver: Callable[..., Receiver], dispatcher: Callable[..., Any]) -> None:
    rec = receiver(500, 500, 200)
    disp, results = dispatcher([hook(rec.url)])
    disp.send("job.failed", "d-7", b"{}")
    assert wait_until(lambda: len(results) == 1)
    assert results[0].delivered and results[0].attempts == 3 and results[0].status == 200
    assert [r.headers["X-Adt-Delivery"] for r in rec.received] == ["d-7"] * 3
    stats = disp.stats()[0]
    assert (stats.delivered, stats.failed, stats.dropped) == (1, 0, 0)


def test_a_400_is_a_final_failure_and_not_retried(
        receiver: Callable[..., Receiver], dispatcher: Callable[..., Any]) -> None:
    rec = receiver(400, 200)
    disp, results = dispatcher([hook(rec.url)])
    disp.send("job.failed", "d-1", b"{}")
    assert wait_until(lambda: len(results) == 1)
    assert results[0].attempts == 1 and not results[0].delivered
    assert results[0].status == 400 and results[0].error == "HTTP 400"
    time.sleep(0.2)  # ten back-offs: a retry would have come
    assert len(rec.received) == 1
    stats = disp.stats()[0]
    assert (stats.delivered, stats.failed, stats.dropped) == (0, 1, 0)


def test_a_redirect_is_not_followed(
        receiver: Callable[..., Receiver], dispatcher: Callable[..., Any]) -> None:
    target = receiver()
    rec = receiver((302, {"Location": target.url}))
    disp, results = dispatcher([hook(rec.url)])
    disp.send("alias.moved", "d-1", b"{}")
    assert wait_until(lambda: len(results) == 1)
    assert results[0].status == 302 and not results[0].delivered and results[0].attempts == 1
    assert "redirects are not followed" in (results[0].error or "")
    assert target.received == []


def test_a_429_waits_its_retry_after_capped_at_max_backoff(
        receiver: Callable[..., Receiver], dispatcher: Callable[..., Any]) -> None:
    rec = receiver((429, {"Retry-After": "20"}), 200)
    disp, results = dispatcher([hook(rec.url)], backoff_s=0.01, max_backoff_s=0.3)
    disp.send("alias.moved", "d-1", b"{}")
    assert wait_until(lambda: len(results) == 1)
    assert results[0].delivered and results[0].attempts == 2
    gap_s = rec.received[1].at_s - rec.received[0].at_s
    assert 0.28 <= gap_s < 2.0, gap_s  # Retry-After (capped), not the 0.01 s back-off


def test_retries_end_at_max_attempts_with_the_last_error(
        receiver: Callable[..., Receiver], dispatcher: Callable[..., Any]) -> None:
    rec = receiver(503, 503, 503, 200)
    with socket.create_server(("127.0.0.1", 0)) as closed:
        refused_url = f"http://127.0.0.1:{closed.getsockname()[1]}/"
    disp, results = dispatcher([hook(rec.url, max_attempts=3), hook(refused_url, max_attempts=2)])
    disp.send("job.failed", "d-1", b"{}")
    assert wait_until(lambda: len(results) == 2)
    by_url = {r.url: r for r in results}
    assert by_url[rec.url].attempts == 3 and by_url[rec.url].status == 503
    assert by_url[rec.url].error == "HTTP 503 (after 3 attempts)"
    refused = by_url[refused_url]
    assert refused.attempts == 2 and refused.status is None and not refused.delivered
    assert "Connection refused" in (refused.error or "") and "\n" not in (refused.error or "")
    assert len(rec.received) == 3
    assert [s.failed for s in disp.stats()] == [1, 1]


def test_a_hanging_hook_holds_up_neither_another_hook_nor_send(
        receiver: Callable[..., Receiver], hanging: HangingReceiver,
        dispatcher: Callable[..., Any]) -> None:
    rec = receiver()
    disp, _ = dispatcher([hook(hanging.url, timeout_s=30.0), hook(rec.url)])
    disp.send("dataset.created", "d-1", b"{}")
    assert hanging.accepted.wait(5.0)  # the first hook's POST now waits for an answer
    start = time.monotonic()
    for i in range(10):
        disp.send("dataset.created", f"d-{i + 2}", b"{}")
    send_s = time.monotonic() - start
    assert rec.wait_for(11, timeout_s=1.0), len(rec.received)
    assert send_s < 0.05, send_s
    stuck = disp.stats()[0]
    assert (stuck.delivered, stuck.failed, stuck.queued) == (0, 0, 10)


def test_stop_returns_within_its_timeout_with_a_hanging_hook(
        hanging: HangingReceiver, dispatcher: Callable[..., Any]) -> None:
    disp, _ = dispatcher([hook(hanging.url, timeout_s=30.0)])
    disp.send("job.failed", "d-1", b"{}")
    disp.send("job.failed", "d-2", b"{}")
    assert hanging.accepted.wait(5.0)
    start = time.monotonic()
    ended = disp.stop(timeout_s=0.3)
    elapsed_s = time.monotonic() - start
    assert 0.25 <= elapsed_s < 0.8, elapsed_s
    assert not ended  # the thread still waits inside its POST
    assert disp.stats()[0].dropped == 1  # d-2, given up while queued


def test_events_go_only_to_the_hooks_that_want_them(
        receiver: Callable[..., Receiver], dispatcher: Callable[..., Any]) -> None:
    datasets, everything = receiver(), receiver()
    disp, results = dispatcher([hook(datasets.url, events=["dataset.created"]),
                                hook(everything.url)])
    disp.send("job.failed", "d-1", b"{}")
    disp.send("dataset.created", "d-2", b"{}")
    assert wait_until(lambda: len(results) == 3)
    assert [r.headers["X-Adt-Event"] for r in datasets.received] == ["dataset.created"]
    assert sorted(r.headers["X-Adt-Event"] for r in everything.received) == [
        "dataset.created", "job.failed"]


def test_a_full_queue_drops_the_oldest_and_counts_it(
        receiver: Callable[..., Receiver], dispatcher: Callable[..., Any]) -> None:
    rec = receiver()
    disp, results = dispatcher([hook(rec.url)], start=False, queue_size=2)
    for i in range(1, 4):
        disp.send("dataset.created", f"d-{i}", b"{}")
    stats = disp.stats()[0]
    assert (stats.dropped, stats.queued) == (1, 2)
    disp.start()
    assert wait_until(lambda: len(results) == 2)
    assert [r.headers["X-Adt-Delivery"] for r in rec.received] == ["d-2", "d-3"]
    stats = disp.stats()[0]
    assert (stats.delivered, stats.failed, stats.dropped, stats.queued) == (2, 0, 1, 0)


def test_stop_gives_up_what_is_queued_and_later_sends_count_as_dropped(
        receiver: Callable[..., Receiver], dispatcher: Callable[..., Any]) -> None:
    rec = receiver()
    disp, results = dispatcher([hook(rec.url)], start=False)
    disp.send("dataset.created", "d-1", b"{}")
    disp.send("dataset.created", "d-2", b"{}")
    assert disp.stop(timeout_s=1.0)
    disp.send("dataset.created", "d-3", b"{}")
    stats = disp.stats()[0]
    assert (stats.delivered, stats.dropped, stats.queued) == (0, 3, 0)
    assert rec.received == [] and results == []
    with pytest.raises(RuntimeError, match="does not start again"):
        disp.start()


def test_a_failing_on_result_is_logged_and_delivery_goes_on(
        receiver: Callable[..., Receiver], caplog: pytest.LogCaptureFixture) -> None:
    rec = receiver()

    def broken(result: DeliveryResult) -> None:
        raise ValueError("callback broke")

    disp = WebhookDispatcher([hook(rec.url)], on_result=broken, **FAST)
    disp.start()
    try:
        disp.send("dataset.created", "d-1", b"{}")
        disp.send("dataset.created", "d-2", b"{}")
        assert wait_until(lambda: disp.stats()[0].delivered == 2)
    finally:
        assert disp.stop(timeout_s=1.0)
    assert "ValueError: callback broke" in caplog.text


@pytest.mark.parametrize(("options", "bad"), [
    ({"queue_size": 0}, "queue_size"), ({"backoff_s": 2.0, "max_backoff_s": 1.0}, "backoff_s"),
    ({"backoff_s": float("nan")}, "backoff_s")])
def test_dispatcher_settings_are_bounded(options: dict[str, Any], bad: str) -> None:
    with pytest.raises(ConfigError, match=bad):
        WebhookDispatcher([], **options)


# -- the settings and the webhooks file --


def test_the_secret_is_never_printed() -> None:
    config = hook("https://example.com/x")
    assert SECRET not in repr(config) and SECRET not in str(config)
    with pytest.raises(ValidationError) as caught:
        WebhookConfig(url="https://example.com/x", secret="short-secret")
    assert "short-secret" not in str(caught.value)


@pytest.mark.parametrize("url", ["ftp://example.com/x", "example.com/x", "http:///x",
                                 "https://user:pw@example.com/x", "file:///etc/passwd"])
def test_a_url_must_be_http_or_https_with_a_host(url: str) -> None:
    with pytest.raises(ValidationError, match="url"):
        WebhookConfig(url=url, secret=SECRET)


def write(folder: Path, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "webhooks.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_load_webhooks_reads_a_good_file(tmp_path: Path) -> None:
    path = write(tmp_path, f"""
[[webhooks]]
url = "https://ci.example.com/adt"
secret = "{SECRET}"

[[webhooks]]
url = "http://10.0.0.5:8080/events"
secret = "another-secret-0123"
events = ["alias.moved", "job.failed"]
timeout_s = 2.5
max_attempts = 3
""")
    first, second = load_webhooks(path)
    assert (first.url, first.secret, first.events) == ("https://ci.example.com/adt", SECRET, None)
    assert (first.timeout_s, first.max_attempts) == (5.0, 6)
    assert second.events == ["alias.moved", "job.failed"]
    assert (second.secret, second.timeout_s, second.max_attempts) == (
        "another-secret-0123", 2.5, 3)
    assert load_webhooks(write(tmp_path / "empty", "")) == []


def test_secret_file_is_relative_to_the_toml_folder(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    conf = tmp_path / "conf"
    (conf / "keys").mkdir(parents=True)
    (conf / "keys" / "ci.key").write_text(SECRET + "\n", encoding="utf-8")
    path = write(conf, '[[webhooks]]\nurl = "https://ci.example.com/adt"\n'
                       'secret_file = "keys/ci.key"\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert load_webhooks(path)[0].secret == SECRET
    (conf / "keys" / "ci.key").unlink()
    with pytest.raises(ConfigError, match=r"webhooks\[0\]\.secret_file: cannot read"):
        load_webhooks(path)


def test_secret_env_names_an_environment_variable(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write(tmp_path, '[[webhooks]]\nurl = "https://ci.example.com/adt"\n'
                           'secret_env = "ADT_TEST_HOOK_SECRET"\n')
    monkeypatch.setenv("ADT_TEST_HOOK_SECRET", SECRET)
    assert load_webhooks(path)[0].secret == SECRET
    monkeypatch.setenv("ADT_TEST_HOOK_SECRET", "too-short")
    with pytest.raises(ConfigError) as caught:
        load_webhooks(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: webhooks[0].secret_env: ") and "too-short" not in message
    monkeypatch.delenv("ADT_TEST_HOOK_SECRET")
    with pytest.raises(ConfigError, match="ADT_TEST_HOOK_SECRET is not set"):
        load_webhooks(path)


def test_two_secrets_are_refused_naming_the_place(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ADT_TEST_HOOK_SECRET", SECRET)
    path = write(tmp_path, f"""
[[webhooks]]
url = "https://ci.example.com/adt"
secret = "{SECRET}"

[[webhooks]]
url = "https://other.example.com/adt"
secret = "{SECRET}"
secret_env = "ADT_TEST_HOOK_SECRET"
""")
    with pytest.raises(ConfigError) as caught:
        load_webhooks(path)
    message = str(caught.value)
    assert isinstance(caught.value, AdtError)  # the CLI's exit 2
    assert message == (f"{path}: webhooks[1]: give exactly one of secret, secret_file, "
                       "secret_env (got secret and secret_env)")


@pytest.mark.parametrize(("text", "where"), [
    ('url = "ftp://ci.example.com/adt"', r"webhooks\[0\]\.url: use an http:// or https://"),
    ('url = "https://ci.example.com"\ntimeout_s = 600', r"webhooks\[0\]\.timeout_s: "),
    ('url = "https://ci.example.com"\nevents = []', r"webhooks\[0\]\.events: "),
    ('url = "https://ci.example.com"\nretries = 3', r"webhooks\[0\]\.retries: "),
])
def test_a_bad_table_is_refused_naming_the_place(tmp_path: Path, text: str, where: str) -> None:
    path = write(tmp_path, f'[[webhooks]]\n{text}\nsecret = "{SECRET}"\n')
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: {where}") as caught:
        load_webhooks(path)
    assert SECRET not in str(caught.value) and "\n" not in str(caught.value)


def test_an_unreadable_or_invalid_file_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read the webhooks file"):
        load_webhooks(tmp_path / "absent.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_webhooks(write(tmp_path, "[[webhooks]\n"))


# -- through the service --


def test_the_service_sends_its_events_signed_to_a_hook_of_its_webhooks_file(
        tmp_path: Path, receiver: Callable[..., Receiver],
        service_drives: dict[str, Path]) -> None:
    """``adt serve --service --webhooks FILE``'s wiring: a push of a site whose policy
    moves its alias arrives at the hook as signed events, each body the event's JSON."""
    rec = receiver()
    hooks_file = tmp_path / "webhooks.toml"
    hooks_file.write_text(f'[[webhooks]]\nurl = "{rec.url}"\nsecret = "{SECRET}"\n'
                          'events = ["recording.accepted", "dataset.created", '
                          '"version.registered", "alias.moved"]\n')
    home = make_home(tmp_path)
    registry = LocalRegistry(home / "registry")
    with contextlib.ExitStack() as stack:
        app = start_service(stack, home, registry, TOKENS, executor="local", workers=1,
                            ray_address=None, watch=None, webhooks=hooks_file,
                            max_object_bytes=1 << 26, max_recording_bytes=1 << 30)
        server = BackgroundServer(registry, app=app)
        stack.callback(server.stop)
        ServiceClient(server.url, WRITE_TOKEN).push(service_drives["quarry"], "quarry")
        assert rec.wait_for(4, timeout_s=300.0), [r.body for r in rec.received]
    kinds = []
    for got in rec.received:
        assert verify_signature(got.body, SECRET, got.headers.get("X-Adt-Signature-256"))
        kinds.append(json.loads(got.body)["kind"])
    assert sorted(kinds) == sorted(["recording.accepted", "dataset.created",
                                    "version.registered", "alias.moved"]), kinds
    assert registry.aliases()["site-quarry"] == 1

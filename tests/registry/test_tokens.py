"""The tokens file: concurrent adds lose none, revocation and expiry reach a running server
without a restart, an unsafe file is refused, old files still load."""

from __future__ import annotations

import json
import os
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

import cli_runner
from adt.errors import ConfigError
from adt.registry import LocalRegistry
from adt.registry.server import BackgroundServer
from adt.registry.tokens import (
    RECHECK_S,
    TokenEntry,
    TokenStore,
    add_token,
    hash_token,
    load_tokens,
    parse_expiry,
    read_token_file,
)


def _status(url: str, token: str) -> tuple[int, str]:
    request = urllib.request.Request(f"{url}/v1/models",
                                     headers={"Authorization": f"Bearer {token}"})
    try:
        with urllib.request.urlopen(request, timeout=10) as answer:
            return answer.status, ""
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())["error"]


def test_concurrent_adds_lose_none(tmp_path: Path) -> None:
    tokens = tmp_path / "tokens.json"
    procs = [cli_runner.start("tokens", "add", f"truck-{i}", "--tokens", str(tokens))
             for i in range(8)]
    printed = []
    for proc in procs:
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        printed.append(out.strip())
    entries = read_token_file(tokens).tokens
    assert sorted(t.name for t in entries) == sorted(f"truck-{i}" for i in range(8))
    assert {t.sha256 for t in entries} == {hash_token(t) for t in printed}
    assert os.stat(tokens).st_mode & 0o777 == 0o600


def test_revoked_token_stops_working_without_restart(
        tmp_path: Path, served: Callable[..., BackgroundServer]) -> None:
    tokens = tmp_path / "tokens.json"
    kept = add_token(tokens, "truck-1", "read")
    gone = add_token(tokens, "truck-2", "read")
    server = served(LocalRegistry(tmp_path / "registry"), load_tokens(tokens))
    assert _status(server.url, gone) == (200, "")
    code, _, err = cli_runner.run("tokens", "revoke", "truck-2", "--tokens", str(tokens))
    assert code == 0 and "revoked" in err
    time.sleep(RECHECK_S + 0.2)
    assert _status(server.url, gone) == (401, "unknown token")
    assert _status(server.url, kept) == (200, "")
    fresh = add_token(tokens, "truck-3", "read")  # added ones are picked up as well
    time.sleep(RECHECK_S + 0.2)
    assert _status(server.url, fresh) == (200, "")


def test_revoking_an_unknown_name_is_one_line(tmp_path: Path) -> None:
    tokens = tmp_path / "tokens.json"
    add_token(tokens, "truck-1", "read")
    code, _, err = cli_runner.run("tokens", "revoke", "truck-9", "--tokens", str(tokens))
    assert code == 2 and "no token named 'truck-9'" in err and "truck-1" in err
    assert len(err.strip().splitlines()) == 1


def test_expired_token_is_401_token_expired(tmp_path: Path,
                                            served: Callable[..., BackgroundServer]) -> None:
    past = datetime.now(UTC) - timedelta(seconds=1)
    future = datetime.now(UTC) + timedelta(days=1)
    store = TokenStore([
        TokenEntry(name="old", role="read", sha256=hash_token("old-secret"), expires_at=past),
        TokenEntry(name="new", role="read", sha256=hash_token("new-secret"), expires_at=future),
    ])
    server = served(LocalRegistry(tmp_path / "registry"), store)
    assert _status(server.url, "old-secret") == (401, "token expired")
    assert _status(server.url, "new-secret") == (200, "")


def test_expiry_on_the_command_line(tmp_path: Path) -> None:
    tokens = tmp_path / "tokens.json"
    cli_runner.run("tokens", "add", "a", "--expires", "2999-01-31", "--tokens", str(tokens),
                   expect=0)
    cli_runner.run("tokens", "add", "b", "--expires", "30d", "--tokens", str(tokens), expect=0)
    listed = {t["name"]: t for t in
              cli_runner.run_json("tokens", "list", "--tokens", str(tokens))["tokens"]}
    assert listed["a"]["expires_at"] == "2999-01-31T00:00:00Z"
    in_30d = datetime.fromisoformat(listed["b"]["expires_at"]) - datetime.now(UTC)
    assert timedelta(days=29, hours=23) < in_30d <= timedelta(days=30)
    assert not listed["a"]["expired"]
    for bad in ("yesterday", "2001-01-01", "0d", "-5d"):
        code, _, err = cli_runner.run("tokens", "add", "c", "--expires", bad, "--tokens",
                                      str(tokens))
        assert code == 2 and len(err.strip().splitlines()) == 1, (bad, err)
    assert "c" not in {t.name for t in read_token_file(tokens).tokens}


def test_parse_expiry() -> None:
    now = datetime(2026, 5, 1, 12, tzinfo=UTC)
    assert parse_expiry("12h", now) == datetime(2026, 5, 2, 0, tzinfo=UTC)
    assert parse_expiry("2027-01-31T12:00:00+02:00", now) == datetime(2027, 1, 31, 10,
                                                                       tzinfo=UTC)
    with pytest.raises(ConfigError, match="not in the future"):
        parse_expiry("2026-05-01", now)


@pytest.mark.parametrize("mode", [0o620, 0o602, 0o666])
def test_tokens_file_writable_by_others_is_refused(tmp_path: Path, mode: int) -> None:
    tokens = tmp_path / "tokens.json"
    add_token(tokens, "truck-1", "read")
    tokens.chmod(mode)
    for args in (("tokens", "list"), ("tokens", "add", "truck-2"), ("tokens", "revoke", "truck-1"),
                 ("serve", "--registry", str(tmp_path / "reg"), "--create", "--port", "0")):
        code, _, err = cli_runner.run(*args, "--tokens", str(tokens))
        assert code == 2 and "writable by group or others" in err, (args, err)
        assert len(err.strip().splitlines()) == 1
    tokens.chmod(0o600)
    assert [t.name for t in read_token_file(tokens).tokens] == ["truck-1"]


def test_a_server_refuses_every_token_once_the_file_turns_unsafe(
        tmp_path: Path, served: Callable[..., BackgroundServer]) -> None:
    tokens = tmp_path / "tokens.json"
    token = add_token(tokens, "truck-1", "read")
    store = load_tokens(tokens)
    server = served(LocalRegistry(tmp_path / "registry"), store)
    tokens.chmod(0o666)
    os.utime(tokens, ns=(time.time_ns(), time.time_ns() + 10**9))  # a change it notices
    time.sleep(RECHECK_S + 0.2)
    assert _status(server.url, token) == (401, "unknown token")
    assert store.reload_error is not None and "writable by group" in store.reload_error


def test_a_file_without_the_newer_fields_loads(tmp_path: Path) -> None:
    tokens = tmp_path / "tokens.json"
    tokens.write_text(json.dumps({"tokens": [
        {"name": "truck-1", "role": "read", "sha256": hash_token("s")}]}))
    tokens.chmod(0o600)
    entry = load_tokens(tokens).authenticate("s")
    assert entry is not None and entry.expires_at is None and not entry.expired()
    add_token(tokens, "truck-2", "write")
    written = json.loads(tokens.read_text())["tokens"]
    assert written[0] == {"name": "truck-1", "role": "read", "sha256": hash_token("s")}

"""When each token was last used: noted on every request, written in batches beside the
tokens file (never while a request waits), shown by `adt tokens list`."""

from __future__ import annotations

import json
import time
import urllib.request
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

import cli_runner
from adt.errors import ConfigError
from adt.registry import LocalRegistry, token_use
from adt.registry.server import BackgroundServer
from adt.registry.token_use import last_used_path, read_last_used
from adt.registry.tokens import _locked, add_token, load_tokens


def _get(url: str, token: str) -> int:
    request = urllib.request.Request(f"{url}/v1/models",
                                     headers={"Authorization": f"Bearer {token}"})
    with urllib.request.urlopen(request, timeout=10) as answer:
        return int(answer.status)


def test_last_use_is_written_in_batches_and_listed(
        tmp_path: Path, served: Callable[..., BackgroundServer]) -> None:
    tokens = tmp_path / "tokens.json"
    truck = add_token(tokens, "truck-1", "read")
    add_token(tokens, "spare", "read")
    server = served(LocalRegistry(tmp_path / "registry"), load_tokens(tokens))
    t0 = datetime.now(UTC).replace(microsecond=0)
    for _ in range(50):
        assert _get(server.url, truck) == 200
    assert not last_used_path(tokens).exists()  # 50 requests, no write: within the batch
    server.stop()  # a stopping server writes what it noted
    listed = {t["name"]: t for t in
              cli_runner.run_json("tokens", "list", "--tokens", str(tokens))["tokens"]}
    used = datetime.fromisoformat(listed["truck-1"]["last_used_at"])
    assert t0 <= used <= datetime.now(UTC) and listed["spare"]["last_used_at"] is None
    assert last_used_path(tokens).stat().st_mode & 0o777 == 0o600
    human = cli_runner.run("tokens", "list", "--tokens", str(tokens), expect=0).stdout
    rows = {line.split()[0]: line.split()[1:] for line in human.splitlines()}
    assert rows["truck-1"][:3] == ["read", "never", "used"] and rows["truck-1"][3].startswith("20")
    assert rows["spare"] == ["read", "never", "never", "used"]


def test_a_flush_never_holds_a_request(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With the tokens file's lock held (say by `adt tokens add`), authenticating still
    returns at once; the use is written once the lock is free."""
    monkeypatch.setattr(token_use, "FLUSH_S", 0.0)
    tokens = tmp_path / "tokens.json"
    truck = add_token(tokens, "truck-1", "read")
    store = load_tokens(tokens)
    with _locked(tokens):
        t0 = time.monotonic()
        for _ in range(20):
            assert store.authenticate(truck) is not None
        assert time.monotonic() - t0 < 0.5
        time.sleep(0.2)
        assert not last_used_path(tokens).exists()  # the flush waits for the lock
    deadline = time.monotonic() + 5
    while "truck-1" not in read_last_used(tokens):
        assert time.monotonic() < deadline, "the use was never written"
        time.sleep(0.02)


def test_servers_sharing_a_file_keep_the_later_use(tmp_path: Path) -> None:
    tokens = tmp_path / "tokens.json"
    a, b = add_token(tokens, "a", "read"), add_token(tokens, "b", "read")
    one, two = load_tokens(tokens), load_tokens(tokens)
    one.authenticate(a)
    one.uses.flush()
    first = read_last_used(tokens)["a"]
    two.authenticate(b)
    two.uses.flush()
    both = read_last_used(tokens)
    assert both["a"] == first and "b" in both  # two's flush kept one's entry
    old = json.loads(last_used_path(tokens).read_text())
    old["last_used"]["a"] = (first + timedelta(days=1)).strftime("%Y-%m-%dT%H:%M:%SZ")
    last_used_path(tokens).write_text(json.dumps(old))
    one.authenticate(a)
    one.uses.flush()
    assert read_last_used(tokens)["a"] == first + timedelta(days=1)  # the later one kept


def test_an_expired_token_is_no_use_and_a_bad_file_is_one_line(tmp_path: Path) -> None:
    tokens = tmp_path / "tokens.json"
    old = add_token(tokens, "old", "read", datetime.now(UTC) + timedelta(seconds=1))
    store = load_tokens(tokens)
    time.sleep(1.1)
    assert store.authenticate(old) is not None  # known, expired: refused by the route
    store.uses.flush()
    assert read_last_used(tokens) == {}
    last_used_path(tokens).write_text("{not json")
    with pytest.raises(ConfigError, match="last-used: not JSON"):
        read_last_used(tokens)
    code, _, err = cli_runner.run("tokens", "list", "--tokens", str(tokens))
    assert code == 2 and err.count("\n") <= 1 and "last-used" in err

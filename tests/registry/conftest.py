"""Fixtures of the registry tests: a fresh registry in tmp_path, served over HTTP too.

``registry`` is parametrized over the two backends: the local folder, and an ``HttpRegistry``
talking to a real uvicorn server (a thread of the test process, on 127.0.0.1 and a free port)
that serves a fresh local registry with tokens. ``backing`` is the local registry behind it
(the same object for the local backend), for tests that reach into the files.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from adt.registry import TOKEN_ENV, HttpRegistry, LocalRegistry, ModelMetadata, Registry
from adt.registry.server import BackgroundServer
from adt.registry.tokens import TokenEntry, TokenStore, hash_token

TOKENS = {"admin": "admin-secret", "training": "training-secret", "truck-1": "truck-secret"}
ROLES = {"admin": "admin", "training": "write", "truck-1": "read"}


def token_store() -> TokenStore:
    return TokenStore([TokenEntry(name=n, role=ROLES[n], sha256=hash_token(t))  # type: ignore[arg-type]
                       for n, t in TOKENS.items()])


@pytest.fixture
def served(tmp_path: Path) -> Iterator[Callable[..., BackgroundServer]]:
    """Start servers of local registries (stopped at the end of the test)."""
    started: list[BackgroundServer] = []

    def start(local: LocalRegistry, tokens: TokenStore | None = None, **options: Any
              ) -> BackgroundServer:
        server = BackgroundServer(local, tokens, **options)
        started.append(server)
        return server

    yield start
    for server in started:
        server.stop()


@pytest.fixture(params=["local", "http"])
def backend(
    request: pytest.FixtureRequest, tmp_path: Path, served: Callable[..., BackgroundServer],
    monkeypatch: pytest.MonkeyPatch,
) -> tuple[Registry, LocalRegistry]:
    local = LocalRegistry(tmp_path / "registry")
    if request.param == "local":
        return local, local
    server = served(local, token_store())
    monkeypatch.setenv(TOKEN_ENV, TOKENS["admin"])
    return HttpRegistry(server.url, token=TOKENS["admin"]), local


@pytest.fixture
def registry(backend: tuple[Registry, LocalRegistry]) -> Registry:
    return backend[0]


@pytest.fixture
def backing(backend: tuple[Registry, LocalRegistry]) -> LocalRegistry:
    return backend[1]


@pytest.fixture
def make_metadata() -> Callable[..., ModelMetadata]:
    def make(**overrides: Any) -> ModelMetadata:
        fields: dict[str, Any] = {
            "dataset_ids": ["ds-haul-road"],
            "site": "north",
            "method": "exact",
            "hyperparameters": {"sigma_f": 1.0, "noise": 0.001, "length_scales": [6.0] * 3},
            "labels": "truth",
            "validation_metrics": {"alpha_mae_deg": 0.12, "alpha_max_deg": 0.9},
            "git_commit": None,
        }
        fields.update(overrides)
        return ModelMetadata(**fields)

    return make

"""A warm truck's poll is a conditional request: 304 while its version is current (no
download, nothing rewritten), the new version (verified) once the alias moves."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from adt.http_transport import Transport
from adt.registry import LocalRegistry, ModelMetadata
from adt.registry.server import BackgroundServer
from adt.sideslip.fetch import fetch_kernel
from adt.sideslip.kernel_format import JSON_NAME, NPZ_NAME, encode

NAMES = (NPZ_NAME, JSON_NAME)


def _kernel(seed: int) -> dict[str, bytes]:
    rng = np.random.default_rng(seed)
    n = 12
    return encode({"support": rng.uniform(-1, 1, (n, 3)), "weights": rng.normal(0, 0.05, n),
                   "mean": np.array(0.0), "length_scales": np.ones(3),
                   "signal_variance": np.array(1.0), "noise_variance": np.array(1e-3),
                   "input_offset": np.zeros(3), "input_scale": np.ones(3),
                   "var_neg": np.eye(n), "var_pos": np.zeros((0, n)),
                   "box_min": -np.ones(3), "box_max": np.ones(3)}, {"seed": seed})


def test_polls_are_304_until_the_alias_moves(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    local = LocalRegistry(tmp_path / "registry")
    meta = ModelMetadata(method="exact", labels="truth", git_commit=None)
    v1, v2 = local.register(_kernel(1), meta), local.register(_kernel(2), meta)
    local.set_alias("v1", "production")
    server = BackgroundServer(local)
    seen: list[tuple[str, int]] = []
    original = Transport.request

    def counted(self: Transport, method: str, path: str, *args: Any, **kw: Any) -> Any:
        answer = original(self, method, path, *args, **kw)
        seen.append((path, answer.status))
        return answer

    monkeypatch.setattr(Transport, "request", counted)
    cache = tmp_path / "cache"
    try:
        first = fetch_kernel(server.url, "production", NAMES, cache=cache)
        assert first.number == 1 and [s for _, s in seen] == [200, 200, 200]
        refs = next((cache / "refs").glob("*.json"))
        stamp = refs.stat().st_mtime_ns
        seen.clear()
        again = fetch_kernel(server.url, "production", NAMES, cache=cache)
        assert again.number == 1 and again.data == first.data
        assert seen == [("/v1/models/production", 304)]  # one small answer, no download
        assert refs.stat().st_mtime_ns == stamp  # and nothing rewritten on the truck
        local.set_alias("v2", "production")
        seen.clear()
        moved = fetch_kernel(server.url, "production", NAMES, cache=cache)
        assert moved.number == 2 and moved.files == {n: v2.files[n] for n in NAMES}
        assert [s for _, s in seen] == [200, 200, 200]
        assert moved.data[NPZ_NAME] == local.read(v2, NPZ_NAME)
        # a cache written before the ETags (no "etag" in its record) polls unconditionally
        doc = json.loads(refs.read_text())
        for entry in doc["entries"]:
            entry.pop("etag")
        refs.write_text(json.dumps(doc))
        seen.clear()
        assert fetch_kernel(server.url, "production", NAMES, cache=cache).number == 2
        assert seen == [("/v1/models/production", 200)]
        assert v1.files != v2.files
    finally:
        server.stop()

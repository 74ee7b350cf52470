"""The truck side: SideslipRuntime.from_registry against a live server, a folder, and a server
that is down (it drives on the newest verified cached version and says so)."""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from adt.errors import IntegrityError, ModelNotFoundError, RegistryError
from adt.registry import HttpRegistry, LocalRegistry, ModelMetadata
from adt.registry.server import BackgroundServer
from adt.registry.tokens import TokenEntry, TokenStore, hash_token
from adt.sideslip import SideslipRuntime
from adt.sideslip.fetch import OfflineModelWarning
from adt.sideslip.kernel_format import encode

TRUCK, ADMIN = "truck-secret", "admin-secret"
Z = np.array([[0.1, 0.02, 4.0], [-0.3, -0.05, 3.5]])


def _kernel(n: int, seed: int) -> dict[str, bytes]:
    rng = np.random.default_rng(seed)
    arrays = {"support": rng.uniform(-1, 1, (n, 3)), "weights": rng.normal(0, 0.05, n),
              "mean": np.array(0.0), "length_scales": np.ones(3),
              "signal_variance": np.array(1.0), "noise_variance": np.array(1e-3),
              "input_offset": np.zeros(3), "input_scale": np.ones(3), "var_neg": np.eye(n),
              "var_pos": np.zeros((0, n)), "box_min": -np.ones(3), "box_max": np.ones(3)}
    return encode(arrays, {"sideslip_lag_s": 0.3})


@pytest.fixture
def fleet(tmp_path: Path) -> Iterator[tuple[LocalRegistry, BackgroundServer]]:
    local = LocalRegistry(tmp_path / "registry")
    meta = ModelMetadata(method="exact", labels="truth", git_commit=None)
    for seed in (1, 2):
        local.register(_kernel(20, seed), meta)
    local.set_alias("v1", "production")
    tokens = TokenStore([TokenEntry(name="truck-1", role="read", sha256=hash_token(TRUCK)),
                         TokenEntry(name="ops", role="admin", sha256=hash_token(ADMIN))])
    server = BackgroundServer(local, tokens)
    yield local, server
    server.stop()


def _mean(local: LocalRegistry, ref: str) -> np.ndarray:
    """The version's mean at Z, loaded from the folder: the tests compare it exactly with
    the served or cached copy (the same bytes, the same arithmetic)."""
    return SideslipRuntime.from_registry(local, ref).mean(Z)


def test_online_then_offline(fleet: tuple[LocalRegistry, BackgroundServer],
                             tmp_path: Path) -> None:
    local, server = fleet
    cache = tmp_path / "cache"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # online: no warning
        rt = SideslipRuntime.from_registry(server.url, "production", cache=cache, token=TRUCK)
    assert (rt.version, rt.offline, rt.source) == ("v1", False, server.url)
    np.testing.assert_array_equal(rt.mean(Z), _mean(local, "v1"))
    HttpRegistry(server.url, token=ADMIN).set_alias("v2", "production")
    assert SideslipRuntime.from_registry(server.url, "production", cache=cache,
                                         token=TRUCK).version == "v2"
    cached = sorted(p.name for p in (cache / "objects").glob("??/*"))
    assert cached == sorted({*local.resolve("v1").files.values(),
                             *local.resolve("v2").files.values()})
    assert not list(cache.rglob(".tmp-*"))

    server.stop()
    with pytest.warns(OfflineModelWarning, match=r"unreachable.*cached v2 for 'production'"):
        rt = SideslipRuntime.from_registry(server.url, "production", cache=cache, token=TRUCK,
                                           timeout_s=1.0)
    assert rt.offline and rt.version == "v2" and "cached v2" in (rt.offline_reason or "")
    np.testing.assert_array_equal(rt.mean(Z), _mean(local, "v2"))

    # a damaged cached object is never used: the newest version that verifies is
    npz_v2 = cache / "objects" / local.resolve("v2").files["kernel.npz"][:2] / \
        local.resolve("v2").files["kernel.npz"]
    npz_v2.write_bytes(b"half a download")
    with pytest.warns(OfflineModelWarning, match="cached v1"):
        rt = SideslipRuntime.from_registry(server.url, "production", cache=cache, token=TRUCK)
    assert rt.version == "v1" and not npz_v2.exists()

    with pytest.raises(RegistryError, match="holds no verified version of 'site-pit-3'"):
        SideslipRuntime.from_registry(server.url, "site-pit-3", cache=cache, token=TRUCK)
    with pytest.raises(RegistryError, match="no cache"):
        SideslipRuntime.from_registry(server.url, "production", token=TRUCK)


def test_refusals_are_not_offline(fleet: tuple[LocalRegistry, BackgroundServer],
                                  tmp_path: Path) -> None:
    local, server = fleet
    cache = tmp_path / "cache"
    SideslipRuntime.from_registry(server.url, "production", cache=cache, token=TRUCK)
    with pytest.raises(ModelNotFoundError, match=r"no model 'v9' in http://127\.0\.0\.1"):
        SideslipRuntime.from_registry(server.url, "v9", cache=cache, token=TRUCK)
    with pytest.raises(RegistryError, match="unknown token"):
        SideslipRuntime.from_registry(server.url, "production", cache=cache, token="wrong")
    # an object changed on the server is refused there, and nothing of it is cached
    digest = local.resolve("v2").files["kernel.npz"]
    path = local.objects.path(digest)
    path.chmod(0o644)
    path.write_bytes(b"tampered")
    with pytest.raises(RegistryError, match="sha256"):
        SideslipRuntime.from_registry(server.url, "v2", cache=cache, token=TRUCK)
    assert not (cache / "objects" / digest[:2] / digest).exists()


def test_from_a_folder(fleet: tuple[LocalRegistry, BackgroundServer]) -> None:
    local, _ = fleet
    rt = SideslipRuntime.from_registry(local.root, "production")
    assert (rt.version, rt.offline) == ("v1", False)
    np.testing.assert_array_equal(rt.mean(Z), _mean(local, "v1"))
    assert SideslipRuntime.from_registry(str(local.root), "2").version == "v2"
    with pytest.raises(ModelNotFoundError):
        SideslipRuntime.from_registry(local.root, "staging")
    path = local.objects.path(local.resolve("v1").files["kernel.json"])
    path.chmod(0o644)
    path.write_bytes(b"{}")
    with pytest.raises(IntegrityError, match="sha256 mismatch"):
        SideslipRuntime.from_registry(local.root, "v1")
    with pytest.raises(RegistryError, match="invalid model reference"):
        SideslipRuntime.from_registry(local.root, "../v1")

"""The backend seam: ``open_registry`` picks the backend a location names, both backends
implement the abstract ``Registry`` alike, and the base, the backends and the factory import
in one direction only (no circle)."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

from adt.errors import RegistryNotFoundError
from adt.registry import TOKEN_ENV, HttpRegistry, LocalRegistry, Registry, open_registry

REGISTRY_SRC = Path(__file__).resolve().parents[2] / "src" / "adt" / "registry"


def test_a_folder_opens_the_local_backend(tmp_path: Path) -> None:
    for location in (tmp_path / "a", str(tmp_path / "b")):
        registry = open_registry(location)
        assert type(registry) is LocalRegistry and registry.location == str(location)
    assert not (tmp_path / "a").exists()  # opening creates nothing; the first write does
    with pytest.raises(RegistryNotFoundError, match="no model registry at"):
        open_registry(tmp_path / "c", create=False)


@pytest.mark.parametrize("url", ["http://127.0.0.1:9/", "HTTPS://registry.site/prefix"])
def test_a_url_opens_the_http_backend_with_the_token(
    url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(TOKEN_ENV, "from-the-environment")
    registry = open_registry(url, create=False)  # create does not apply to a server
    assert type(registry) is HttpRegistry and registry.location == url.rstrip("/")
    assert registry.token == "from-the-environment"
    assert open_registry(url, token="given").token == "given"
    monkeypatch.delenv(TOKEN_ENV)
    assert open_registry(url).token is None


def test_the_interface_is_abstract_and_both_backends_take_the_same_arguments() -> None:
    with pytest.raises(TypeError, match="abstract"):
        Registry()  # type: ignore[abstract]
    for name in ("register", "set_alias", "resolve", "read", "list", "alias_history",
                 "aliases", "verify", "exists"):
        want = inspect.signature(getattr(Registry, name))
        for backend in (LocalRegistry, HttpRegistry):
            assert inspect.signature(getattr(backend, name)) == want, (backend, name)
    assert {"who", "token", "request_id"} <= set(inspect.signature(Registry.register).parameters)


def _imports(module: str) -> set[str]:
    tree = ast.parse((REGISTRY_SRC / f"{module}.py").read_text(encoding="utf-8"))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
    return {m.removeprefix("adt.registry.") for m in found if m.startswith("adt.registry.")}


def test_the_base_and_the_backends_do_not_import_each_other_only_the_factory_does() -> None:
    assert not _imports("base") & {"store", "http", "factory"}
    assert not _imports("store") & {"http", "factory"}
    assert not _imports("http") & {"store", "factory"}
    assert {"base", "store", "http"} <= _imports("factory")

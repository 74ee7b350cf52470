"""/docs (Swagger UI) and /redoc of `adt serve` work on a site without internet: the pages
name only this server's URLs, and those answer with the scripts and styles (from the installed
fastapi-offline package); they need no token, like the OpenAPI document they render."""

from __future__ import annotations

import re
import urllib.request
from collections.abc import Callable
from pathlib import Path

import pytest

from adt.registry import LocalRegistry
from adt.registry.server import BackgroundServer

from .conftest import token_store

_REFS = re.compile(r"""(?:src|href)\s*=\s*["']([^"']+)["']"""  # scripts, styles, icon
                   r"""|(?:url|spec-url)\s*[:=]\s*["']([^"']+)["']""")  # the OpenAPI document


def _get(url: str) -> tuple[int, str, bytes]:
    with urllib.request.urlopen(url, timeout=10) as r:
        return r.status, r.headers.get("content-type", ""), r.read()


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
@pytest.mark.parametrize("with_tokens", [False, True])
def test_the_docs_pages_load_everything_from_the_server(
    tmp_path: Path, served: Callable[..., BackgroundServer], page: str, with_tokens: bool
) -> None:
    server = served(LocalRegistry(tmp_path / "registry"),
                    token_store() if with_tokens else None)
    status, kind, body = _get(server.url + page)
    assert status == 200 and kind.startswith("text/html")
    html = body.decode("utf-8")
    assert "http://" not in html and "https://" not in html  # no CDN, no online validator
    refs = {a or b for a, b in _REFS.findall(html)}
    assert "/openapi.json" in refs
    scripts = {r for r in refs if r.endswith(".js")}
    assert scripts, html
    for ref in refs:
        assert ref.startswith("/") and not ref.startswith("//"), ref
        status, kind, body = _get(server.url + ref)
        assert status == 200, ref
        want = ("javascript" if ref.endswith(".js") else "text/css" if ref.endswith(".css")
                else "image/" if ref.endswith(".png") else "application/json")
        assert want in kind, (ref, kind)
    bundle = max(scripts, key=len)
    assert len(_get(server.url + bundle)[2]) > 500_000  # the real bundle, not a stub

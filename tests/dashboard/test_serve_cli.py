"""`adt serve` itself (the real command, its own process on 127.0.0.1 and a free port):
`/` is the web UI, with the service's pages under --service, with its files from the
package and a policy that lets a page load nothing from elsewhere; --no-dashboard serves
none."""

from __future__ import annotations

import json
import signal
import subprocess
import urllib.error
import urllib.request
from pathlib import Path

import cli_runner
from adt.dashboard.app import STATIC_DIR


def _serve(*args: str) -> tuple[subprocess.Popen[str], str]:
    proc = cli_runner.start("serve", *args, "--port", "0", "--json")
    assert proc.stdout is not None
    text = ""
    while True:  # the start-up object
        line = proc.stdout.readline()
        assert line, proc.communicate()
        text += line
        try:
            return proc, str(json.loads(text)["url"])
        except ValueError:
            continue


def _get(url: str) -> tuple[int, dict[str, str], bytes]:
    try:
        with urllib.request.urlopen(url, timeout=30) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read()


def _stop(proc: subprocess.Popen[str]) -> None:
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err


def test_adt_serve_answers_slash_with_the_web_ui(tmp_path: Path) -> None:
    home = tmp_path / "home"
    proc, url = _serve("--home", str(home), "--create", "--service", "--workers", "1")
    try:
        status, headers, body = _get(url + "/")
        assert status == 200 and headers["content-type"].startswith("text/html")
        assert b"<h1>Overview</h1>" in body and b"Training service" in body
        assert "default-src 'self'" in headers["content-security-policy"]
        status, _, body = _get(url + "/ui/sites")
        assert status == 200 and b'data-site="default"' in body  # a built-in site
        status, _, body = _get(url + "/ui/static/vendor/uplot/uPlot.iife.min.js")
        assert status == 200
        assert body == (STATIC_DIR / "vendor" / "uplot" / "uPlot.iife.min.js").read_bytes()
    finally:
        _stop(proc)


def test_no_dashboard_serves_the_api_only(tmp_path: Path) -> None:
    proc, url = _serve("--registry", str(tmp_path / "registry"), "--create", "--no-dashboard")
    try:
        assert _get(url + "/")[0] == 404
        assert _get(url + "/ui/models")[0] == 404
        assert _get(url + "/v1/health")[0] == 200
    finally:
        _stop(proc)

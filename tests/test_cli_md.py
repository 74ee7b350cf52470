"""docs/cli.md is what ``docs/make_cli_md.py`` prints from today's typer app, so the command
reference cannot drift from the commands' ``--help``."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "docs" / "make_cli_md.py"


def _script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("make_cli_md", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_committed_page_is_what_the_script_prints() -> None:
    committed = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    assert committed == _script().render(), (
        "docs/cli.md differs from the commands' help: run "
        "`PYTHONPATH=src python docs/make_cli_md.py --write`")


def test_the_page_has_every_command_and_its_real_help() -> None:
    text = _script().render()
    for command in ("simulate", "ingest", "train", "validate", "evaluate", "retrain", "demo",
                    "serve", "sweep", "models export", "datasets verify", "tokens add"):
        assert f"## `adt {command}`" in text, command
    # the help typer prints: the usage line and an option of each of the five core commands
    for usage, option in (("adt ingest [OPTIONS] {FILE}...", "--site-file"),
                          ("adt train [OPTIONS]", "--sideslip-lag"),
                          ("adt evaluate [OPTIONS]", "--feedback"),
                          ("adt retrain [OPTIONS]", "--margin"),
                          ("adt serve [OPTIONS]", "--tokens")):
        section = text.split(f"Usage: {usage}", 1)[1].split("\n## ", 1)[0]
        assert option in section, (usage, option)
    assert not re.search(r"#\d", text.replace("](#", "](")), "an issue number in the page"


def test_the_script_prints_the_page_as_a_command() -> None:
    out = subprocess.run([sys.executable, str(SCRIPT)], capture_output=True, text=True,
                         check=True, timeout=120, cwd=ROOT).stdout
    assert out == (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")

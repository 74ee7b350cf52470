"""The benchmarks and the docs' scripts import only what adt has: a module that moved breaks
this test, not a benchmark run weeks later (imports inside functions included)."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted([*ROOT.glob("benchmarks/*.py"), *ROOT.glob("docs/*.py")])


def _adt_imports(path: Path) -> list[tuple[int, str, str | None]]:
    """(line, module, name or None) of every ``adt`` import in ``path``."""
    out: list[tuple[int, str, str | None]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, None) for a in node.names if a.name.startswith("adt")]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and (
                node.module == "adt" or node.module.startswith("adt.")):
            out += [(node.lineno, node.module, a.name) for a in node.names]
    return out


def test_the_scripts_are_found() -> None:
    assert len(SCRIPTS) > 10


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_adt_import_of_a_script_resolves(path: Path) -> None:
    missing = []
    for line, module, name in _adt_imports(path):
        try:
            found = importlib.import_module(module)
        except ModuleNotFoundError:
            missing.append(f"{path.name}:{line}: no module {module}")
            continue
        if name is not None and not hasattr(found, name):
            try:
                importlib.import_module(f"{module}.{name}")
            except ModuleNotFoundError:
                missing.append(f"{path.name}:{line}: {module} has no {name}")
    assert missing == []

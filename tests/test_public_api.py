"""Every package that loads its public names lazily does it one way: ``_EXPORTS`` maps each
name to its module, ``__all__`` lists exactly those names, the ``TYPE_CHECKING`` block imports
each from the same module (for type checkers and editors), and every name resolves."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
LAZY = sorted(
    p for p in (SRC / "adt").rglob("__init__.py") if "attach(__name__, _EXPORTS)" in p.read_text()
)


def _module_name(init: Path) -> str:
    return ".".join(init.parent.relative_to(SRC).parts)


def _type_checking_imports(tree: ast.Module) -> dict[str, str]:
    found: dict[str, str] = {}
    for node in tree.body:
        if isinstance(node, ast.If) and ast.unparse(node.test) == "TYPE_CHECKING":
            for stmt in node.body:
                assert isinstance(stmt, ast.ImportFrom) and stmt.module
                found.update({alias.name: stmt.module for alias in stmt.names})
    return found


def test_the_lazy_packages_are_found() -> None:
    assert {"adt.evaluation", "adt.simulator", "adt.pipeline"} <= {_module_name(p) for p in LAZY}


@pytest.mark.parametrize("init", LAZY, ids=_module_name)
def test_one_lazy_export_scheme(init: Path) -> None:
    name = _module_name(init)
    package = importlib.import_module(name)
    exports: dict[str, str] = package._EXPORTS
    assert sorted(package.__all__) == sorted(exports), f"{name}: __all__ is not the exports"
    assert dir(package) == sorted(package.__all__)
    tree = ast.parse(init.read_text())
    assert _type_checking_imports(tree) == exports, f"{name}: TYPE_CHECKING block differs"
    for public, module in exports.items():  # a submodule of the name would shadow it
        assert not hasattr(importlib.import_module(module), "__path__")
        assert getattr(package, public) is getattr(importlib.import_module(module), public), (
            f"{name}.{public} is not {module}.{public} (a submodule of that name?)")
    with pytest.raises(AttributeError, match="no attribute"):
        package.no_such_name  # noqa: B018

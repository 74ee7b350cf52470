"""A package's public names loaded on first use (PEP 562), one way for every package.

Standard library only. A package's ``__init__`` lists its names three times on purpose:
``_EXPORTS`` (name -> module, what this loader reads), a literal ``__all__`` and the
``TYPE_CHECKING`` imports (what type checkers and editors read); ``tests/test_public_api.py``
keeps the three in agreement.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from importlib import import_module
from typing import Any


def attach(
    package: str, exports: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package``, whose public names live in the
    modules ``exports`` maps them to; a name is imported when first asked for.

    >>> getattr_, dir_ = attach("adt.demo", {"wrap_angle": "adt.numeric"})
    >>> getattr_("wrap_angle").__module__
    'adt.numeric'
    >>> dir_()
    ['wrap_angle']
    """
    names = sorted(exports)

    def module_getattr(name: str) -> Any:
        if name in exports:
            return getattr(import_module(exports[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def module_dir() -> list[str]:
        return list(names)

    return module_getattr, module_dir

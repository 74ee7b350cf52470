"""Adapter for a private part of osqp: the compiled solver behind its Python wrapper.

The MPC calls the compiled solver's update, warm start and solve directly: the wrapper's own
methods cost about 0.1 ms per step in argument checks and result objects. ``OSQP._solver`` is
not public API, so this module is the only place that reaches it, checks its shape, and names
the versions it is known to work with (``pyproject.toml`` bounds osqp to them; a test fails
on any other).
"""

from __future__ import annotations

from typing import Any, Protocol

import osqp

KNOWN_VERSIONS = ((1, 0), (1, 1))
"""osqp minor versions whose compiled solver has the methods below (tested)."""

_REQUIRED = ("update_data_vec", "update_data_mat", "warm_start", "solve", "info", "solution")


class NativeSolver(Protocol):
    """What the MPC uses of osqp's compiled solver."""

    info: Any
    solution: Any

    def update_data_vec(self, *, q: Any, l: Any, u: Any) -> Any: ...  # noqa: E741
    def update_data_mat(self, *, P_x: Any, P_i: Any, A_x: Any, A_i: Any) -> Any: ...
    def warm_start(self, x: Any, y: Any) -> Any: ...
    def solve(self) -> Any: ...


def osqp_version() -> tuple[int, int]:
    """The installed osqp's (major, minor)."""
    major, minor = (int(p) for p in osqp.__version__.split(".")[:2])
    return major, minor


def native_solver(solver: osqp.OSQP) -> NativeSolver:
    """The compiled solver of a set-up ``solver``; a clear error if this osqp has none."""
    ext = getattr(solver, "_solver", None)
    missing = [name for name in _REQUIRED if not hasattr(ext, name)]
    if ext is None or missing:
        raise RuntimeError(
            f"osqp {osqp.__version__}: its compiled solver lacks {', '.join(missing) or 'all'}; "
            f"adt's MPC is known to work with osqp "
            + ", ".join(f"{a}.{b}" for a, b in KNOWN_VERSIONS))
    return ext

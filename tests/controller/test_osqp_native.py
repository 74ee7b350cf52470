"""The adapter for osqp's compiled solver: the installed osqp is one it knows, and driving the
compiled solver directly gives what the public wrapper gives."""

from __future__ import annotations

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from adt.controller.osqp_native import KNOWN_VERSIONS, native_solver, osqp_version


def test_installed_osqp_is_a_known_version() -> None:
    assert osqp_version() in KNOWN_VERSIONS, (
        f"osqp {osqp.__version__} is not tested with adt.controller.osqp_native: check the "
        "compiled solver's methods, then extend KNOWN_VERSIONS and pyproject's bound")


def _problem() -> osqp.OSQP:
    P = sp.csc_matrix(np.array([[4.0, 1.0], [1.0, 2.0]]))
    A = sp.csc_matrix(np.array([[1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]))
    s = osqp.OSQP()
    s.setup(P, np.array([1.0, 1.0]), A, np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.7, 0.7]),
            verbose=False, eps_abs=1e-10, eps_rel=1e-10, polishing=True)
    return s


def test_native_solver_updates_and_solves_like_the_wrapper() -> None:
    public, direct = _problem(), _problem()
    q, lo, up = np.array([2.0, -1.0]), np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.8, 0.8])
    public.update(q=q, l=lo, u=up)
    expected = public.solve(raise_error=False).x
    ext = native_solver(direct)
    ext.update_data_vec(q=q, l=lo, u=up)
    ext.warm_start(np.zeros(2), np.zeros(3))
    ext.solve()
    assert int(ext.info.status_val) == 1
    np.testing.assert_allclose(ext.solution.x, expected, atol=1e-8)


def test_a_solver_without_the_hook_is_a_clear_error() -> None:
    class NotOsqp:
        pass

    with pytest.raises(RuntimeError, match="known to work with osqp"):
        native_solver(NotOsqp())  # type: ignore[arg-type]

"""The LTV-MPC's quadratic programme in sparse form, built once and updated every step.

Variables ``z = [x_1 .. x_N, u_0 .. u_{N-1}, s_1 .. s_N]`` (states as variables, so the
sparsity never changes; ``x_0`` is the delay-compensated measurement). With
``x_{k+1} = Ad_k x_k + Bd_k u_k + cd_k`` the QP is

    min  sum_k ||x_k - x*_k||^2_Q + ||u_k - u_{k-1}||^2_R + w2 s_k^2 + w1 s_k
    s.t. x_1 - Bd_0 u_0 = Ad_0 x_0 + cd_0,  x_{k+1} - Ad_k x_k - Bd_k u_k = cd_k,
         -phi_max - s_k <= phi_k <= phi_max + s_k,  s_k >= 0,  u_min <= u_k <= u_max

in OSQP's form ``1/2 z'Pz + q'z``, ``l <= Az <= u``. A solve stops at its cap
(``MpcSettings.osqp_max_iter`` iterations, ``cold_iteration_cap`` until a solve first
converges within that, or ``step_budget_ms``); its last iterate is then
used when the residuals are within ``cap_residual_factor`` of the stopping tolerances
(:attr:`QpSolution.usable`), else the MPC falls back to its shifted previous plan.

Ad_k and Bd_k are stored with the pattern of eq. (2)'s ZOH model (:data:`AD_PATTERN`,
:data:`BD_PATTERN`: every entry that can be nonzero, explicit zeros included) so that each
step only rewrites values, in place, in the CSC data array, and hands them to the compiled
solver directly.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from adt.controller.osqp_native import native_solver
from adt.controller.settings import MpcSettings
from adt.numeric import FloatArray

NX, NU = 6, 2
_PHI = 3  # index of the articulation in the state
_INF = np.inf
_ZERO2 = np.zeros(2)
_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_INTERRUPTED = int(osqp.SolverStatus.OSQP_SIGINT)  # OSQP caught Ctrl-C during a solve
_AT_CAP = frozenset(int(v) for v in (  # statuses of a solve stopped by its budget
    osqp.SolverStatus.OSQP_MAX_ITER_REACHED, osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED,
    osqp.SolverStatus.OSQP_SOLVED_INACCURATE))
_OSQP_INF = 1e30  # osqp's OSQP_INFTY (checked at setup)
_NO_TIME_LIMIT = 1e10  # osqp's default time_limit [s]: none


@dataclass(frozen=True)
class QpSolution:
    """One solve: ``X`` (N, 6) predicted states x_1..x_N, ``U`` (N, 2) inputs u_0..u_{N-1},
    ``slack`` (N,) [rad], ``solved`` (status is 'solved'), ``status`` text, ``iterations``,
    ``solve_s`` OSQP's own solve time [s], ``wall_s`` update + solve wall time [s];
    ``capped``: stopped by the iteration or time budget, ``usable``: X, U and slack hold a
    plan to use (solved, or capped with its residuals within ``cap_residual_factor`` of the
    tolerances; otherwise they are NaN)."""

    X: FloatArray
    U: FloatArray
    slack: FloatArray
    solved: bool
    status: str
    iterations: int
    solve_s: float
    wall_s: float
    capped: bool = False
    usable: bool = False


def _reach(a: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Which entries of expm(A t) can be nonzero for A's pattern ``a``: i reaches j."""
    r = a | np.eye(a.shape[0], dtype=bool)
    for _ in range(a.shape[0]):
        r = r | ((r.astype(int) @ r.astype(int)) > 0)
    return r


# The pattern of eq. (2)'s Jacobians (adt.vehicle.kinematic.slip_jacobians, any sideslip
# gradient): x1', y1' depend on psi, phi, omega, vx; psi1' on phi, omega, vx; phi' on omega;
# omega' on omega, omega_d; vx' on vx, v_d. Nothing depends on x1, y1 or (directly) psi.
_A_PATTERN = np.zeros((NX, NX), bool)
_A_PATTERN[0, 2:] = _A_PATTERN[1, 2:] = True
_A_PATTERN[2, 3:] = True
_A_PATTERN[3, 4] = _A_PATTERN[4, 4] = _A_PATTERN[5, 5] = True
_B_PATTERN = np.zeros((NX, NU), bool)
_B_PATTERN[4, 1] = _B_PATTERN[5, 0] = True
#: Entries of Ad = expm(A Ts) and Bd = int expm(A s) B ds that can be nonzero (18 of 36,
#: 9 of 12); the others are exactly zero, and leaving them out of the constraint matrix
#: makes OSQP's factorisations and iterations cheaper.
AD_PATTERN: NDArray[np.bool_] = _reach(_A_PATTERN)
BD_PATTERN: NDArray[np.bool_] = (_reach(_A_PATTERN).astype(int) @ _B_PATTERN.astype(int)) > 0


class TrackingQp:
    """The fixed-structure QP of the LTV-MPC (see the module docstring)."""

    def __init__(self, settings: MpcSettings, dense_blocks: bool = False) -> None:
        self.settings = settings
        # which entries of Ad_k / Bd_k the constraint matrix holds: the structural
        # nonzeros of eq. (2)'s ZOH model (default) or every entry (``dense_blocks``)
        self._ad_mask = np.ones((NX, NX), bool) if dense_blocks else AD_PATTERN
        self._bd_mask = np.ones((NX, NU), bool) if dense_blocks else BD_PATTERN
        N = settings.N
        self.N = N
        self._ix = 0
        self._iu = NX * N
        self._is = (NX + NU) * N
        self.nz = (NX + NU + 1) * N
        self._P = self._build_cost()
        self._build_constraints()
        q = np.zeros(self.nz)
        self._solver = osqp.OSQP()
        self._solver.setup(
            self._P,
            q,
            self._A,
            self._l,
            self._u,
            eps_abs=settings.osqp_eps_abs,
            eps_rel=settings.osqp_eps_rel,
            max_iter=settings.cold_cap,
            polishing=settings.osqp_polish,
            check_termination=settings.osqp_check_termination,
            adaptive_rho_interval=settings.osqp_adaptive_rho_interval,
            warm_starting=True,
            verbose=False,
            **({} if settings.step_budget_ms is None
               else {"time_limit": settings.step_budget_ms * 1e-3}),
        )
        if float(self._solver.constant("OSQP_INFTY")) != _OSQP_INF:  # pragma: no cover
            raise RuntimeError("unexpected OSQP_INFTY")
        self._ext = native_solver(self._solver)  # per-step calls skip the wrapper
        self._Ax = np.ascontiguousarray(self._A.data, dtype=np.float64)
        self._A.data = self._Ax  # constraint_matrix shows the last update's values
        self._q = q
        Q = np.asarray(settings.q_diag) + settings.state_regularisation
        self._m2Q = -2.0 * Q
        self._m2R = -2.0 * np.asarray(settings.r_diag)
        self._q[self._is :] = settings.slack_linear
        self._zw = np.empty(self.nz)
        self._P_full = (self._P + sp.triu(self._P, k=1).T).tocsr()  # for the residual check
        self._z_prev: FloatArray | None = None
        self._y_prev: FloatArray | None = None
        self._max_iter = settings.cold_cap  # the solver's now: no warm start yet
        self._settled = False  # a solve has converged within the warm cap

    # -- structure ---------------------------------------------------------------------
    def _build_cost(self) -> sp.csc_matrix:
        s = self.settings
        N = self.N
        q = np.asarray(s.q_diag) + s.state_regularisation
        px = np.tile(2.0 * q, N)
        r = 2.0 * np.asarray(s.r_diag)
        # sum_{k=0}^{N-1} (u_k - u_{k-1})' R (u_k - u_{k-1}), u_{-1} given (linear term)
        main = np.full(N, 2.0)
        main[-1] = 1.0
        Pu_scalar = sp.diags([main, -np.ones(N - 1)], [0, 1], shape=(N, N))
        Pu = sp.kron(Pu_scalar, sp.diags(r))
        ps = np.full(N, 2.0 * s.slack_quadratic)
        P = sp.block_diag([sp.diags(px), Pu, sp.diags(ps)], format="csc")
        return sp.triu(P, format="csc")

    def _build_constraints(self) -> None:
        s = self.settings
        N = self.N
        rows: list[NDArray[np.int64]] = []
        cols: list[NDArray[np.int64]] = []
        vals: list[FloatArray] = []

        def add(r: NDArray[Any], c: NDArray[Any], v: NDArray[Any]) -> None:
            rows.append(np.asarray(r, dtype=np.int64).ravel())
            cols.append(np.asarray(c, dtype=np.int64).ravel())
            vals.append(np.asarray(v, dtype=float).ravel())

        k = np.arange(N)
        # dynamics rows 6k..6k+5: +I on x_{k+1}
        i6 = np.arange(NX)
        add((NX * k[:, None] + i6).ravel(), (self._ix + NX * k[:, None] + i6).ravel(),
            np.ones(N * NX))
        n_static = N * NX
        # -Ad_k on x_k for k >= 1: the block's pattern (stage-major, row-major inside)
        kk = np.arange(1, N)
        r_ad = NX * kk[:, None, None] + i6[None, :, None] + 0 * i6[None, None, :]
        c_ad = self._ix + NX * (kk[:, None, None] - 1) + 0 * i6[None, :, None] + i6
        r_ad, c_ad = r_ad[:, self._ad_mask], c_ad[:, self._ad_mask]
        add(r_ad, c_ad, np.full(r_ad.size, np.nan))
        self._ad_slice = slice(n_static, n_static + r_ad.size)
        # -Bd_k on u_k for k >= 0
        j2 = np.arange(NU)
        r_bd = NX * k[:, None, None] + i6[None, :, None] + 0 * j2[None, None, :]
        c_bd = self._iu + NU * k[:, None, None] + 0 * i6[None, :, None] + j2
        r_bd, c_bd = r_bd[:, self._bd_mask], c_bd[:, self._bd_mask]
        start = self._ad_slice.stop
        add(r_bd, c_bd, np.full(r_bd.size, np.nan))
        self._bd_slice = slice(start, start + r_bd.size)
        row = NX * N
        # phi_k - s_k <= phi_max ; phi_k + s_k >= -phi_max
        phi_cols = self._ix + NX * k + _PHI
        s_cols = self._is + k
        add(row + k, phi_cols, np.ones(N))
        add(row + k, s_cols, -np.ones(N))
        add(row + N + k, phi_cols, np.ones(N))
        add(row + N + k, s_cols, np.ones(N))
        row += 2 * N
        # input bounds, slack >= 0
        add(row + np.arange(NU * N), self._iu + np.arange(NU * N), np.ones(NU * N))
        row += NU * N
        add(row + k, s_cols, np.ones(N))
        row += N
        r_all = np.concatenate(rows)
        c_all = np.concatenate(cols)
        v_all = np.concatenate(vals)
        ids = np.arange(1, v_all.size + 1, dtype=float)
        A_ids = sp.csc_matrix((ids, (r_all, c_all)), shape=(row, self.nz))
        A_ids.sort_indices()
        if A_ids.nnz != v_all.size:
            raise RuntimeError("duplicate entries in the QP constraint pattern")
        self._perm = A_ids.data.astype(np.int64) - 1
        self._coo_vals = np.where(np.isnan(v_all), 0.0, v_all)
        self._A = sp.csc_matrix(
            (self._coo_vals[self._perm], A_ids.indices.copy(), A_ids.indptr.copy()),
            shape=A_ids.shape,
        )
        self._l = np.zeros(row)
        self._u = np.zeros(row)
        r = NX * N
        self._l[r : r + N] = -_INF
        self._u[r : r + N] = s.phi_max
        self._l[r + N : r + 2 * N] = -s.phi_max
        self._u[r + N : r + 2 * N] = _INF
        r += 2 * N
        self._l[r : r + NU * N] = np.tile([s.v_d_min, -s.omega_d_max], N)
        self._u[r : r + NU * N] = np.tile([s.v_d_max, s.omega_d_max], N)
        r += NU * N
        self._l[r : r + N] = 0.0
        self._u[r : r + N] = _INF
        # where each Ad / Bd entry lands in the CSC data array (the update writes there
        # directly; the values are those of ``coo_vals[perm]``)
        inv = np.empty_like(self._perm)
        inv[self._perm] = np.arange(self._perm.size)
        self._ad_pos = inv[self._ad_slice]
        self._bd_pos = inv[self._bd_slice]
        # ... and where they sit in the raveled (N, 6, 6) / (N, 6, 2) stacks
        self._ad_take = np.flatnonzero(np.broadcast_to(self._ad_mask, (N, NX, NX)))[
            self._ad_mask.sum():]
        self._bd_take = np.flatnonzero(np.broadcast_to(self._bd_mask, (N, NX, NU)))
        # OSQP's Python wrapper clips the bounds to +-OSQP_INFTY on every update: done once
        self._l = np.maximum(self._l, -_OSQP_INF)
        self._u = np.minimum(self._u, _OSQP_INF)

    def set_budget(self, max_iter: int, step_budget_ms: float | None,
                   cap_residual_factor: float) -> None:
        """A new budget for the next solves (``MpcSettings``'s ``osqp_max_iter``,
        ``step_budget_ms`` [ms] or None, ``cap_residual_factor``), validated like them; the
        warm start is kept."""
        st = self.settings.with_budget(max_iter, step_budget_ms, cap_residual_factor)
        self.settings = st
        self._max_iter = st.iteration_cap if self._settled else st.cold_cap
        self._solver.update_settings(
            max_iter=self._max_iter,
            time_limit=_NO_TIME_LIMIT if st.step_budget_ms is None else st.step_budget_ms * 1e-3)

    @property
    def constraint_matrix(self) -> sp.csc_matrix:
        """The constraint matrix with the values of the last update (for tests)."""
        return self._A

    # -- per step ----------------------------------------------------------------------
    def solve(
        self,
        x0: FloatArray,
        Ad: FloatArray,
        Bd: FloatArray,
        cd: FloatArray,
        x_ref: FloatArray,
        u_prev: FloatArray,
        origin: FloatArray | None = None,
    ) -> QpSolution:
        """Update the values and solve.

        x0 (6,) initial state, Ad (N, 6, 6), Bd (N, 6, 2), cd (N, 6), x_ref (N, 6) the
        reference for x_1..x_N, u_prev (2,) the input before u_0 (for the rate cost), all in
        a frame whose origin is ``origin`` (2,) [m] in absolute coordinates (positions near
        zero keep the QP well scaled; the warm start is moved between frames).
        """
        org = _ZERO2 if origin is None else origin
        t0 = time.perf_counter()
        N = self.N
        nxn = NX * N
        Ax = self._Ax
        Ax[self._ad_pos] = -np.ravel(Ad)[self._ad_take]
        Ax[self._bd_pos] = -np.ravel(Bd)[self._bd_take]
        lo, up = self._l, self._u
        beq = lo[:nxn].reshape(N, NX)
        np.copyto(beq, cd)
        beq[0] += Ad[0] @ x0
        up[:nxn] = lo[:nxn]
        q = self._q
        np.multiply(self._m2Q, x_ref, out=q[:nxn].reshape(N, NX))
        np.multiply(self._m2R, u_prev, out=q[self._iu : self._iu + NU])
        ext = self._ext
        ext.update_data_vec(q=q, l=lo, u=up)
        ext.update_data_mat(P_x=None, P_i=None, A_x=Ax, A_i=None)
        cap = self.settings.iteration_cap if self._settled else self.settings.cold_cap
        if cap != self._max_iter:
            self._solver.update_settings(max_iter=cap)
            self._max_iter = cap
        if self._z_prev is not None:
            zw = self._shift(self._z_prev)
            zw[: nxn : NX] -= org[0]
            zw[1 : nxn : NX] -= org[1]
            ext.warm_start(zw, self._y_prev)
        ext.solve()
        wall = time.perf_counter() - t0
        info = ext.info
        status_val = int(info.status_val)
        if status_val == _INTERRUPTED:
            raise KeyboardInterrupt
        solved = status_val == _SOLVED
        if solved and int(info.iter) <= self.settings.iteration_cap:
            self._settled = True  # warm starts that fit: the warm cap from now on
        capped = status_val in _AT_CAP
        z = ext.solution.x
        usable = (solved or (capped and self.within_cap_tolerance(
            z, ext.solution.y, float(info.prim_res), float(info.dual_res))))
        if usable and np.isfinite(z).all():
            zp = z.copy()
            zp[: nxn : NX] += org[0]
            zp[1 : nxn : NX] += org[1]
            self._z_prev = zp
            self._y_prev = ext.solution.y
        else:
            solved = usable = False
            z = np.full(self.nz, np.nan)
        return QpSolution(
            X=z[:nxn].reshape(N, NX),
            U=z[self._iu : self._is].reshape(N, NU),
            slack=z[self._is :],
            solved=solved,
            status=str(info.status),
            iterations=int(info.iter),
            solve_s=float(info.solve_time),
            wall_s=wall,
            capped=capped,
            usable=usable,
        )

    def within_cap_tolerance(self, z: FloatArray, y: FloatArray, prim_res: float,
                             dual_res: float) -> bool:
        """Whether an iterate (z (nz,), y (m,)) with OSQP's unscaled primal and dual
        residuals (infinity norms) meets ``cap_residual_factor`` x OSQP's stopping
        tolerances: eps_abs + eps_rel max(|Az|, |z_c|) and eps_abs + eps_rel max(|Pz|,
        |A'y|, |q|) (z_c: Az projected on [l, u])."""
        s = self.settings
        if not (np.isfinite(z).all() and np.isfinite(y).all()
                and np.isfinite(prim_res) and np.isfinite(dual_res)):
            return False
        Az = self._A @ z
        zc = np.clip(Az, self._l, self._u)
        prim_tol = s.osqp_eps_abs + s.osqp_eps_rel * max(_inf_norm(Az), _inf_norm(zc))
        dual_tol = s.osqp_eps_abs + s.osqp_eps_rel * max(
            _inf_norm(self._P_full @ z), _inf_norm(self._A.T @ y), _inf_norm(self._q))
        f = s.cap_residual_factor
        return prim_res <= f * prim_tol and dual_res <= f * dual_tol

    def _shift(self, z: FloatArray) -> FloatArray:
        """The previous solution moved one stage ahead (the last stage repeated), in a
        buffer reused between calls."""
        out = self._zw
        iu, is_ = self._iu, self._is
        out[: iu - NX] = z[NX:iu]
        out[iu - NX : iu] = z[iu - NX : iu]
        out[iu : is_ - NU] = z[iu + NU : is_]
        out[is_ - NU : is_] = z[is_ - NU : is_]
        out[is_:-1] = z[is_ + 1 :]
        out[-1] = z[-1]
        return out


def _inf_norm(v: FloatArray) -> float:
    return float(np.max(np.abs(v))) if v.size else 0.0

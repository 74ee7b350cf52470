"""The LTV-MPC's quadratic programme condensed onto its inputs and solved by an active set.

The same problem as :class:`adt.controller.qp.TrackingQp` (same cost, same constraints,
same :class:`~adt.controller.qp.QpSolution`), with the states eliminated through
``x_{k+1} = Ad_k x_k + Bd_k u_k + cd_k``: ``X = e + G U`` with ``G`` block lower
triangular (N x N blocks of 6 x 2). What is left has ``3 N`` variables (inputs and slacks,
simple bounds) and ``2 N`` rows (the soft articulation bound), dense and strictly convex,
solved by DAQP, a dual active-set solver: its solution is exact up to rounding (no
stopping tolerance), and it is warm-started from the previous solve's active set moved one
stage ahead, so a step costs a few active-set changes rather than hundreds of ADMM
iterations (docs/decisions/0013-active-set-qp.md).

A solve stops at its cap (``MpcSettings.iteration_cap`` active-set iterations,
``cold_cap`` until a solve first converges within that); an active-set iterate short of
optimal is not a plan, so the MPC then falls back to its shifted previous plan.
"""

from __future__ import annotations

import time

import daqp
import numpy as np

from adt.controller.qp import NU, NX, QpSolution
from adt.controller.settings import MpcSettings
from adt.numeric import FloatArray

_PHI = 3  # index of the articulation in the state
_SOLVED = 1  # DAQP's exit flag of an optimal solution
_SOFT_OPTIMAL = 2  # optimal with a soft constraint violated (we use none)
_ITERATION_LIMIT = -4  # DAQP's exit flags at iter_limit and at time_limit
_TIME_LIMIT = -7
_AT_CAP = frozenset((_ITERATION_LIMIT, _TIME_LIMIT))
_ACTIVE, _UPPER = 1, 2  # DAQP's sense bits: in the working set, at its upper bound
_STATUS = {1: "solved", 2: "solved", -1: "primal infeasible", -2: "cycling",
           -3: "unbounded", -4: "iteration limit", -5: "nonconvex",
           -6: "initial working set overdetermined", -7: "time limit"}


class CondensedQp:
    """The MPC's QP in condensed form, solved by DAQP (see the module docstring)."""

    def __init__(self, settings: MpcSettings) -> None:
        self.settings = settings
        s = settings
        N = s.N
        self.N = N
        self.nz = (NX + NU + 1) * N  # the sparse form's size (for a caller that compares)
        self._Q = np.tile(np.asarray(s.q_diag) + s.state_regularisation, N)  # (6N,)
        r = np.asarray(s.r_diag)
        main = np.full(N, 2.0)
        main[-1] = 1.0
        d = np.diag(main) - np.eye(N, k=1) - np.eye(N, k=-1)
        self._Hu = 2.0 * np.kron(d, np.diag(r))  # the input-rate cost (2N, 2N)
        self._m2R = -2.0 * r
        self._hs = 2.0 * s.slack_quadratic
        n = 3 * N
        self._n = n
        # simple bounds: u_0..u_{N-1} (2N), s (N); rows: phi_k - s_k <= phi_max,
        # phi_k + s_k >= -phi_max
        self._lo = np.concatenate([np.tile([s.v_d_min, -s.omega_d_max], N), np.zeros(N),
                                   np.full(N, -1e30), np.empty(N)])
        self._up = np.concatenate([np.tile([s.v_d_max, s.omega_d_max], N), np.full(N, 1e30),
                                   np.empty(N), np.full(N, 1e30)])
        self._A = np.zeros((2 * N, n))
        k = np.arange(N)
        self._A[k, 2 * N + k] = -1.0
        self._A[N + k, 2 * N + k] = 1.0
        self._H = np.zeros((n, n))
        self._H[2 * N:, 2 * N:] = np.diag(np.full(N, self._hs))
        self._f = np.zeros(n)
        self._f[2 * N:] = s.slack_linear
        self._G = np.zeros((NX * N, NU * N))
        self._e = np.zeros(NX * N)
        self._sense = np.zeros(n + 2 * N, dtype=np.int32)
        self._model: daqp.Model | None = None
        self._max_iter = -1  # the model's iter_limit (set at the first solve)
        self._settled = False
        self._lam_prev: FloatArray | None = None
        self._sense_prev: np.ndarray | None = None

    def set_budget(self, max_iter: int, step_budget_ms: float | None,
                   cap_residual_factor: float) -> None:
        """A new budget for the next solves (``MpcSettings``'s ``osqp_max_iter``,
        ``step_budget_ms`` [ms] or None, ``cap_residual_factor``), validated like them."""
        st = MpcSettings.model_validate({
            **self.settings.model_dump(), "osqp_max_iter": max_iter,
            "step_budget_ms": step_budget_ms, "cap_residual_factor": cap_residual_factor})
        self.settings = st
        self._max_iter = -1  # applied at the next solve

    def solve(self, x0: FloatArray, Ad: FloatArray, Bd: FloatArray, cd: FloatArray,
              x_ref: FloatArray, u_prev: FloatArray,
              origin: FloatArray | None = None) -> QpSolution:
        """Condense and solve; the arguments are those of
        :meth:`adt.controller.qp.TrackingQp.solve` (SI, in the frame at ``origin``)."""
        t0 = time.perf_counter()
        s = self.settings
        N = self.N
        G, e = self._G, self._e
        # X = e + G U: e_k = Ad_k e_{k-1} + cd_k (e_{-1} = x0), G[k, j] = Ad_k G[k-1, j],
        # G[k, k] = Bd_k
        prev = x0
        for kk in range(N):
            rows = slice(NX * kk, NX * kk + NX)
            e[rows] = Ad[kk] @ prev + cd[kk]
            prev = e[rows]
            if kk:
                G[rows, : NU * kk] = Ad[kk] @ G[rows.start - NX : rows.start, : NU * kk]
            G[rows, NU * kk : NU * kk + NU] = Bd[kk]
        QG = self._Q[:, None] * G
        H = self._H
        H[: 2 * N, : 2 * N] = 2.0 * (G.T @ QG) + self._Hu
        f = self._f
        f[: 2 * N] = 2.0 * (QG.T @ (e - np.ravel(x_ref)))
        f[:NU] += self._m2R * u_prev
        gphi = G[_PHI::NX]  # (N, 2N): phi_k's row of G
        ephi = e[_PHI::NX]
        A = self._A
        A[:N, : 2 * N] = gphi
        A[N:, : 2 * N] = gphi
        up, lo = self._up, self._lo
        n = self._n
        up[n : n + N] = s.phi_max - ephi
        lo[n + N :] = -s.phi_max - ephi
        cap = s.iteration_cap if self._settled else s.cold_cap
        sense = self._shifted_sense()
        if self._model is None:
            self._model = daqp.Model()
            self._model.setup(H, f, A, up, lo, sense)
        else:
            self._model.update(H=H, f=f, A=A, bupper=up, blower=lo, sense=sense)
        if cap != self._max_iter:
            self._model.settings = {"iter_limit": cap, **(
                {} if s.step_budget_ms is None else {"time_limit": s.step_budget_ms * 1e-3})}
            self._max_iter = cap
        w, _fval, flag, info = self._model.solve()
        wall = time.perf_counter() - t0
        iters = int(info["iterations"])
        solved = flag in (_SOLVED, _SOFT_OPTIMAL)
        capped = flag in _AT_CAP
        if solved and iters <= s.iteration_cap:
            self._settled = True
        w = np.asarray(w)
        if solved and np.isfinite(w).all():
            U = w[: 2 * N]
            X = (e + G @ U).reshape(N, NX)
            self._lam_prev = np.asarray(info["lam"]).copy()
            out_U, slack = U.reshape(N, NU).copy(), w[2 * N :].copy()
        else:
            solved = False
            X = np.full((N, NX), np.nan)
            out_U, slack = np.full((N, NU), np.nan), np.full(N, np.nan)
        return QpSolution(X=X, U=out_U, slack=slack, solved=solved,
                          status=_STATUS.get(int(flag), f"daqp exit {flag}"),
                          iterations=iters, solve_s=float(info["solve_time"]), wall_s=wall,
                          capped=capped, usable=solved)

    def _shifted_sense(self) -> np.ndarray:
        """The working set to start from: the previous solve's active constraints moved one
        stage ahead (the last stage repeated), at the bound their multiplier's sign names."""
        sense = self._sense
        sense[:] = 0
        lam = self._lam_prev
        if lam is None:
            return sense
        N = self.N
        # DAQP signs a multiplier negative at an upper bound, positive at a lower one
        act = np.where(lam < 0, _ACTIVE | _UPPER, np.where(lam > 0, _ACTIVE, 0)).astype(np.int32)
        # blocks: inputs (N x 2), slacks (N), phi upper rows (N), phi lower rows (N)
        start = 0
        for width in (NU, 1, 1, 1):
            size = N * width
            blk = act[start : start + size]
            out = sense[start : start + size]
            out[:-width] = blk[width:]
            out[-width:] = blk[-width:]
            start += size
        return sense

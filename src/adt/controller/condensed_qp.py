"""The LTV-MPC's quadratic programme condensed onto its inputs and solved by an active set.

The same problem as :class:`adt.controller.qp.TrackingQp` (same cost, same constraints,
same :class:`~adt.controller.qp.QpSolution`), with the states eliminated through
``x_{k+1} = Ad_k x_k + Bd_k u_k + cd_k``: ``X = e + G U`` with ``G`` block lower
triangular (N x N blocks of 6 x 2). What is left has ``3 N`` variables (inputs and slacks,
simple bounds) and ``2 N`` rows (the soft articulation bound), dense and strictly convex,
solved by DAQP, a dual active-set solver: its solution is the optimum up to its
feasibility tolerance (1e-6) rather than an iterate stopped early, and it is warm-started
from the previous solve's active set moved one stage ahead, so a step costs a few
active-set changes rather than hundreds of ADMM iterations
(docs/decisions/0013-active-set-qp.md).

A solve stops at its cap (``MpcSettings.iteration_cap`` active-set iterations,
``cold_cap`` until a solve first converges within that); an active-set iterate short of
optimal is not a plan, so the MPC then falls back to its shifted previous plan.
"""

from __future__ import annotations

import time

import daqp
import numba
import numpy as np
from numpy.typing import NDArray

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

    def set_budget(self, max_iter: int, step_budget_ms: float | None,
                   cap_residual_factor: float) -> None:
        """A new budget for the next solves (``MpcSettings``'s ``osqp_max_iter``,
        ``step_budget_ms`` [ms] or None, ``cap_residual_factor``), validated like them."""
        self.settings = self.settings.with_budget(max_iter, step_budget_ms, cap_residual_factor)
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
        condense_into(np.ascontiguousarray(x0, dtype=np.float64),
                      np.ascontiguousarray(Ad, dtype=np.float64),
                      np.ascontiguousarray(Bd, dtype=np.float64),
                      np.ascontiguousarray(cd, dtype=np.float64),
                      np.ascontiguousarray(x_ref, dtype=np.float64),
                      np.ascontiguousarray(u_prev, dtype=np.float64), self._Q, self._Hu,
                      self._m2R, s.phi_max, G, e, self._H, self._f, self._A, self._up,
                      self._lo)
        cap = s.iteration_cap if self._settled else s.cold_cap
        if self._lam_prev is None:
            self._sense[:] = 0
        else:
            shift_working_set(self._lam_prev, self._sense, N)
        if self._model is None:
            self._model = daqp.Model()
            self._model.setup(self._H, self._f, self._A, self._up, self._lo, self._sense)
        else:
            self._model.update(H=self._H, f=self._f, A=self._A, bupper=self._up,
                               blower=self._lo, sense=self._sense)
        if cap != self._max_iter:
            self._model.settings = {"iter_limit": cap, "time_limit": (
                0.0 if s.step_budget_ms is None else s.step_budget_ms * 1e-3)}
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
            self._lam_prev = np.asarray(info["lam"], dtype=np.float64)
            out_U, slack = U.reshape(N, NU).copy(), w[2 * N :].copy()
        else:
            solved = False
            X = np.full((N, NX), np.nan)
            out_U, slack = np.full((N, NU), np.nan), np.full(N, np.nan)
        return QpSolution(X=X, U=out_U, slack=slack, solved=solved,
                          status=_STATUS.get(int(flag), f"daqp exit {flag}"),
                          iterations=iters, solve_s=float(info["solve_time"]), wall_s=wall,
                          capped=capped, usable=solved)


@numba.njit(cache=True)
def condense_into(  # pragma: no cover - compiled; tested against the sparse QP
    x0: FloatArray, Ad: FloatArray, Bd: FloatArray, cd: FloatArray, x_ref: FloatArray,
    u_prev: FloatArray, Q: FloatArray, Hu: FloatArray, m2R: FloatArray, phi_max: float,
    G: FloatArray, e: FloatArray, H: FloatArray, f: FloatArray, A: FloatArray,
    up: FloatArray, lo: FloatArray,
) -> None:
    """Fill the condensed QP in place: ``X = e + G U`` from x0 (6,), Ad (N, 6, 6), Bd (N, 6,
    2), cd (N, 6); the inputs' block of H (2 G' diag(Q) G + Hu) and of f (2 G' Q (e -
    x_ref) and the rate cost's -2 R u_prev on u_0); the articulation rows of A (phi's rows
    of G) and their bounds (phi_max [rad] less phi's offset). G's entries above its block
    diagonal stay as they are (zero)."""
    N = Ad.shape[0]
    nu = NU * N
    n = 3 * N
    for k in range(N):
        r = NX * k
        for i in range(NX):
            acc = cd[k, i]
            for j in range(NX):
                acc += Ad[k, i, j] * (x0[j] if k == 0 else e[r - NX + j])
            e[r + i] = acc
        for c in range(NU * k):
            for i in range(NX):
                acc = 0.0
                for j in range(NX):
                    acc += Ad[k, i, j] * G[r - NX + j, c]
                G[r + i, c] = acc
        for i in range(NX):
            for c in range(NU):
                G[r + i, NU * k + c] = Bd[k, i, c]
    for a in range(nu):
        first = NX * (a // NU)  # G's column a is zero above its stage
        acc = 0.0
        for row in range(first, NX * N):
            acc += Q[row] * G[row, a] * (e[row] - x_ref[row // NX, row % NX])
        f[a] = 2.0 * acc
        for b in range(a, nu):
            acc = 0.0
            for row in range(NX * (b // NU), NX * N):
                acc += Q[row] * G[row, a] * G[row, b]
            H[a, b] = 2.0 * acc + Hu[a, b]
            H[b, a] = H[a, b]
    for c in range(NU):
        f[c] += m2R[c] * u_prev[c]
    for k in range(N):
        row = NX * k + _PHI
        for c in range(nu):
            A[k, c] = G[row, c]
            A[N + k, c] = G[row, c]
        up[n + k] = phi_max - e[row]
        lo[n + N + k] = -phi_max - e[row]


@numba.njit(cache=True)
def shift_working_set(lam: FloatArray, sense: NDArray[np.int32],
                      N: int) -> None:  # pragma: no cover - compiled
    """The working set to start from, in place: the constraints active at the previous
    solve (multiplier ``lam`` nonzero: DAQP signs it negative at an upper bound) moved one
    stage ahead, the last stage repeated; blocks: inputs (N x 2), slacks (N), the phi rows'
    upper (N) and lower (N) halves."""
    start = 0
    for width in (NU, 1, 1, 1):
        size = N * width
        for i in range(size):
            src = i + width if i + width < size else i
            v = lam[start + src]
            sense[start + i] = (_ACTIVE | _UPPER) if v < 0.0 else (_ACTIVE if v > 0.0 else 0)
        start += size

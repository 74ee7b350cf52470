"""Sparse GP regression (SGPR, Titsias 2009) on inducing points, for a fleet's million rows.

With Kuu = Lu Lu^T, A = Lu^-1 Kuf / s and B = I + A A^T = LB LB^T (M x M), the posterior is
  mean(x) = m + k_u(x)^T w,            w = Lu^-T LB^-T LB^-1 A (y - m) / s,
  var(x)  = sf^2 - |Lu^-1 k_u|^2 + |LB^-1 Lu^-1 k_u|^2.
A A^T and A (y - m) are accumulated over row chunks, so memory is O(M * chunk), not O(M * N).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from adt.gp_training.covariance import se_ard
from adt.gp_training.exact import DTYPE, Hyper, cholesky
from adt.numeric import FloatArray


@dataclass(frozen=True)
class SparsePosterior:
    """weights (M,); var_neg = Lu^-1 (M, M); var_pos = LB^-1 Lu^-1 (M, M)."""

    weights: Tensor
    var_neg: Tensor
    var_pos: Tensor


def sgpr_posterior(
    x: FloatArray, y: FloatArray, inducing: FloatArray, hyper: Hyper, chunk_rows: int = 32_768
) -> SparsePosterior:
    """SGPR posterior from standardised inputs x (N, d), centred labels y (N,), inducing (M, d)."""
    ls = torch.as_tensor(hyper.length_scales, dtype=DTYPE)
    sf2 = torch.tensor(hyper.signal_variance, dtype=DTYPE)
    s = math.sqrt(hyper.noise_variance)
    z = torch.as_tensor(inducing, dtype=DTYPE)
    m = z.shape[0]
    Kuu = se_ard(z, z, ls, sf2) + 1e-8 * hyper.signal_variance * torch.eye(m, dtype=DTYPE)
    Lu, _ = cholesky(Kuu, "inducing-point kernel matrix")
    AAt = torch.zeros((m, m), dtype=DTYPE)
    Ay = torch.zeros(m, dtype=DTYPE)
    with torch.no_grad():
        for start in range(0, x.shape[0], chunk_rows):
            xc = torch.as_tensor(x[start:start + chunk_rows], dtype=DTYPE)
            yc = torch.as_tensor(y[start:start + chunk_rows], dtype=DTYPE)
            A = torch.linalg.solve_triangular(Lu, se_ard(z, xc, ls, sf2), upper=False) / s
            AAt.addmm_(A, A.T)
            Ay.add_(A @ yc / s)
            del A
    B = AAt + torch.eye(m, dtype=DTYPE)
    LB, _ = cholesky(B, "SGPR matrix I + A A^T")
    c = torch.linalg.solve_triangular(LB, Ay[:, None], upper=False)
    w = torch.linalg.solve_triangular(LB.T, c, upper=True)
    w = torch.linalg.solve_triangular(Lu.T, w, upper=True)[:, 0]
    eye = torch.eye(m, dtype=DTYPE)
    Lu_inv = torch.linalg.solve_triangular(Lu, eye, upper=False)
    var_pos = torch.linalg.solve_triangular(LB, Lu_inv, upper=False)
    return SparsePosterior(w, Lu_inv, var_pos)

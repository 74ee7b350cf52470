"""The ARD squared-exponential kernel in torch, float64.

k(a, b) = sigma_F^2 exp(-1/2 sum_j ((a_j - b_j) / l_j)^2), on standardised inputs.
"""

from __future__ import annotations

import torch
from torch import Tensor


def se_ard(a: Tensor, b: Tensor, length_scales: Tensor, signal_variance: Tensor) -> Tensor:
    """Kernel matrix (n, m) between ``a`` (n, d) and ``b`` (m, d); ``length_scales`` (d,).

    Computed in place from one matrix product (no autograd through it).
    """
    with torch.no_grad():
        sa, sb = a / length_scales, b / length_scales
        e = sa @ sb.T
        e.sub_(0.5 * (sa * sa).sum(-1)[:, None]).sub_(0.5 * (sb * sb).sum(-1)[None, :])
        e.clamp_max_(0.0).exp_()
        return e.mul_(signal_variance)

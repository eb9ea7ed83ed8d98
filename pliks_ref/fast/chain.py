r"""The temporal solver's chain in numba: block Thomas in time with the shared-shape border (CPU, float64, no autograd).

The same elimination as :func:`pliks_ref.temporal_chain._factor` and ``_chain_apply`` (derived there and in
:mod:`pliks_ref.temporal`), on the Jacobi-scaled blocks, in two kernels instead of a dozen torch operations per frame:

.. math::
    S_f = A_f - B_f S_{f-1}^{-1} B_f^\top,\quad \hat C_f = C_f - B_f S_{f-1}^{-1} \hat C_{f-1},\quad
    \hat D = D - \textstyle\sum_f \hat C_f^\top S_f^{-1} \hat C_f

(:math:`B_f` block diagonal, 3 x 3 blocks; :math:`S_f^{-1}` from a Cholesky factor and its triangular inverse), then the forward
recursion of the right-hand side, the Schur solve on the shape and the back substitution. :func:`chain_ops` gives the
pair ``(factor, apply)`` that :func:`pliks_ref.temporal_chain.chain_factor` takes in place of its torch twins (kernels:
:mod:`.chain_kernels`).
"""
from __future__ import annotations

import numpy as np
import torch

__all__ = ["chain_ops", "factor", "apply"]


def factor(A: torch.Tensor, Bb: torch.Tensor, C: torch.Tensor, D: torch.Tensor):
    """:func:`pliks_ref.temporal_chain._factor` in numba: the same ``(Sinv, Ch, LD, bad frames, info of LD)``."""
    from .chain_kernels import factor_kernel

    T, m, nb = C.shape
    Sinv, Ch = torch.empty(T, m, m, dtype=A.dtype), torch.empty(T, m, nb, dtype=A.dtype)
    Dh, bad = torch.empty(nb, nb, dtype=A.dtype), np.zeros(T, dtype=np.int64)
    np_ = lambda t: t.detach().contiguous().numpy()  # noqa: E731
    factor_kernel(np_(A), np_(Bb), np_(C), np_(D), Sinv.numpy(), Ch.numpy(), Dh.numpy(), bad)
    if bad.any():
        return Sinv, Ch, None, np.nonzero(bad)[0].tolist(), 0
    LD, info = torch.linalg.cholesky_ex(Dh)
    return Sinv, Ch, LD, [], int(info)


def apply(factors, Bb: torch.Tensor, r: torch.Tensor, rz: torch.Tensor):
    """:func:`pliks_ref.temporal_chain._chain_apply` in numba: ``(y [T, m], z [nb])``."""
    from .chain_kernels import apply_kernel

    Sinv, Ch, LD = factors[:3]
    y, z = torch.empty_like(r), torch.empty_like(rz)
    np_ = lambda t: t.detach().contiguous().numpy()  # noqa: E731
    apply_kernel(np_(Sinv), np_(Ch), np_(LD), np_(Bb), np_(r), np_(rz), y.numpy(), z.numpy())
    return y, z


def chain_ops(*tensors):
    """``(factor, apply)`` for :func:`pliks_ref.temporal_chain.chain_factor` when the fused kernels can run on
    ``tensors`` (numba importable, CPU, no gradient needed; :func:`pliks_ref.fast.solver.use_fused`), else None (the
    torch twins)."""
    from .solver import use_fused

    return (factor, apply) if use_fused(*tensors) else None

r"""The differentiable fast path: the fused solve of the normal equations, its gradient by implicit differentiation.

With gradients on, the algebraic rows' pass (:func:`pliks_ref.fast.solver._solve_ne_implicit`) solves in the numba
kernels as without them and then takes its one step of iterative refinement in torch, with autograd:

.. math::
    x = x_0 + N^{-1} r(\theta), \qquad r(\theta) = A(\theta)^\top \big(b(\theta) - A(\theta)\, x_0\big)

:math:`x_0` (the fused Cholesky solution) and :math:`N^{-1}` (the fused factor) are constants; :math:`r` is the
structured residual of :mod:`pliks_ref.fast.torch_moments` (one pass over the vertices: their linear-model positions
:math:`X_i(x_0)` and rows :math:`q_{ir}`) plus the regulariser rows'. Its value is the fused path's refinement step;
its gradient is that of the exact least-squares solution :math:`x^* = N^{-1} A^\top b`:

.. math::
    \frac{\partial x}{\partial \theta} = N^{-1}\Big(\frac{\partial (A^\top b)}{\partial \theta}
    - \frac{\partial N}{\partial \theta}\, x_0\Big) = \frac{\partial x^*}{\partial \theta} + O(x^* - x_0)

(implicit differentiation of :math:`N x^* = A^\top b`). Backward is one more pass over the vertices and one
solve with the same factor (:class:`_NormalSolve`), instead of autograd through the per-vertex moments
:math:`S_{jl}, V_j` and the factorisation. Only the algebraic rows take it: the reprojection objective's refinement
is a chord step, whose gradient is not that of the normal equations (it keeps the pure-torch path).
"""
from __future__ import annotations

import os
from dataclasses import replace

import torch

from ..checks import singular_error
from ..system import PER_BODY, SolveOptions, regulariser_rows

__all__ = ["FUSED_GRAD", "detached", "implicit_step"]

FUSED_GRAD = os.environ.get("PLIKS_FUSED_GRAD", "1") != "0"  # the differentiable fast path (module docstring)


class _NormalSolve(torch.autograd.Function):
    """``N^{-1} r [B, P]`` with the fused factor ``(L, d)`` (``fast.cholesky``), constant; ``N`` is symmetric, so the
    backward is the same solve of the incoming gradient."""

    @staticmethod
    def forward(ctx, r, L, d):
        from .cholesky import chol_resolve

        ctx.save_for_backward(L, d)
        y = torch.zeros_like(r)
        chol_resolve(L.numpy(), d.numpy(), r.detach().contiguous().numpy(), y.numpy())  # y += N^-1 r
        return y

    @staticmethod
    def backward(ctx, gy):
        from .cholesky import chol_resolve

        L, d = ctx.saved_tensors
        g = torch.zeros_like(gy)
        chol_resolve(L.numpy(), d.numpy(), gy.detach().contiguous().numpy(), g.numpy())
        return g, None, None


def detached(options: SolveOptions) -> SolveOptions:
    """``options`` with its tensors (weights, priors) detached."""
    return replace(options, **{f: v.detach() for f in PER_BODY if isinstance(v := getattr(options, f), torch.Tensor)})


def implicit_step(model, R, betas, x0, r, L, d, options: SolveOptions) -> torch.Tensor:
    r"""``x = x0 + N^{-1} r`` with the regulariser rows' share of the residual added to ``r`` (module docstring).

    Args: ``R [B, 24, 3, 3]``, ``betas [B, nb]`` the linearisation (may require grad); ``x0 [B, P]`` the fused
    solution (constant); ``r [B, P]`` the image rows' :math:`A^\top (b - A x_0)`, with autograd; ``L``, ``d`` the fused
    factor; ``options``: the pass's weights and priors (every regulariser row dense, the joint rows too).
    Returns ``x [B, P]``.
    """
    Ar, br = regulariser_rows(model, R, betas, r.shape[-1], options=options)
    if Ar is not None:
        r = r + (Ar.transpose(1, 2) @ (br - (Ar @ x0[..., None])[..., 0])[..., None])[..., 0]
    x = x0 + _NormalSolve.apply(r, L, d)
    if not torch.isfinite(x).all():
        raise singular_error((~torch.isfinite(x)).any(-1).nonzero().flatten().tolist())
    return x

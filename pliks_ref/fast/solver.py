r"""Structured PLIKS: the normal equations :math:`A^\top A\,x = A^\top b` without ever building ``A``.

Each vertex's two DLT rows (module :mod:`pliks_ref.pliks`) touch only the :math:`\omega_j, t_j` of
its few skinning joints (SMPL: 1.9 on average) and :math:`\delta\beta`. With
:math:`q_{ir}` the weighted rows :math:`w_i(\hat K_r - u_{ir} e_3)`, :math:`h_i = [\tilde x_i; 1]`
and :math:`\varphi_{ir} = q_{ir} \otimes h_i \in \mathbb R^{12}`, the row entries are

.. math::
    (\omega_j, t_j):\ \mathcal W_{ij}\, T_j \varphi_{ir}, \qquad \delta\beta:\ q_{ir}^\top G_i, \qquad
    b_{ir} = -q_{ir}^\top c_i, \qquad G_i = \textstyle\sum_j \mathcal W_{ij}\tilde R_j \mathbf B_i,\
    c_i = \textstyle\sum_j \mathcal W_{ij}\tilde R_j \tilde x_i

where the 6x12 map :math:`T_j` depends on :math:`\tilde R_j` only: :math:`T_j[a, (c, e)] =
\sum_b \epsilon_{abc} \tilde R_{j,be}` (:math:`e < 3`; :math:`(R x)\times q`) for the :math:`\omega`
rows and :math:`\delta_{ac}[e = 3]` for the :math:`t` rows. So :math:`A^\top A = \sum_i M_i^\top Q_i M_i`
(:math:`M_i` the vertex's 3xP block, :math:`Q_i = \sum_r q_{ir} q_{ir}^\top`) reduces to
per-vertex **moments**, summed over vertices with the (constant) skinning weights:

.. math::
    S_{jl} = \sum_i \mathcal W_{ij}\mathcal W_{il}\, Q_i \otimes h_i h_i^\top,\quad
    V_j = \sum_i \mathcal W_{ij}\, (Q_i G_i) \otimes h_i,\quad
    U_j = \sum_i \mathcal W_{ij}\, (Q_i c_i) \otimes h_i,\quad
    \beta\beta = \sum_i G_i^\top Q_i G_i,\quad u_\beta = \sum_i G_i^\top Q_i c_i

and then :math:`N_{(\omega t)_j,(\omega t)_l} = T_j S_{jl} T_l^\top`, :math:`N_{(\omega t)_j,\beta} =
T_j V_j`, :math:`N_{\beta\beta} = \beta\beta`, :math:`A^\top b = -[T_j U_j;\ u_\beta]` (only the
joint pairs that share a vertex: 90 on SMPL). The regulariser rows are appended as in
:func:`~pliks_ref.pliks.build_system` (they are few). Per fit that is ~6.6 M multiply-adds
instead of ~330 MFLOP for the dense :math:`A^\top A`.

Two implementations of the moments, same numbers: a pure-torch one (:mod:`pliks_ref.fast.torch_moments`: sparse
matmuls over the vertices, chunked over the batch; differentiable, CPU and CUDA) and a fused numba kernel (one loop
over the vertices per batch element, everything in cache; CPU, no autograd), used when numba is importable, the
tensors are on the CPU and no gradient is needed (``PLIKS_FUSED=0`` or ``pliks_ref.fast.solver.FUSED = False`` turns
it off). The fused path factorises in numba too (:mod:`pliks_ref.fast.cholesky`) and splits batches of
:data:`SPLIT_MIN` or more bodies over numba's threads, every part single-threaded end to end
(:mod:`pliks_ref.fast.split`). :func:`solve_structured` is :func:`~pliks_ref.pliks.solve`'s ``method="structured"``
(the default).
"""
from __future__ import annotations

import os
from dataclasses import replace

import torch

from ..are import world_to_relative
from ..rotations import matrix_to_axis_angle, skew
from ..checks import BehindCameraError, singular_error
from ..reprojection import CHORD_FLOOR, chord_limit, needs_start, raw_weights
from ..system import (J, PliksResult, SolveOptions, blocks_residual, cast_inputs, few_threads, one_torch_thread,
                      positive, regulariser_rows, unpack)
from . import split as _split
from . import implicit, warmup
from .implicit import detached, implicit_step
from .plan import _ident, _np, _plan, _xg, buffer
from .posing import _pose, pose_report, relative_pose
from .reproj import add_joint_rows, chord_points, gauss_newton_inputs, joint_chord_residual, rotate, start_rows
from .torch_moments import _linear_verts, _moments_torch, _rhs_moments_torch, _vertex_terms

__all__ = ["normal_equations", "solve_normal_equations", "image_residual", "solve_structured", "FUSED"]

FUSED = os.environ.get("PLIKS_FUSED", "1") != "0"  # use the numba kernels when possible
VB_BUDGET = 1 << 16  # pure-torch path: batch x vertices per chunk (~2.4 kB of temporaries each)
BATCH_CHUNK = 256  # solve_structured: bodies per chunk (bounds N, L and the posed meshes), pure torch
FUSED_CHUNK = 64  # the same, fused path: a chunk's per-body arrays stay in cache (batch 1024: ~15 % more fits/s)
Y_REUSED = 32 << 20  # bytes: above this (glibc's largest reused block) the refinement kernel sums u_beta itself
# instead of writing Y for one GEMM: T = 1,000 frames 0.95-1.17 s against 1.13-1.19 s and 150 MB less; at batch 64
# the GEMM is faster (0.30 against 0.34-0.38 ms/fit on one thread: the kernel reads B's 1.6 MB once per body)
SPLIT_MIN = 8  # fused path: batches of at least this many bodies are split over numba's threads (pliks_ref.fast.split)
_I3 = torch.tensor([[0, 1, 2], [1, 3, 4], [2, 4, 5]])  # 3x3 symmetric -> 6 unique
_I4 = torch.tensor([[0, 1, 2, 3], [1, 4, 5, 6], [2, 5, 7, 8], [3, 6, 8, 9]])  # 4x4 -> 10 unique
# ---------------------------------------------------------------- moments, numba
_KERNELS = None


def _kernels():
    """Compile (once; cached on disk by numba) and return the fused kernels, or None without numba."""
    global _KERNELS
    if _KERNELS is None:
        try:
            from . import numba_kernels as m
            _KERNELS = m
        except ImportError:
            _KERNELS = False
    return _KERNELS or None


def _fused_available(*tensors) -> bool:
    """Whether the numba kernels can run on these tensors: ``FUSED``, all on the CPU, numba importable, and the
    kernels compiled (or compiling in the background: :mod:`pliks_ref.fast.warmup`)."""
    if not FUSED or any(t.device.type != "cpu" for t in tensors if t is not None):
        return False
    return _kernels() is not None and warmup.ready()


def use_fused(*tensors) -> bool:
    """The fully fused path: :func:`_fused_available` and no tensor needs a gradient."""
    if torch.is_grad_enabled() and any(t.requires_grad for t in tensors if t is not None):
        return False
    return _fused_available(*tensors)


def _use_fused_solve(options: SolveOptions, *tensors) -> bool:
    """With gradients on, whether the algebraic rows' pass solves in numba and refines in torch
    (:mod:`pliks_ref.fast.implicit`; ``PLIKS_FUSED_GRAD=0`` or ``implicit.FUSED_GRAD = False`` turns it off)."""
    return implicit.FUSED_GRAD and options.objective == "algebraic" and _fused_available(*tensors)


def _moments(plan, uv, K, R, beta, w, fused: bool, xg=None, D=None):
    """Moments (see :func:`_moments_torch`), fused or in batch chunks of pure torch (``xg``: ``_xg(plan, beta)``;
    ``D``: the right-hand side's shifted points of the reprojection objective, ``[B, 3, n]`` group order when fused,
    else ``[B, n, 3]``; fused with ``D``, ``uv`` and ``w`` come in group order too, as
    :func:`~pliks_ref.fast.reproj.gauss_newton_inputs` gives them)."""
    B, n = uv.shape[:2]
    nb = plan.sd.shape[-1]
    if fused:
        z = lambda *s: buffer(*s, dtype=uv.dtype, zero=True)  # noqa: E731
        out = S, VU, BB, ub = z(B, len(plan.pj), 60), z(B, J, 4, 3 * nb + 3), z(B, nb, nb), z(B, nb)
        w_ = torch.zeros(B, 0, dtype=uv.dtype) if w is None else w  # [B, 0]: all ones
        gr = plan.groups
        xg = _xg(plan, beta, shared=True) if xg is None else xg
        D_ = torch.zeros(B, 0, 0, dtype=uv.dtype) if D is None else D  # [B, 3, n] group order; [B, 0, 0]: none
        gr = gr if D is None else gr[:2] + (_ident(n),) + gr[3:]  # with D, uv and w in group order too
        _kernels().moments(_np(xg), *gr[1:], _np(uv), _np(w_), _np(K), _np(R), _np(D_), *(o.numpy() for o in out))
        V = buffer(B, J, 3, 4, nb, dtype=uv.dtype).copy_(VU[..., :3 * nb].reshape(B, J, 4, 3, nb).transpose(2, 3))
        U = buffer(B, J, 3, 4, dtype=uv.dtype).copy_(VU[..., 3 * nb:].transpose(2, 3))  # V [B, 24, 3, 4, nb], U
        return S, V, BB, U, ub
    bc = max(1, VB_BUDGET // max(n, 1))
    parts = [_moments_torch(plan, uv[s:s + bc], K[s:s + bc], R[s:s + bc], beta[s:s + bc],
                            None if w is None else w[s:s + bc], None if D is None else D[s:s + bc])
             for s in range(0, B, bc)]
    return [torch.cat(p) for p in zip(*parts)]


def _refine_moments(plan, uv, K, R, beta, w, x_sol, fused: bool, *, xg=None, D=None, Rx=None):
    """``(U, u_beta)`` of the linear-model vertices :math:`X_i(x)` of a solution ``x [B, P]`` (``xg``: see _moments),
    or, with ``D`` (the reprojection objective, layout as in :func:`_moments`), of its chord points
    :func:`~pliks_ref.fast.reproj.chord_points`: the refinement is then a chord step on the pixel error."""
    B, n = uv.shape[:2]
    nb = plan.sd.shape[-1]
    omega, dbeta, t = unpack(x_sol, nb)
    if D is None:  # the linear model of Eq. 6: (I + [w]x) R on the template, R on the shape offsets
        Rx, Rs = R + skew(omega) @ R, R
    else:  # the chord step: the exact rotations on both (``Rx``, from the caller)
        Rs = Rx
    if fused:
        in_place = B * 3 * n * uv.element_size() > Y_REUSED  # u_beta summed in the kernel, no Y
        U, Y = torch.zeros(B, J, 3, 4, dtype=uv.dtype), buffer(*((B, 0, 0) if in_place else (B, 3, n)), dtype=uv.dtype)
        ub = buffer(B, nb if in_place else 0, dtype=uv.dtype)
        w_ = torch.zeros(B, 0, dtype=uv.dtype) if w is None else w  # [B, 0]: all ones
        gr = plan.groups
        D_ = torch.zeros(B, 0, 0, dtype=uv.dtype) if D is None else D  # [B, 3, n] group order; [B, 0, 0]: none
        xg = _xg(plan, beta, shared=True) if xg is None else xg
        order = gr[2] if D is None else _ident(n)  # with D, uv and w in group order too (see _moments)
        sdb = _xg(plan, dbeta, template=False, shared=True)  # B_i dbeta
        _kernels().refine(_np(xg), _np(sdb), order, gr[3], gr[4], gr[5], gr[10], gr[11], _np(uv), _np(w_), _np(K),
                          _np(R), _np(Rx), _np(Rs), _np(t), _np(D_), U.numpy(), Y.numpy(), gr[1], ub.numpy())
        return U, ub if in_place else Y.view(B, 3 * n) @ plan.xg[1].T  # u_beta [B, nb] = sum_i B_i^T y_i
    bc = max(1, VB_BUDGET // max(n, 1))
    parts = []
    for s in range(0, B, bc):
        sl = slice(s, s + bc)
        x, h, Q, Rb = _vertex_terms(plan, uv[sl], K[sl], R[sl], beta[sl], None if w is None else w[sl])
        X = _linear_verts(plan, x, Rx[sl], Rs[sl], dbeta[sl], t[sl])
        if D is not None:  # the chord step: X_i(x) carried along its ray to the current depth, then shifted
            X = chord_points(X, D[sl].transpose(0, 1))  # [n, b, 3]
        parts.append(_rhs_moments_torch(plan, Q, h, Rb, X))
    return [torch.cat(p) for p in zip(*parts)]


# ---------------------------------------------------------------- assembly from moments
def _tmaps(R: torch.Tensor) -> torch.Tensor:
    """``T [B, 24, 6, 3, 4]``: row entries of (omega_j, t_j) as linear maps of :math:`\\varphi = q \\otimes h`."""
    eps = torch.zeros(3, 3, 3, dtype=R.dtype, device=R.device)
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    T = R.new_zeros(*R.shape[:2], 6, 3, 4)
    T[..., :3, :, :3] = torch.einsum("abc,njbe->njace", eps, R)  # ((R x) x q)_a = eps_abc R_be x_e q_c
    T[..., 3:, :, 3] = torch.eye(3, dtype=R.dtype, device=R.device)  # t rows: q_a (times h_3 = 1)
    return T


def _rhs_public(T, U, ub):
    """``A^T b [B, P]`` in the public order ``[omega (72), dbeta, t (72)]`` from ``U`` and ``u_beta``."""
    B = U.shape[0]
    r = -torch.einsum("bjxce,bjce->bjx", T, U)  # [B, 24, 6]: -T_j U_j
    return torch.cat([r[..., :3].reshape(B, 3 * J), -ub, r[..., 3:].reshape(B, 3 * J)], 1)


def _rhs(R, U, ub, fused: bool):
    """:func:`_rhs_public` at the rotations ``R``: the numba kernel (``fused``, nothing needs a gradient) or torch."""
    if not fused:
        return _rhs_public(_tmaps(R), U, ub)
    rhs = torch.empty(U.shape[0], 6 * J + ub.shape[1], dtype=U.dtype)
    _kernels().rhs_public(_np(R), _np(U), _np(ub), rhs.numpy())
    return rhs


_IDX144 = (_I3[:, None, :, None] * 10 + _I4[None, :, None, :]).flatten()  # (c, e, c', e') -> unique index


def _assemble(plan, moments, R, fused: bool):
    """``(N [B, P, P], rhs [B, P])`` (image rows only) from the moments, in the public unknown order."""
    S, V, BB, U, ub = moments
    B, nb = BB.shape[:2]
    if fused:
        N, rhs = buffer(B, 6 * J + nb, 6 * J + nb, dtype=BB.dtype), torch.empty(B, 6 * J + nb, dtype=BB.dtype)
        _kernels().assemble(S.numpy(), V.numpy(), BB.numpy(), U.numpy(), ub.numpy(), _np(R), plan.pj.numpy(),
                            plan.pl.numpy(), _I3.numpy(), _I4.numpy(), N.numpy(), rhs.numpy())
        return N, rhs
    T = _tmaps(R)  # [B, 24, 6, 3, 4]
    npair = len(plan.pj)
    Sf = S.reshape(B * npair, 60).index_select(1, _IDX144.to(R.device)).view(B, npair, 12, 12)  # S_jl, 12 x 12
    Tj, Tl = T.flatten(3).index_select(1, plan.pj), T.flatten(3).index_select(1, plan.pl)  # [B, np, 6, 12]
    blk = Tj @ Sf @ Tl.transpose(-1, -2)  # [B, np, 6, 6]: T_j S_jl T_l^T
    Njt = R.new_zeros(B, J, J, 6, 6)
    Njt[:, plan.pj, plan.pl] = blk
    off = plan.pj != plan.pl
    Njt[:, plan.pl[off], plan.pj[off]] = blk[:, off].transpose(-1, -2)
    # [B, j, l, (kind, a), (kind', a')] -> [B, kind, (j, a), kind', (l, a')]; kind 0 = omega, 1 = t
    J4 = Njt.view(B, J, J, 2, 3, 2, 3).permute(0, 3, 1, 4, 5, 2, 6).reshape(B, 2, 3 * J, 2, 3 * J)
    Cr = torch.einsum("bjxce,bjcel->bjxl", T, V).view(B, J, 2, 3, nb).transpose(1, 2).reshape(B, 2, 3 * J, nb)
    N = torch.cat([torch.cat([J4[:, 0, :, 0], Cr[:, 0], J4[:, 0, :, 1]], 2),
                   torch.cat([Cr[:, 0].transpose(1, 2), BB, Cr[:, 1].transpose(1, 2)], 2),
                   torch.cat([J4[:, 1, :, 0], Cr[:, 1], J4[:, 1, :, 1]], 2)], 1)  # [B, P, P]
    return N, _rhs_public(T, U, ub)


def normal_equations(model, uv, K, R_world, betas=None, w=None, vertex_ids=None, linear_model="blended", w_beta=0.0,
                     beta_prior=None, w_pose=0.0, depth_prior=None, w_depth=0.0, depth_target="joint",
                     fused: bool | None = None, w_joint=0.0) -> tuple[torch.Tensor, torch.Tensor]:
    r"""``(A^T A [B, P, P], A^T b [B, P])`` of :func:`~pliks_ref.pliks.build_system` (same arguments), structured.

    ``fused``: None = the numba kernel when possible (module docstring), False = pure torch.
    """
    options = SolveOptions(objective="algebraic", weight_units="raw", linear_model=linear_model, w_beta=w_beta,
                           beta_prior=beta_prior, w_pose=w_pose, depth_prior=depth_prior, w_depth=w_depth,
                           depth_target=depth_target, w_joint=w_joint)
    betas, K, R, plan, fz = _prepare(model, uv, K, R_world, betas, w, vertex_ids=vertex_ids,
                                     linear_model=linear_model, fused=fused)
    N, rhs, _, _ = _system(model, plan, uv, K, R, betas, w, options=options, fz=fz)
    return N, rhs


def solve_normal_equations(model, uv, K, R_world, betas=None, w=None, vertex_ids=None, linear_model="blended",
                           w_beta=0.0, beta_prior=None, w_pose=0.0, depth_prior=None, w_depth=0.0,
                           depth_target="joint", fused: bool | None = None, w_joint=0.0) -> torch.Tensor:
    r"""The least-squares solution ``x [B, P]`` of :func:`~pliks_ref.pliks.build_system`'s system, structured.

    Same algorithm as :func:`~pliks_ref.pliks.solve_least_squares` ``"cholesky"``: Jacobi-scaled
    Cholesky of :math:`A^\top A`, then one step of iterative refinement with the exact residual
    :math:`A^\top(b - A x) = -\sum_i M_i^\top Q_i X_i(x)` (the linear model's vertices at ``x``;
    no ``A`` either). Raises ``ValueError`` for rank-deficient systems (names the batch elements).
    """
    options = SolveOptions(objective="algebraic", weight_units="raw", linear_model=linear_model, w_beta=w_beta,
                           beta_prior=beta_prior, w_pose=w_pose, depth_prior=depth_prior, w_depth=w_depth,
                           depth_target=depth_target, w_joint=w_joint)
    betas, K, R, plan, fz = _prepare(model, uv, K, R_world, betas, w, vertex_ids=vertex_ids,
                                     linear_model=linear_model, fused=fused)
    with one_torch_thread(fz):
        return _solve_ne(model, plan, uv, K, R, betas, w, options=options, fz=fz)


def image_residual(model, uv, K, R_world, x, betas=None, w=None, vertex_ids=None, linear_model="blended",
                   fused: bool | None = None) -> torch.Tensor:
    r"""The image rows' residual :math:`A^\top (b - A x) = -\sum_i M_i^\top Q_i X_i(x)` ``[B, P]`` of ``x [B, P]``.

    Formed per vertex from the linear model's vertices :math:`X_i(x)` (Eq. 6; the refinement of
    :func:`solve_normal_equations`), never as :math:`A^\top b - N x` (which cancels digits). Same arguments as
    :func:`normal_equations`; ``fused``: None = the numba kernel when no input needs a gradient, False = pure torch.
    """
    betas, K, R, plan, fz = _prepare(model, uv, K, R_world, betas, w, vertex_ids=vertex_ids,
                                     linear_model=linear_model, fused=fused)
    fz = fz and not (torch.is_grad_enabled() and x.requires_grad)
    with one_torch_thread(fz):
        U, ub = _refine_moments(plan, uv, K, R, betas, w, x.to(uv.dtype), fz)
        return _rhs(R, U, ub, fz)


def _prepare(model, uv, K, R_world, betas, w, *, vertex_ids, linear_model: str, fused):
    """Cast the inputs to ``uv``'s dtype, build the vertex plan, decide fused vs pure torch."""
    dtype = uv.dtype
    B = uv.shape[0]
    betas = torch.zeros(B, model.num_betas, dtype=dtype, device=uv.device) if betas is None else betas.to(dtype)
    K, R = K.to(dtype), R_world.to(dtype)
    plan = _plan(model, vertex_ids, linear_model, dtype)
    return betas, K, R, plan, (use_fused(uv, K, R, betas, w) if fused is None else fused)


def _system(model, plan, uv, K, R, betas, w, *, options: SolveOptions, fz: bool, xg=None, D=None):
    """``(N = A^T A, rhs = A^T b, Ar, br)``: structured image rows plus the (dense, few) regulariser rows ``Ar, br``
    of ``options`` (:class:`~pliks_ref.system.SolveOptions`); ``fz``: the numba kernels; ``xg``: :func:`_xg`;
    ``D``: the right-hand side's shifted points (the reprojection objective, :func:`_solve_ne`)."""
    N, rhs = _assemble(plan, _moments(plan, uv, K, R, betas, w, fz, xg=xg, D=D), R, fz)
    joint = positive(options.w_joint)  # the joint rows as compact blocks (system.joint_normal), the rest dense
    Ar, br = regulariser_rows(model, R, betas, rhs.shape[-1], options=replace(options, w_joint=0.0) if joint
                              else options)  # pliks.build_system's rows, or None
    if Ar is not None:
        N = N + Ar.transpose(1, 2) @ Ar
        rhs = rhs + (Ar.transpose(1, 2) @ br[..., None])[..., 0]
    if joint:
        N, rhs, blocks = add_joint_rows(model, R, betas, options.w_joint, N, rhs, fz)
        Ar = (Ar, br, blocks)  # what _refine_solve needs of the regulariser rows
    return N, rhs, Ar, br


def _factor_solve(N: torch.Tensor, rhs: torch.Tensor, fz: bool):
    r"""Jacobi-scaled Cholesky of the normal equations and :math:`x = N^{-1} rhs`; the factor is kept for refinement.

    With :math:`D = \mathrm{diag}(N)^{1/2}`: :math:`L L^\top = D^{-1} N D^{-1}`, :math:`x = D^{-1} (L L^\top)^{-1}
    D^{-1} rhs`; numba (``fz``: the batch's factorisations spread over the threads) or torch.

    Args:
        N: ``[B, P, P]``; rhs: ``[B, P]``; fz: the numba kernels.

    Returns:
        ``(x [B, P], L, d [B, P])`` for :func:`_refine_solve`. Raises the rank-deficiency error naming the elements.
    """
    d2 = torch.diagonal(N, dim1=-2, dim2=-1)  # [B, P]
    if (d2 <= 0).any():
        raise singular_error((d2 <= 0).any(-1).nonzero().flatten().tolist())
    if fz:
        kn = _kernels()
        B, P = rhs.shape
        L, d = buffer(B, kn.padded(P), kn.padded(P), dtype=N.dtype), torch.empty(B, P, dtype=N.dtype)
        x, info = torch.empty(B, P, dtype=N.dtype), torch.empty(B, dtype=torch.int64)
        kn.chol_solve(_np(N), _np(rhs), L.numpy(), d.numpy(), x.numpy(), info.numpy())
    else:
        d = d2.sqrt()
        with few_threads(N):
            L, info = torch.linalg.cholesky_ex(N / (d[:, :, None] * d[:, None, :]))
    if (info != 0).any():
        raise singular_error((info != 0).nonzero().flatten().tolist())
    if not fz:
        with few_threads(N):
            x = torch.cholesky_solve((rhs / d)[..., None], L)[..., 0] / d
    return x, L, d


def _refine_solve(x: torch.Tensor, L: torch.Tensor, d: torch.Tensor, r: torch.Tensor, fz: bool,
                  Ar: torch.Tensor | None = None, br: torch.Tensor | None = None) -> torch.Tensor:
    """One step of iterative refinement, ``x + N^-1 r`` with :func:`_factor_solve`'s factor. ``r [B, P]``: the image
    rows' ``A^T (b - A x)``; the regulariser rows add theirs (dense ``Ar [B, R, P]``, ``br [B, R]``, or None)."""
    if isinstance(Ar, tuple):  # (dense rows or None, their b, the joint blocks or None: in r): _system, joint rows
        Ar, br, blocks = Ar
        r = r if blocks is None else r + blocks_residual(blocks, x)
    if Ar is not None:
        r = r + (Ar.transpose(1, 2) @ (br - (Ar @ x[..., None])[..., 0])[..., None])[..., 0]
    if fz:
        _kernels().chol_resolve(L.numpy(), d.numpy(), _np(r), x.numpy())  # x += N^-1 r, in place
    else:
        with few_threads(x):
            x = x + torch.cholesky_solve((r / d)[..., None], L)[..., 0] / d
    if not torch.isfinite(x).all():
        raise singular_error((~torch.isfinite(x)).any(-1).nonzero().flatten().tolist())
    return x


def _solve_ne(model, plan, uv, K, R, betas, w, *, options: SolveOptions, fz: bool, D=None, xg=None, fs=False):
    """One pass's solution ``x [B, P]``: :func:`_system`, :func:`_factor_solve`, one step of :func:`_refine_solve`.

    ``D`` (the reprojection objective, :func:`pliks_ref.fast.reproj.gauss_newton_inputs`; ``uv``, ``w`` then
    the model's projection and the Gauss-Newton weights): the image rows' right-hand side is that of the points
    :math:`c_i + D_i`, in the same moments; the refinement is a chord step, its residual the pixel error of the
    model at ``x`` with the exact rotations (:func:`~pliks_ref.reprojection.chord_verts`,
    :func:`~pliks_ref.fast.reproj.chord_points`) and the joint rows' exact gaps, capped by ``chord_limit``: it corrects
    the step's linearisations of the rotations and the projection as well as the factor's rounding. ``fs`` (with
    gradients, not ``fz``; the algebraic rows only, no ``D``): solved in numba, refined in torch
    (:mod:`pliks_ref.fast.implicit`)."""
    if fs:
        return _solve_ne_implicit(model, plan, uv, K, R, betas, w, options=options)
    if fz and xg is None:  # the shaped vertices, shared by the moments and the refinement (given: the start's)
        xg = _xg(plan, betas)
    N, rhs, Ar, br = _system(model, plan, uv, K, R, betas, w, options=options, fz=fz, xg=xg, D=D)
    x, L, d = _factor_solve(N, rhs, fz)
    Rx = None if D is None else rotate(R, unpack(x, betas.shape[-1])[0], fz)  # the chord step's rotations
    U, ub = _refine_moments(plan, uv, K, R, betas, w, x, fz, xg=xg, D=D, Rx=Rx)  # A^T (b - A x), image rows
    r = _rhs(R, U, ub, fz)
    if D is None:
        return _refine_solve(x, L, d, r, fz, Ar, br)
    if isinstance(Ar, tuple):  # the chord step's joint rows: their gaps at the exact rotations
        r = r + joint_chord_residual(model, R, Rx, betas, x, Ar[2], options.w_joint, fz)
        Ar = (Ar[0], Ar[1], None)
    x0 = x.clone()
    x1 = _refine_solve(x, L, d, r, fz, Ar, br)
    if fz and options.chord_limit > 0:  # the safeguard in place, in numba (a per-call cost at batch 1)
        from . import gn_kernels
        gn_kernels.chord_limit(x0.numpy(), x1.numpy(), 3 * J, float(options.chord_limit), CHORD_FLOOR)
        return x1
    return chord_limit(x0, x1, options.chord_limit)


def _solve_ne_implicit(model, plan, uv, K, R, betas, w, *, options: SolveOptions):
    """:func:`_solve_ne` of the algebraic rows with gradients: fused on detached inputs, then the refinement in torch,
    with autograd, through the same factor (:mod:`pliks_ref.fast.implicit`: the gradient of the exact solution)."""
    dt = lambda t: None if t is None else t.detach()  # noqa: E731
    with torch.no_grad():
        uv0, K0, R0, b0, w0 = (dt(t) for t in (uv, K, R, betas, w))
        N, rhs, _, _ = _system(model, plan, uv0, K0, R0, b0, w0, options=detached(options), fz=True, xg=_xg(plan, b0))
        x0, L, d = _factor_solve(N, rhs, True)
    U, ub = _refine_moments(plan, uv, K, R, betas, w, x0, False)  # A^T (b - A x0), image rows, with autograd
    return implicit_step(model, R, betas, x0, _rhs_public(_tmaps(R), U, ub), L, d, options)


# ---------------------------------------------------------------- the solver
def solve_structured(model, uv, K, R_init, w=None, betas_init=None, *, vertex_ids=None,
                     options: SolveOptions | None = None, verts_out=None) -> PliksResult:
    """:func:`~pliks_ref.pliks.solve` with ``method="structured"`` (inputs already validated there; same arguments).

    ``uv [B, n, 2]``, ``K [B, 3, 3]``, ``R_init [B, 24, 3, 3]``, ``w [B, n]``, ``betas_init [B, nb]``, ``vertex_ids
    [n]`` as there; ``options``: its :class:`~pliks_ref.system.SolveOptions` (None: the defaults). Returns the
    :class:`~pliks_ref.system.PliksResult`; the batch is processed in chunks of :data:`BATCH_CHUNK` bodies
    (:data:`FUSED_CHUNK` on the fused path, every chunk posing its bodies into one preallocated ``verts``, or into
    ``verts_out``, so that no copy joins them).
    """
    o = SolveOptions() if options is None else options
    B = uv.shape[0]
    fz = use_fused(uv, K, R_init, w, betas_init, *o.tensors())
    chunk = FUSED_CHUNK if fz else BATCH_CHUNK
    if fz and verts_out is None and o.solve_dtype == uv.dtype:
        verts_out = buffer(B, model.num_verts, 3, dtype=uv.dtype)  # written in place by every chunk and part
    if B > chunk:
        parts = []
        for s in range(0, B, chunk):
            sl = slice(s, s + chunk)
            uv_s, K_s, R_s, w_s, b_s = (_split.cut(a, sl) for a in (uv, K, R_init, w, betas_init))
            parts.append(solve_structured(model, uv_s, K_s, R_s, w_s, b_s, vertex_ids=vertex_ids, options=o.rows(sl),
                                          verts_out=_split.cut(verts_out, sl)))
        return _split.cat(parts)
    uv_, K_, R, w_, beta0, oc = cast_inputs(o.solve_dtype, model.num_betas, uv=uv, K=K, R_init=R_init, w=w,
                                            betas_init=betas_init, options=o)
    inputs = dict(uv=uv_, K=K_, R=R, w=w_, beta0=beta0, verts_out=verts_out)  # per body: cut by split.solve_split
    fs = not fz and _use_fused_solve(o, uv, K, R_init, w, betas_init, *o.tensors())
    rest = dict(vertex_ids=vertex_ids, options=oc, fz=fz, fs=fs, out_dtype=uv.dtype)
    with one_torch_thread(fz):
        if fz and B >= SPLIT_MIN and _split.split_workers() > 1:
            plan = _plan(model, vertex_ids, oc.linear_model, uv_.dtype)  # build (or find) the plans and their GEMM
            _xg(plan, beta0[:1])  # operands once, here, not concurrently in the parts
            _plan(model, None, "blended", uv_.dtype, weights="full")
            out = _split.solve_split(_solve_loop, model, inputs, rest)
            if out is not None:
                return out
        return _solve_loop(model, **inputs, **rest)


def _solve_loop(model, uv, K, R, w, beta0, *, vertex_ids, options: SolveOptions, fz: bool, out_dtype, fs=False,
                verts_out=None):
    """The Gauss-Newton passes of :func:`solve_structured`: ``uv, K, R, w, beta0`` and the ``options``' priors in the
    solve dtype (:func:`~pliks_ref.system.cast_inputs`); ``fz``: the numba kernels; ``fs``: the differentiable fused
    solve (:func:`_solve_ne`); ``out_dtype``: the result's; ``verts_out``: where the fused posing writes ``verts``."""
    o, nb, dt = options, model.num_betas, uv.dtype
    idx = slice(None) if vertex_ids is None else vertex_ids
    plan = _plan(model, vertex_ids, o.linear_model, dt)
    wsum = None if w is None else w.sum(-1)
    betas, residuals = beta0, []
    n = uv.shape[1]
    Xv = gn = None  # the current vertices; the first pass's Gauss-Newton inputs
    start = needs_start(o)
    # the first pass's shaped vertices (it linearises at betas_init); one row for the batch when betas_init is (and
    # the algebraic rows' kernels are the only readers: the start and the reprojection rows pose every body's own)
    xg = _xg(plan, beta0, shared=not start and o.objective == "algebraic") if fz else None
    if start:  # the first pass's current model: R_init, betas_init, a rigid translation
        gn = start_rows(model, plan, R, beta0, vertex_ids, uv, K, w, fz, xg=xg,
                        skin_groups=o.linear_model == "blended")
        if o.objective == "algebraic":  # only its mean depth (the regularisers' image units)
            gn = (None, None, None, gn[3])
    for _ in range(o.iters):
        b_lin = betas if o.linearize == "current" else beta0
        if o.objective == "reprojection":  # rows at the model's projection, the pixel residual on the right
            uv_hat, w_gn, D, z_ref = gauss_newton_inputs(Xv, uv, K, w, fz, plan.groups[2]) if gn is None else gn
            oo = raw_weights(o, w, K, z_ref, n)  # weights in image units
            x = _solve_ne(model, plan, uv_hat, K, R, b_lin, w_gn, options=oo, fz=fz, D=D, xg=xg)
        else:
            z_ref = gn[3] if gn is not None else None if Xv is None else Xv[..., 2].mean(-1)
            oo = o if z_ref is None else raw_weights(o, w, K, z_ref, n)
            x = _solve_ne(model, plan, uv, K, R, b_lin, w, options=oo, fz=fz, xg=xg, fs=fs)
        gn = xg = None
        omega, dbeta, t = unpack(x, nb)
        R = rotate(R, omega, fz)  # exact rotation update
        betas = b_lin + dbeta
        if fz:  # posing, residual and depth check in one kernel
            verts, joints, transl, rms, zmin = pose_report(model, R, betas, t[:, 0], vertex_ids, uv, w, K,
                                                           out=verts_out)
            Xv = verts[:, idx]
        else:
            verts, joints, transl = _pose(model, R, betas, t[:, 0], dt, fused=fs)
            Xv = verts[:, idx]  # [B, n, 3]
            uv_hat = (K[:, None, :2] * Xv[:, :, None]).sum(-1) / Xv[..., 2:].abs().clamp_min(1e-12)  # [B, n, 2]
            err2 = ((uv_hat - uv) ** 2).sum(-1)  # [B, n]
            ms = err2.mean(-1) if w is None else (w * err2).sum(-1) / wsum
            rms, zmin = ms.clamp_min(1e-300).sqrt(), Xv[..., 2].amin(-1)
        if o.check_front and (zmin <= 0).any():
            bad = (zmin <= 0).nonzero().flatten().tolist()
            raise BehindCameraError(bad, f"the solved body has vertices behind the camera (z <= 0) for batch elements "
                                    f"{bad}: uv, K and R_init are inconsistent (check K's pixel frame and R_init's "
                                    f"convention)")
        residuals.append(rms)
    # the relative rotations' axis-angle vectors (fused: in one numba pass)
    pose = relative_pose(model, R)[1] if fz else matrix_to_axis_angle(world_to_relative(R, model.parents))
    cast = lambda x: x.to(out_dtype)  # noqa: E731
    return PliksResult(pose=cast(pose), R_world=cast(R), betas=cast(betas),
                       transl=cast(transl), verts=cast(verts), joints=cast(joints), t=cast(t),
                       residuals=cast(torch.stack(residuals, dim=-1)))

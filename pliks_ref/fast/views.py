r"""Multi-view structured PLIKS: C calibrated views' single-view moments, rotated into one world system and summed.

The structured half of :mod:`pliks_ref.multiview` (which validates the inputs, holds the dense reference and the
camera helpers, and calls :func:`solve_views_structured`). The reduction (derived in :mod:`pliks_ref.multiview`'s
docstring): view c's rows are the single-view rows around :math:`R'_j = R_c \tilde R_j` in the unknowns
:math:`x' = T_c x + s_c`, :math:`T_c = \mathrm{blockdiag}(I_{24} \otimes R_c, I_{n_\beta}, I_{24} \otimes R_c)`,
:math:`s_c` = :math:`t_c` in every :math:`t_j` slot, plus the defect :math:`(1 - \sum_j \mathcal W_{ij}) t_c` of
each vertex. So, with :math:`(N'_c, r'_c)` this package's normal equations of the single-view system of view c
(moments and assembly of :mod:`.solver`, on all ``B*C`` views at once, fused numba or pure torch):

.. math::
    N = \sum_c T_c^\top N'_c T_c, \qquad A^\top b = \sum_c T_c^\top (r'_c - N'_c s_c + e_c), \qquad
    e_c = -\textstyle\sum_i M'^\top_i Q_{ci} (1 - \sum_j \mathcal W_{ij}) t_c

and the refinement residual :math:`A^\top (b - A x) = \sum_c T_c^\top (\mathrm{refine}'_c(T_c x + s_c) + e_c)` is
formed from the camera-frame vertices themselves (:mod:`.solver`'s refinement moments), not as a difference of
sums (that cancels ~8 digits: :math:`A'^\top b'` and the :math:`t_c` term are each ~1e8 times the residual).
:math:`e_c` (0 for weights summing to 1 exactly, and for ``linear_model="segment"``) is one pass over the
vertices (torch GEMMs).

That reduction is the readable, differentiable path (pure torch; CPU and CUDA). The fused path (numba, CPU, no input
needing a gradient) works in the world frame instead (:mod:`.views_kernels`): each vertex's rows of all views, summed,
are three world-frame rows :math:`\ell_{ik}` with offsets :math:`\beta_{ik}` (the Cholesky factor of
:math:`Q_i = \sum_c R_c^\top Q_{ci} R_c`), so one pass of the single-view moments over them gives :math:`N` and
:math:`A^\top b` directly, without :math:`T_c`, :math:`s_c` or :math:`e_c`; the rows are formed once per solve,
and the batch is split over the threads as the single-view solver's (:mod:`.split`). Both paths give the same
numbers (tested to 1e-10 against the dense stacked system).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from ..are import world_to_relative
from ..checks import RankDeficientError
from ..rotations import axis_angle_to_matrix, matrix_to_axis_angle, skew
from ..system import (J, MultiviewOptions, PliksResult, model_arrays, num_unknowns, one_torch_thread,
                      regulariser_rows, unpack)
from . import split as _split
from .plan import _np, _plan, buffer
from .posing import _pose, pose_fused
from .reproj import rotate
from .split import cut as _cut
from .solver import (_assemble, _factor_solve, _moments, _refine_moments, _refine_solve, _rhs, _rhs_public, _tmaps,
                     use_fused, _xg, SPLIT_MIN, VB_BUDGET)

__all__ = ["views_normal_equations", "solve_views_structured", "rotate_unknowns", "VIEWS_CHUNK"]

VIEWS_CHUNK = 1024  # solve_views_structured: views (bodies x C) per chunk of the batch (bounds the B*C systems)


def rotate_unknowns(M: torch.Tensor, Rc: torch.Tensor, nb: int, transpose: bool) -> torch.Tensor:
    r"""``T_c M`` (``transpose``: :math:`T_c^\top M`) for ``M [BC, P, ...]``: :math:`R_c` on each 3-row omega / t block.

    ``Rc [BC, 3, 3]``; the ``delta beta`` rows are unchanged (exact: entries of T are copied, not summed, for
    :math:`R_c = I`).
    """
    eq = "bca,bjc...->bja..." if transpose else "bac,bjc...->bja..."  # (R^T v)_a = R_ca v_c; (R v)_a = R_ac v_c
    om = torch.einsum(eq, Rc, M[:, :3 * J].unflatten(1, (J, 3))).flatten(1, 2)  # [BC, 72, ...]
    tt = torch.einsum(eq, Rc, M[:, 3 * J + nb:].unflatten(1, (J, 3))).flatten(1, 2)  # [BC, 72, ...]
    return torch.cat([om, M[:, 3 * J:3 * J + nb], tt], 1)


def _shift(tc: torch.Tensor, nb: int) -> torch.Tensor:
    """``s_c [BC, P]``: zero but :math:`t_j = t_c` for every joint (the constant part of :math:`x' = T_c x + s_c`)."""
    s = tc.new_zeros(tc.shape[0], num_unknowns(nb))
    s[:, 3 * J + nb:] = tc.repeat(1, J)  # [BC, 72]: (joint, axis) order
    return s


def _defect_rhs(model, plan, uv, K, Rv, beta, w, tc, *, vertex_ids, linear_model: str) -> torch.Tensor | None:
    r"""``[BC, P]``: :math:`-\sum_i M'^\top_i Q_i \delta_i t_c`, :math:`\delta_i = 1 - \sum_j \mathcal W_{ij}`, or None.

    The shifted unknowns :math:`t'_j = R_c t_j + t_c` put :math:`\sum_j \mathcal W_{ij} t_c` into vertex i, not
    :math:`t_c`; this term adds the difference back (float32 SMPL weights miss 1 by ~3e-8). With
    :math:`y_i = \delta_i Q_i t_c`: :math:`U_j = \sum_i \mathcal W_{ij}\, y_i \otimes h_i`,
    :math:`u_\beta = \sum_i \mathbf B_i^\top \tilde R_{b,i}^\top y_i` (torch GEMMs over the vertices, chunked over
    the views; the fused path has no such term, module docstring).
    """
    W = model_arrays(model, vertex_ids, linear_model, uv.dtype)[2].to(uv.device)  # [n, 24]
    defect = 1.0 - W.sum(1)  # [n]
    if not bool((defect != 0).any()):
        return None
    BC, n = uv.shape[:2]
    nb = plan.sd.shape[-1]
    bc = max(1, 4 * VB_BUDGET // max(n, 1))
    parts = []
    for s in range(0, BC, bc):
        sl = slice(s, s + bc)
        u, Kc, t_, b = uv[sl], K[sl], tc[sl], uv[sl].shape[0]
        qt = (Kc @ t_[..., None])[:, None, :2, 0] - u * t_[:, None, 2:]  # [b, n, 2]: (K_r - u_r e3)^T t_c
        e3 = torch.tensor([0.0, 0.0, 1.0], dtype=uv.dtype, device=uv.device)
        y = torch.bmm(qt, Kc[:, :2, :]) - (u * qt).sum(-1, keepdim=True) * e3  # sum_r (K_r - u_r e3) q_r^T t_c
        y = y * (defect if w is None else defect * w[sl] ** 2)[..., None]  # [b, n, 3]: delta_i Q_i t_c
        x = plan.tmpl + torch.einsum("ncl,bl->bnc", plan.sd, beta[sl])  # [b, n, 3]
        yh = torch.cat([(y[..., :, None] * x[..., None, :]), y[..., :, None]], -1)  # [b, n, 3, 4]: y (x) h
        U = (W.T @ yh.transpose(0, 1).reshape(n, -1)).view(J, b, 3, 4).transpose(0, 1)  # [b, 24, 3, 4]
        Rb = (W @ Rv[sl].transpose(0, 1).reshape(J, -1)).view(n, b, 3, 3).transpose(0, 1)  # [b, n, 3, 3]
        z = Rb[..., 0, :] * y[..., 0:1] + Rb[..., 1, :] * y[..., 1:2] + Rb[..., 2, :] * y[..., 2:3]  # Rb^T y
        ub = z.reshape(b, -1) @ plan.sd.reshape(-1, nb)  # [b, nb]: sum_i B_i^T Rb_i^T y_i
        parts.append(_rhs_public(_tmaps(Rv[sl]), U, ub))
    return torch.cat(parts)


def _flat_views(uv, K, R_cam, t_cam, w, R, betas):
    """The ``B*C`` single-view systems (view index fastest): uv, K, R_c, t_c, w, :math:`R_c \\tilde R`, betas."""
    B, C = uv.shape[:2]
    Rv = (R_cam[:, :, None] @ R[:, None]).flatten(0, 1)  # [BC, 24, 3, 3]: R_c R_j
    fl = lambda x: None if x is None else x.flatten(0, 1)  # noqa: E731
    return fl(uv), fl(K), fl(R_cam), fl(t_cam), fl(w), Rv, betas.repeat_interleave(C, 0)


def views_normal_equations(model, uv, K, R_cam, t_cam, R_world, betas=None, w=None, vertex_ids=None,
                           linear_model="blended", fused: bool | None = None, _ctx: dict | None = None):
    r"""``(N [B, P, P], rhs [B, P])`` of the image rows of all views, structured (module docstring).

    .. math::
        N = \sum_c T_c^\top N'_c T_c, \qquad rhs = \sum_c T_c^\top (rhs'_c - N'_c s_c + e_c)

    with :math:`s_c` = :func:`_shift` (:math:`t_c` in every :math:`t_j` slot: :math:`\sum_j \mathcal W_{ij} t_c`)
    and :math:`e_c` = :func:`_defect_rhs` (the rest, :math:`(1 - \sum_j \mathcal W_{ij}) t_c`); together
    :math:`-N'_c s_c + e_c = -\sum_i M'^\top_i Q_{ci} t_c`.

    Args:
        model: body model; uv ``[B, C, n, 2]``; K, R_cam ``[B, C, 3, 3]``; t_cam ``[B, C, 3]``;
        R_world: ``[B, 24, 3, 3]`` linearisation rotations; betas: ``[B, nb]`` linearisation shape (None: zeros);
        w: ``[B, C, n]`` or None; vertex_ids, linear_model: as in :func:`pliks_ref.pliks.build_system`;
        fused: None = numba when possible, False = pure torch.

    Returns:
        ``(N, rhs)``, regulariser rows not included (equal to ``A^T A, A^T b`` of
        :func:`pliks_ref.multiview.build_system`'s image rows).
    """
    B, C = uv.shape[:2]
    dt, nb = uv.dtype, model.num_betas
    P = num_unknowns(nb)
    betas = torch.zeros(B, nb, dtype=dt, device=uv.device) if betas is None else betas.to(dt)
    plan = _plan(model, vertex_ids, linear_model, dt)
    K, R_cam, t_cam, R_world = K.to(dt), R_cam.to(dt), t_cam.to(dt), R_world.to(dt)
    fz = use_fused(uv, K, R_cam, t_cam, R_world, betas, w) if fused is None else fused
    if fz:  # the world-frame rows (module docstring)
        N, rhs, _ = _rows_system(plan, _view_rows(plan, uv, K, R_cam, t_cam, w), R_world, betas)
        return N, rhs
    uvf, Kf, Rcf, tcf, wf, Rv, bv = _flat_views(uv, K, R_cam, t_cam, w, R_world, betas)
    xg = None
    Nv, rv = _assemble(plan, _moments(plan, uvf, Kf, Rv, bv, wf, False), Rv, False)  # [BC, P, P], [BC, P]
    sv = _shift(tcf, nb)  # [BC, P]
    ev = _defect_rhs(model, plan, uvf, Kf, Rv, bv, wf, tcf, vertex_ids=vertex_ids,
                     linear_model=linear_model)  # [BC, P] or None
    rv = rv - (Nv @ sv[..., None])[..., 0] + (0 if ev is None else ev)
    Nc = rotate_unknowns(Nv, Rcf, nb, True).transpose(1, 2)  # (T^T N')^T
    Nc = rotate_unknowns(Nc, Rcf, nb, True).transpose(1, 2)  # T^T N' T
    rhs = rotate_unknowns(rv[..., None], Rcf, nb, True)[..., 0]  # [BC, P]
    if _ctx is not None:  # what the refinement step reuses
        _ctx.update(plan=plan, xg=xg, flat=(uvf, Kf, Rcf, tcf, wf, Rv, bv), sv=sv, ev=ev)
    return Nc.view(B, C, P, P).sum(1), rhs.view(B, C, P).sum(1)


# ---------------------------------------------------------------- the fused path: world-frame rows
def _view_rows(plan, uv, K, R_cam, t_cam, w):
    """``(L [B, 3, 3, n], bo [B, 3, n])``: every vertex's three world-frame rows and offsets, group order
    (:func:`pliks_ref.fast.views_kernels.view_rows`)."""
    from .views_kernels import view_rows

    B, C, n = uv.shape[:3]
    L, bo = buffer(B, 3, 3, n, dtype=uv.dtype), buffer(B, 3, n, dtype=uv.dtype)
    w_ = torch.zeros(B, C, 0, dtype=uv.dtype) if w is None else w  # [B, C, 0]: all ones
    view_rows(plan.groups[2], _np(uv), _np(w_), _np(K), _np(R_cam), _np(t_cam), L.numpy(), bo.numpy())
    return L, bo


def _rows_system(plan, rows, R, betas):
    """``(N [B, P, P], rhs [B, P], xg)`` of the image rows from the world-frame ``rows`` (:func:`_view_rows`): the
    moments of :func:`pliks_ref.fast.views_kernels.moments_rows`, assembled as the single-view ones."""
    from .views_kernels import moments_rows

    L, bo = rows
    B, nb, dt = L.shape[0], plan.sd.shape[-1], L.dtype
    z = lambda *sh: buffer(*sh, dtype=dt, zero=True)  # noqa: E731
    S, VU, BB, ub = out = z(B, len(plan.pj), 60), z(B, J, 4, 3 * nb + 3), z(B, nb, nb), z(B, nb)
    gr, xg = plan.groups, _xg(plan, betas)
    moments_rows(_np(xg), gr[1], *gr[3:], L.numpy(), bo.numpy(), _np(R), *(o.numpy() for o in out))
    V = VU[..., :3 * nb].reshape(B, J, 4, 3, nb).transpose(2, 3).contiguous()  # [B, 24, 3, 4, nb]
    U = VU[..., 3 * nb:].transpose(2, 3).contiguous()  # [B, 24, 3, 4]
    N, rhs = _assemble(plan, (S, V, BB, U, ub), R, True)
    return N, rhs, xg


def _rows_residual(plan, rows, R, betas, x, xg):
    """``A^T (b - A x) [B, P]`` of the image rows at ``x [B, P]``, formed per vertex from the linear model's
    vertices (:func:`pliks_ref.fast.views_kernels.refine_rows`; ``xg``: the shapes of :func:`_rows_system`)."""
    from .views_kernels import refine_rows

    L, bo = rows
    B, n, nb = L.shape[0], L.shape[-1], plan.sd.shape[-1]
    omega, dbeta, t = unpack(x, nb)
    U, Y = torch.zeros(B, J, 3, 4, dtype=L.dtype), buffer(B, 3, n, dtype=L.dtype)
    gr = plan.groups
    refine_rows(_np(xg), _np(_xg(plan, dbeta, template=False)), gr[3], gr[4], gr[5], gr[10], gr[11], L.numpy(),
                bo.numpy(), _np(R), _np(R + skew(omega) @ R), _np(R), _np(t), U.numpy(), Y.numpy())
    return _rhs(R, U, Y.view(B, 3 * n) @ plan.xg[1].T, True)


def _rows_pass(model, plan, rows, R, betas, *, options: MultiviewOptions) -> torch.Tensor:
    """One fused pass's ``x [B, P]``: the rows' normal equations with the regulariser rows, Jacobi-scaled Cholesky,
    one step of iterative refinement with the per-vertex residual."""
    N, rhs, xg = _rows_system(plan, rows, R, betas)
    Ar, br = regulariser_rows(model, R, betas, N.shape[-1], options=options)
    if Ar is not None:
        N = N + Ar.transpose(1, 2) @ Ar
        rhs = rhs + (Ar.transpose(1, 2) @ br[..., None])[..., 0]
    x, L, d = _factor_solve(N, rhs, True)
    return _refine_solve(x, L, d, _rows_residual(plan, rows, R, betas, x, xg), True, Ar, br)


def _fused_loop(model, uv, K, Rc, tc, R, w, beta0, *, vertex_ids, options: MultiviewOptions, out_dtype):
    """The passes of :func:`solve_views_structured` on the fused path (inputs in the solve dtype; one part of a split
    batch, :mod:`.split`): the rows once, then per pass :func:`_rows_pass`, the rotation update, the posed body and
    the fit's report over the views (:func:`pliks_ref.fast.views_kernels.views_residual`)."""
    from .views_kernels import views_residual

    o, nb, dt = options, model.num_betas, uv.dtype
    B, C, n = uv.shape[:3]
    plan = _plan(model, vertex_ids, o.linear_model, dt)
    rows = _view_rows(plan, uv, K, Rc, tc, w)
    ids = np.arange(model.num_verts) if vertex_ids is None else vertex_ids.cpu().numpy().astype(np.int64)
    w_ = torch.zeros(B, C, 0, dtype=dt) if w is None else w
    betas, residuals = beta0, []
    for _ in range(o.iters):
        b_lin = betas if o.linearize == "current" else beta0
        x = _rows_pass(model, plan, rows, R, b_lin, options=o)
        omega, dbeta, t = unpack(x, nb)
        R = rotate(R, omega, True)  # exact rotation update
        betas = b_lin + dbeta
        verts, joints, transl = pose_fused(model, R, betas, t[:, 0])
        rms, zmin = torch.empty(B, dtype=dt), torch.empty(B, C, dtype=dt)
        views_residual(_np(verts), ids, _np(uv), _np(w_), _np(K), _np(Rc), _np(tc), rms.numpy(), zmin.numpy())
        if o.check_front and (zmin <= 0).any():
            raise ValueError(_behind_message((zmin <= 0).nonzero().tolist()))
        residuals.append(rms)
    return _result(model, R, betas, t, (verts, joints, transl), residuals, out_dtype=out_dtype)


def _behind_message(bad) -> str:
    """The error for vertices behind a camera at ``bad``: a list of (batch element, view)."""
    return (f"the solved body has vertices with w > 0 behind a camera (z <= 0) at (batch element, view) {bad}: uv, "
            f"K, R_cam, t_cam and R_init are inconsistent")


def _result(model, R, betas, t, posed, residuals, *, out_dtype) -> PliksResult:
    """The :class:`~pliks_ref.system.PliksResult` of the last pass (``posed``: its verts, joints, transl), in
    ``out_dtype``."""
    verts, joints, transl = posed
    cast = lambda v: v.to(out_dtype)  # noqa: E731
    return PliksResult(pose=cast(matrix_to_axis_angle(world_to_relative(R, model.parents))), R_world=cast(R),
                       betas=cast(betas), transl=cast(transl), verts=cast(verts), joints=cast(joints), t=cast(t),
                       residuals=cast(torch.stack(residuals, -1)))


# ---------------------------------------------------------------- the reduction to single-view systems (torch)
def _solve_pass(model, uv, K, R_cam, t_cam, R, betas, w, *, vertex_ids, options: MultiviewOptions):
    """One pass's ``x [B, P]``: Jacobi-scaled Cholesky of the structured N, one step of iterative refinement.

    ``options``: ``linear_model``, ``fused`` and the regulariser rows' weights and priors (shape, pose; priors in the
    solve dtype).
    """
    ctx: dict = {}
    N, rhs = views_normal_equations(model, uv, K, R_cam, t_cam, R, betas, w, vertex_ids=vertex_ids,
                                    linear_model=options.linear_model, fused=options.fused, _ctx=ctx)
    B, C = uv.shape[:2]
    nb, P = model.num_betas, N.shape[-1]
    Ar, br = regulariser_rows(model, R, betas, P, options=options)
    if Ar is not None:
        N = N + Ar.transpose(1, 2) @ Ar
        rhs = rhs + (Ar.transpose(1, 2) @ br[..., None])[..., 0]
    x, L, d = _factor_solve(N, rhs, False)
    # refinement: A^T (b - A x) = sum_c T_c^T (A'^T (b' - A' (T_c x + s_c)) + e_c), the residual of the
    # camera-frame vertices X^c formed per vertex (summing A'^T b' and the t_c term apart would cancel ~8 digits)
    uvf, Kf, Rcf, tcf, wf, Rv, bv = ctx["flat"]
    xv = rotate_unknowns(x.repeat_interleave(C, 0)[..., None], Rcf, nb, False)[..., 0] + ctx["sv"]  # [BC, P]
    U, ub = _refine_moments(ctx["plan"], uvf, Kf, Rv, bv, wf, xv, False, xg=ctx["xg"])
    rv = _rhs_public(_tmaps(Rv), U, ub) + (0 if ctx["ev"] is None else ctx["ev"])  # [BC, P]
    r = rotate_unknowns(rv[..., None], Rcf, nb, True)[..., 0].view(B, C, P).sum(1)
    return _refine_solve(x, L, d, r, False, Ar, br)


def solve_views_structured(model, uv, K, R_cam, t_cam, R_init, w=None, betas_init=None, *, vertex_ids=None,
                           options: MultiviewOptions | None = None, step=None) -> PliksResult:
    r"""The passes of :func:`pliks_ref.multiview.solve` (inputs validated there; same arguments, rigs with a batch dim).

    Each pass solves the summed normal equations (:func:`_solve_pass`), or calls ``step(uv, K, R_cam, t_cam, R,
    betas, w, options=...) -> x [B, P]`` when given (the dense reference, :func:`pliks_ref.multiview.solve_naive`), then updates
    :math:`\tilde R \leftarrow \mathrm{Rodrigues}(\omega)\tilde R`, :math:`\beta` and poses the body.

    Args:
        model: body model; uv ``[B, C, n, 2]``; K, R_cam ``[B, C, 3, 3]``; t_cam ``[B, C, 3]``; R_init
            ``[B, 24, 3, 3]``; w ``[B, C, n]`` or None; betas_init ``[B, nb]`` or None; vertex_ids ``[n]`` or None;
        options: the :class:`~pliks_ref.system.MultiviewOptions` (None: the defaults); step: the dense pass or None.

    Returns:
        :class:`~pliks_ref.system.PliksResult` in the world frame, in ``uv``'s dtype; the batch is solved in chunks of
        ``max(1, VIEWS_CHUNK // C)`` bodies (the same numbers as one solve up to rounding).
    """
    o = MultiviewOptions() if options is None else options
    B, C, n = uv.shape[:3]
    bc = max(1, VIEWS_CHUNK // C)  # bodies per chunk
    if B > bc:
        parts = []
        for s in range(0, B, bc):
            sl = slice(s, s + bc)
            try:
                parts.append(solve_views_structured(model, uv[sl], K[sl], R_cam[sl], t_cam[sl], R_init[sl],
                                                    w=_cut(w, sl), betas_init=_cut(betas_init, sl),
                                                    vertex_ids=vertex_ids, options=o.rows(sl), step=step))
            except RankDeficientError as e:  # name the batch elements of the whole batch
                raise RankDeficientError([b + s for b in e.batch], e.cause) from None
        return PliksResult.cat(parts)
    dt, out_dtype, nb = o.solve_dtype, uv.dtype, model.num_betas
    uv_, K_, Rc, tc, R = uv.to(dt), K.to(dt), R_cam.to(dt), t_cam.to(dt), R_init.to(dt)
    w_ = None if w is None else w.to(dt)
    o = o.cast(dt)  # the priors in the solve dtype
    beta0 = torch.zeros(B, nb, dtype=dt, device=uv.device) if betas_init is None else betas_init.to(dt)
    structured = step is None
    if structured:
        def step(uv_, K_, Rc, tc, R, b_lin, w_, options):  # noqa: F811
            return _solve_pass(model, uv_, K_, Rc, tc, R, b_lin, w_, vertex_ids=vertex_ids, options=options)
    fz = use_fused(uv, K, R_cam, t_cam, R_init, w, betas_init, *o.tensors()) if o.fused is None else o.fused
    o = replace(o, fused=fz)  # every pass and its normal equations take the same path (torch when a gradient is needed)
    if fz and structured:
        inputs = dict(uv=uv_, K=K_, Rc=Rc, tc=tc, R=R, w=w_, beta0=beta0)  # per body: cut by split.solve_split
        rest = dict(vertex_ids=vertex_ids, options=o, out_dtype=out_dtype)
        with one_torch_thread(True):
            if B >= SPLIT_MIN and _split.split_workers() > 1:
                _xg(_plan(model, vertex_ids, o.linear_model, dt), beta0[:1])  # the plans and GEMM operands, once
                _plan(model, None, "blended", dt, weights="full")
                out = _split.solve_split(_fused_loop, model, inputs, rest)
                if out is not None:
                    return out
            return _fused_loop(model, **inputs, **rest)
    idx = slice(None) if vertex_ids is None else vertex_ids
    betas, residuals = beta0, []
    with one_torch_thread(False):
        for _ in range(o.iters):
            b_lin = betas if o.linearize == "current" else beta0
            x = step(uv_, K_, Rc, tc, R, b_lin, w_, options=o)
            omega, dbeta, t = unpack(x, nb)
            R = axis_angle_to_matrix(omega) @ R  # exact rotation update
            betas = b_lin + dbeta
            verts, joints, transl = _pose(model, R, betas, t[:, 0], dt)
            Xc = torch.einsum("bcij,bnj->bcni", Rc, verts[:, idx]) + tc[:, :, None]  # [B, C, n, 3] camera frames
            z = Xc[..., 2]
            seen = z <= 0 if w_ is None else (z <= 0) & (w_ > 0)
            if o.check_front and seen.any():
                raise ValueError(_behind_message(seen.any(-1).nonzero().tolist()))
            p = torch.einsum("bcij,bcnj->bcni", K_, Xc)  # [B, C, n, 3]
            err2 = ((p[..., :2] / z.abs().clamp_min(1e-12)[..., None] - uv_) ** 2).sum(-1)  # [B, C, n]
            ms = err2.mean((1, 2)) if w_ is None else (w_ * err2).sum((1, 2)) / w_.sum((1, 2))
            residuals.append(ms.clamp_min(1e-300).sqrt())
    return _result(model, R, betas, t, (verts, joints, transl), residuals, out_dtype=out_dtype)

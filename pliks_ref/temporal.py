r"""Temporal PLIKS: T frames of one person (one shared shape) from one camera per frame, with smoothness rows.

Frame :math:`f` has the single-view unknowns of :mod:`pliks_ref.pliks` except the shape: a rotation correction
:math:`\omega_f \in \mathbb R^{72}` and free per-joint translations :math:`t_f \in \mathbb R^{72}` (frame-local,
144), while one :math:`\delta\beta \in \mathbb R^{n_\beta}` is shared by all frames (a person keeps their shape).
Each frame contributes its DLT image rows (Eq. 7, around its own :math:`\tilde R_f` and the shared
:math:`\beta_{lin}`), optionally its pose-stabilisation rows :math:`\sqrt{\omega_\theta}\,\omega_f`; the shape
prior :math:`\sqrt{\omega_\beta}(\beta_{lin} + \delta\beta - \beta_{prior})` appears once.

**Rotation smoothness.** We penalise the chordal distance of neighbouring frames' world rotations,
:math:`\lambda_\theta \sum_{f \ge 1}\sum_j \|R_{f,j} - R_{f-1,j}\|_F^2`. After linearisation
:math:`R_{f,j} \approx (I + [\omega_{f,j}]_\times)\tilde R_{f,j}`, so its rows (9 per joint and frame pair) are

.. math::
    \sqrt{\lambda_\theta}\,\mathrm{vec}\big((I + [\omega_{f}]_\times)\tilde R_{f} - (I + [\omega_{f-1}]_\times)
    \tilde R_{f-1}\big) = \sqrt{\lambda_\theta}\,\big(G_f\,\omega_f - G_{f-1}\,\omega_{f-1}
    + \mathrm{vec}(\tilde R_f - \tilde R_{f-1})\big),\qquad G\,\omega := \mathrm{vec}([\omega]_\times \tilde R)

(per joint; :math:`G = [\mathrm{vec}([e_0]_\times\tilde R), \mathrm{vec}([e_1]_\times\tilde R),
\mathrm{vec}([e_2]_\times\tilde R)] \in \mathbb R^{9\times 3}`, linear in :math:`\omega` because
:math:`[\cdot]_\times` is). Right-hand side :math:`-\sqrt{\lambda_\theta}\,\mathrm{vec}(\tilde R_f - \tilde R_{f-1})`.
Note :math:`G^\top G = \sum_k [\tilde R_{:k}]_\times^\top[\tilde R_{:k}]_\times = 3I - \tilde R\tilde R^\top = 2I`.
At a fixed point of the passes (:math:`\omega = 0`) the linear rows have the gradient of the nonlinear chordal
term, so the iteration converges to a stationary point of image + smoothness objective.

**Translation smoothness** :math:`\lambda_t \sum_{f\ge 1}\|t_f - t_{f-1}\|^2`, on the free translations themselves
(they are re-solved every pass, not increments, so the rows are :math:`\sqrt{\lambda_t}(t_{f,j} - t_{f-1,j}) = 0`).
``transl_joints="all"`` (default) smooths all 24 joints' :math:`t_j`, ``"root"`` only :math:`t_0`. Why all: the
:math:`t_j` are the translations of each segment's rigid skinning transform, :math:`p_j - R_j J_j`; for a body
moving smoothly every one moves smoothly, and the image rows couple each :math:`t_j` with its :math:`\omega_j`
(translation-rotation ambiguity of a small segment under noise), so leaving 69 of them free lets per-frame noise
into the rotations through the coupling. Only :math:`t_0` reaches the posed output (``transl``); ``"root"``
is the weaker prior that leaves limbs' translations to the images.

**Structure and solver.** Ordering the unknowns :math:`[y_0, \dots, y_{T-1}, \delta\beta]` with
:math:`y_f = [\omega_f, t_f]`, the normal matrix is block tridiagonal in frames with a dense border:

.. math::
    N = \begin{bmatrix} A_0 & B_1^\top & & C_0\\ B_1 & A_1 & \ddots & C_1\\ & \ddots & \ddots & \vdots\\
    C_0^\top & C_1^\top & \cdots & D\end{bmatrix},\qquad
    A_f = N^{img}_{f,yy} + \text{smoothness},\ C_f = N^{img}_{f,y\beta},\ D = \textstyle\sum_f N^{img}_{f,\beta\beta}
    + \omega_\beta I

where :math:`N^{img}_f` is the single-view structured normal matrix of frame f (:func:`pliks_ref.fast.normal_equations`;
its :math:`\beta` rows/columns go to the border) and :math:`B_f` (frame f vs f-1) is block diagonal: per joint
:math:`-\lambda_\theta G_f^\top G_{f-1}` on :math:`\omega` and :math:`-\lambda_t I_3` on :math:`t`.
After Jacobi scaling, a block Cholesky along the chain (block Thomas, :mod:`pliks_ref.temporal_chain`) carries
the border as extra columns:

.. math::
    S_0 = A_0,\ \ S_f = A_f - B_f S_{f-1}^{-1} B_f^\top,\quad \hat C_0 = C_0,\ \ \hat C_f = C_f - B_f S_{f-1}^{-1}
    \hat C_{f-1},\qquad \hat D = D - \textstyle\sum_f \hat C_f^\top S_f^{-1}\hat C_f

(the same recursions on the right-hand side), :math:`\delta\beta = \hat D^{-1}\hat r_\beta`, then back
substitution :math:`y_f = S_f^{-1}(\hat r_f - \hat C_f\,\delta\beta - B_{f+1}^\top y_{f+1})`. One step of
iterative refinement follows, with the image rows' residual formed per vertex from the linear model (as the
single-view solver; the assembled N's residual loses digits on nearly minimal frames, and the solution's derivatives
with them). With gradients the chain's solve takes a first step with the assembled N as well: on a nearly minimal
problem the derivatives need it (a gradcheck); without, it moved the result by ~1e-16 relative and is left out.
When nothing needs a gradient, that residual, the chain and the posing run in numba
(:func:`pliks_ref.fast.image_residual`, :func:`pliks_ref.fast.chain_frames`, :func:`pliks_ref.fast.pose_report`;
T = 1,000 frames in 0.87-1.23 s on 2 cores); with gradients, in torch. Cost :math:`O(T\,(144^3 + 144^2 n_\beta))`,
memory :math:`O(T\,144^2)`: linear in T; the dense
:math:`(144T + n_\beta)^2` matrix is never formed. :func:`solve_naive` builds the dense stacked system (small T).

**The reprojection objective** (``objective="reprojection"``): each frame's image rows are built at the current
model's projection :math:`\hat u` with the Gauss-Newton weights and the pixel residual on the right-hand side
(:func:`pliks_ref.reprojection.gauss_newton_rows`, the first pass started from a rigid translation fit per frame), as
single-view ``solve``'s default: noisy pixels no longer pull the body towards the camera. The structure above is
unchanged; the right-hand side gains :math:`A^\top e`.

Not supported: the depth prior, the joint-consistency rows, per-frame shape.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import torch

from . import pliks, reprojection
from .are import world_to_relative
from .camera import check_intrinsics
from .checks import (RankDeficientError, check_confidences, check_objective, check_pass_options, check_rotations,
                     check_tensor, check_vertex_ids, check_weight, rank_cause)
from .fast import chain_frames, image_residual, normal_equations, pose_report, relative_pose, use_fused
from .lbs import blend_shapes, rigid_transforms, vertices_to_joints
from .rotations import axis_angle_to_matrix, matrix_to_axis_angle, skew
from .system import (J, PliksResult, TemporalOptions, make_options, model_arrays, model_transl, positive,
                     root_rest_joint)
from .temporal_chain import chain_factor, chain_solve

__all__ = ["solve", "solve_naive", "rotation_rows", "smoothness_blocks", "chain_solve", "validate_inputs",
           "TemporalResult", "TemporalOptions"]

NL = 6 * J  # frame-local unknowns [omega (72), t (72)]
_WEIGHTS = ("lambda_pose", "lambda_transl", "w_beta", "w_pose")  # floats or 0-d tensors
POSE_CHUNK = 32  # frames skinned at once (bounds the [N, chunk, 3, 4] skinning temporaries)


@dataclass
class TemporalResult(PliksResult):
    """:class:`~pliks_ref.system.PliksResult` with batch dimension T (frames); ``betas [T, nb]`` rows identical.

    Extra attribute ``beta [nb]``: the one shared shape.
    """

    beta: torch.Tensor = None


def _local_index(nb: int, device=None) -> torch.Tensor:
    """Indices of ``[omega, t]`` (144) in the public single-view order ``[omega, dbeta, t]``."""
    return torch.cat([torch.arange(3 * J), torch.arange(3 * J + nb, 6 * J + nb)]).to(device)


# ---------------------------------------------------------------- smoothness
def rotation_rows(R: torch.Tensor) -> torch.Tensor:
    r"""``G [T, 24, 9, 3]`` with :math:`\mathrm{vec}([\omega]_\times R) = G\,\omega` (row-major vec), per joint.

    Args:
        R: ``[T, 24, 3, 3]`` linearisation rotations.

    Returns:
        ``[T, 24, 9, 3]``: column c is :math:`\mathrm{vec}([e_c]_\times R)`.
    """
    E = skew(torch.eye(3, dtype=R.dtype, device=R.device))  # [3, 3, 3]: [e_c]x
    M = torch.einsum("cab,tjbk->tjakc", E, R)  # [T, 24, 3, 3, 3]: ([e_c]x R)_{ak}
    return M.reshape(*R.shape[:2], 9, 3)


def smoothness_blocks(R: torch.Tensor, lambda_pose: float, lambda_transl: float, transl_joints: str = "all"):
    r"""The smoothness rows' normal-equation terms (module docstring), per joint 3x3 blocks.

    .. math::
        \text{diag}_f \mathrel{+}= \lambda_\theta G_f^\top G_f\ (\text{pairs } f\pm1),\quad
        \text{off}_f = -\lambda_\theta G_f^\top G_{f-1},\quad
        r_f \mathrel{+}= \lambda_\theta G_f^\top d_f,\ r_{f-1} \mathrel{-}= \lambda_\theta G_{f-1}^\top d_f,\
        d_f = -\mathrm{vec}(\tilde R_f - \tilde R_{f-1})

    and :math:`\pm\lambda_t I_3` on the smoothed translations.

    Args:
        R: ``[T, 24, 3, 3]``; lambda_pose, lambda_transl: weights >= 0; transl_joints: ``"all"`` or ``"root"``.

    Returns:
        ``(diag [T, 48, 3, 3], off [T-1, 48, 3, 3], rhs [T, 144])``: blocks 0-23 are the joints' omega, 24-47 their t;
        ``off[f-1]`` couples frame f (rows) with frame f-1 (columns).
    """
    T, dt, dev = R.shape[0], R.dtype, R.device
    diag = R.new_zeros(T, 2 * J, 3, 3)
    off = R.new_zeros(max(T - 1, 0), 2 * J, 3, 3)
    rhs = R.new_zeros(T, 2 * J, 3)
    if T < 2:
        return diag, off, rhs.reshape(T, NL)
    G = rotation_rows(R)  # [T, 24, 9, 3]
    GtG = G.transpose(-1, -2) @ G  # [T, 24, 3, 3] (= 2 I)
    lp, lt = lambda_pose, lambda_transl  # floats or 0-d tensors
    d = -(R[1:] - R[:-1]).reshape(T - 1, J, 9)  # [T-1, 24, 9]
    eye = torch.eye(3, dtype=dt, device=dev)
    tmask = torch.ones(J, dtype=dt, device=dev) if transl_joints == "all" else torch.eye(J, dtype=dt, device=dev)[0]
    pair = torch.zeros(T, dtype=dt, device=dev)  # number of neighbours of each frame
    pair[1:] += 1
    pair[:-1] += 1
    diag[:, :J] = lp * pair[:, None, None, None] * GtG  # each neighbour pair adds G_f^T G_f
    diag[:, J:] = lt * pair[:, None, None, None] * tmask[None, :, None, None] * eye
    off[:, :J] = -lp * G[1:].transpose(-1, -2) @ G[:-1]  # [T-1, 24, 3, 3]
    off[:, J:] = -lt * tmask[None, :, None, None] * eye
    rhs[1:, :J] += lp * (G[1:].transpose(-1, -2) @ d[..., None])[..., 0]
    rhs[:-1, :J] -= lp * (G[:-1].transpose(-1, -2) @ d[..., None])[..., 0]
    return diag, off, rhs.reshape(T, NL)


def smoothness_matvec(diag: torch.Tensor, off: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """The smoothness terms' normal matrix times ``y [T, 144]`` (:func:`smoothness_blocks`' ``diag``, ``off``): per
    frame ``diag_f y_f + off_f y_{f-1} + off_{f+1}^T y_{f+1}`` ``[T, 144]``."""
    T = y.shape[0]
    yb = y.view(T, 2 * J, 3, 1)
    out = (diag @ yb)[..., 0]  # [T, 48, 3]
    if T > 1:
        out = out + torch.cat([torch.zeros_like(out[:1]), (off @ yb[:-1])[..., 0]])
        out = out + torch.cat([(off.transpose(-1, -2) @ yb[1:])[..., 0], torch.zeros_like(out[:1])])
    return out.reshape(T, NL)


def _blockdiag(blocks: torch.Tensor) -> torch.Tensor:
    """``[..., 48, 3, 3]`` per-block 3x3 matrices -> dense ``[..., 144, 144]`` block-diagonal matrices."""
    lead = blocks.shape[:-3]
    out = blocks.new_zeros(*lead, 2 * J, 3, 2 * J, 3)
    ar = torch.arange(2 * J, device=blocks.device)
    out[..., ar, :, ar, :] = blocks.movedim(-3, 0) if lead else blocks  # advanced dims first: [48, ..., 3, 3]
    return out.reshape(*lead, NL, NL)


# ---------------------------------------------------------------- input checks
def validate_inputs(model, uv, K, R_init, w=None, betas_init=None, *, vertex_ids=None,
                    options: TemporalOptions) -> None:
    """Every check of :func:`solve`'s arguments (``options``: its :class:`~pliks_ref.system.TemporalOptions`);
    raises ``ValueError`` / ``TypeError`` naming the argument and shape."""
    o = options
    if (positive(o.w_depth) or o.depth_prior is not None or not (isinstance(o.w_joint, (int, float)) and o.w_joint == 0)
            or positive(o.w_prior) or o.pose_prior is not None):
        raise ValueError("temporal solve does not support depth_prior / w_depth, w_joint or w_prior / pose_prior "
                         "(leave them unset)")
    if not isinstance(uv, torch.Tensor) or uv.dim() != 3 or uv.shape[-1] != 2:
        raise ValueError(f"uv must have shape [T, n, 2] (T frames), got "
                         f"{list(getattr(uv, 'shape', [])) or type(uv).__name__}")
    T, n = uv.shape[:2]
    N, nb = model.num_verts, model.num_betas
    if T < 1:
        raise ValueError("uv must hold at least one frame (T >= 1)")
    n_exp = check_vertex_ids(vertex_ids, N)
    check_tensor("uv", uv, (T, n_exp, 2), "T frames, n = number of model vertices or of vertex_ids, 2")
    check_tensor("K", K, (T, 3, 3), "T, 3, 3 intrinsics per frame (or one [3, 3])")
    check_intrinsics(K)
    check_tensor("R_init", R_init, (T, J, 3, 3), "T, 24, 3, 3 world rotations per frame")
    check_rotations("R_init", R_init)
    if w is not None:
        dead = check_confidences(w, (T, n), "T, n confidences per frame and vertex")
        if dead:
            raise ValueError(f"w is all zero for frames {dead}: nothing constrains their per-joint translations t")
    for name, x in (("betas_init", betas_init), ("beta_prior", o.beta_prior)):
        if x is not None:
            check_tensor(name, x, (nb,), f"num_betas={nb}: one shape shared by all frames")
    for name in ("lambda_pose", "lambda_transl", "w_beta", "w_pose"):
        x = getattr(o, name)
        if isinstance(x, torch.Tensor) and x.dim() > 0:
            raise ValueError(f"{name} must be a float >= 0 (one weight for the sequence), got a tensor of shape "
                             f"{list(x.shape)}")
        check_weight(name, x, T)
    check_pass_options(o.iters, o.linearize, o.linear_model, method=o.method, solve_dtype=o.solve_dtype)
    check_objective(o.objective, o.weight_units, o.linearize, units=("raw",))
    if o.transl_joints not in ("all", "root"):
        raise ValueError(f"transl_joints must be 'all' or 'root', got {o.transl_joints!r}")
    if 2 * n < NL:
        raise ValueError(f"{n} vertices give {2 * n} equations per frame for its {NL} frame-local unknowns "
                         f"(omega, t); use more vertices")


# ---------------------------------------------------------------- the passes
def _pose(model, R_world, beta, t0, dtype):
    r"""Posed model (no pose blend shapes) of every frame with the one shape ``beta [nb]``, skinned in chunks.

    Rest shape and joints once (shared shape); per frame the chain (:func:`pliks_ref.lbs.rigid_transforms`,
    :math:`transl = t_0 - (j_0 - R_0 j_0)`), then :math:`v_i = \sum_j \mathcal W_{ij} T_j [\tilde x_i; 1]` as one
    GEMM ``W [N, 24] @ T [24, chunk 12]``.

    Returns:
        ``(verts [T, N, 3], joints [T, 24, 3], transl [T, 3], R_rel [T, 24, 3, 3])``.
    """
    T = R_world.shape[0]
    j0, _ = root_rest_joint(model, beta[None])  # [1, 3]
    transl = model_transl(R_world[:, 0], j0, t0)  # [T, 3] (one shape: j0 [1, 3])
    R_rel = world_to_relative(R_world, model.parents)  # [T, 24, 3, 3]
    v = model.v_template.to(dtype) + blend_shapes(beta[None], model.shapedirs.to(dtype))[0]  # [N, 3]
    jr = vertices_to_joints(model.J_regressor.to(dtype), v[None])  # [1, 24, 3]
    joints, Tm = rigid_transforms(R_rel, jr.expand(T, J, 3), model.parents, transl)  # [T, 24, 3], [T, 24, 4, 4]
    W = model.weights.to(dtype)  # [N, 24]
    verts = []
    for s in range(0, T, POSE_CHUNK):
        Tc = Tm[s:s + POSE_CHUNK, :, :3, :]  # [c, 24, 3, 4]
        c = Tc.shape[0]
        Bl = (W @ Tc.permute(1, 0, 2, 3).reshape(J, c * 12)).view(-1, c, 3, 4)  # [N, c, 3, 4] = sum_j W_ij T_j
        verts.append(((Bl[..., :3] @ v[:, None, :, None])[..., 0] + Bl[..., 3]).transpose(0, 1))  # [c, N, 3]
    return torch.cat(verts), joints, transl, R_rel


def _fast_step(model, uv, K, R, b_lin, w, *, vertex_ids, options: TemporalOptions, e=None):
    """One pass's ``(omega [T, 24, 3], dbeta [nb], t [T, 24, 3])``: structured frames + block Thomas + Schur.

    ``e [T, n, 2]``: the reprojection objective's pixel residual rows' right-hand side (``uv``, ``w`` are then the
    model's projection and the Gauss-Newton weights, :func:`pliks_ref.reprojection.gauss_newton_rows`)."""
    o = options  # as _run passes them: beta_prior [nb] in the solve dtype, the smoothness weights floats
    T, nb, w_beta, bprior = uv.shape[0], model.num_betas, o.w_beta, o.beta_prior
    loc, bsl = _local_index(nb, uv.device), slice(3 * J, 3 * J + nb)
    Nf, rf = normal_equations(model, uv, K, R, b_lin.expand(T, nb), w, vertex_ids=vertex_ids,
                              linear_model=o.linear_model, w_pose=o.w_pose)
    ate = None if e is None else _image_residual(model, uv, K, R, b_lin.expand(T, nb), w, torch.zeros_like(rf),
                                                 vertex_ids=vertex_ids, linear_model=o.linear_model, e=e,
                                                 quadratic=False)  # A^T e: independent of x, formed once
    rf = rf if ate is None else rf + ate
    D = Nf[:, bsl, bsl].sum(0) + w_beta * torch.eye(nb, dtype=uv.dtype, device=uv.device)
    rz = rf[:, bsl].sum(0) + w_beta * (bprior - b_lin)
    diag, off, rs = smoothness_blocks(R, o.lambda_pose, o.lambda_transl, o.transl_joints)
    solve = chain_frames(Nf, loc, diag, off, D) if use_fused(Nf, diag, off, D) else None  # numba, no dense blocks
    fused = solve is not None
    if solve is None:  # the torch twin (differentiable; it also names the frames of a failed pivot)
        om, tt = slice(0, 3 * J), slice(3 * J + nb, 6 * J + nb)
        A = torch.cat([torch.cat([Nf[:, om, om], Nf[:, om, tt]], 2), torch.cat([Nf[:, tt, om], Nf[:, tt, tt]], 2)], 1)
        # A [T, 144, 144]: the (omega, t) rows and columns (slices: index_select on dim 2 was 10x slower)
        solve = chain_factor(A + _blockdiag(diag), off, Nf[:, loc, bsl], D)  # border C [T, 144, nb]
    y, z = solve(rf[:, loc] + rs, rz, refine=not fused)  # with autograd: the derivatives need its own step too
    # the refinement step: the image rows' residual formed per vertex (the assembled N's cancels digits)
    x = torch.cat([y[:, :3 * J], z.expand(T, nb), y[:, 3 * J:]], 1)  # [T, P] per frame, public order
    if _needs_grad(uv, K, R, b_lin, w, x):  # autograd through the residual (differentiable weights, inputs)
        img = _image_residual(model, uv, K, R, b_lin.expand(T, nb), w, x, vertex_ids=vertex_ids,
                              linear_model=o.linear_model, e=e)  # [T, P]
    else:  # the structured solver's per-vertex residual (numba when available), plus A^T e
        img = image_residual(model, uv, K, R, x, b_lin.expand(T, nb), w, vertex_ids=vertex_ids,
                             linear_model=o.linear_model)
        img = img if ate is None else img + ate
    img[:, :3 * J] = img[:, :3 * J] - o.w_pose * y[:, :3 * J]  # the pose rows sqrt(w_pose) omega = 0
    sy = smoothness_matvec(diag, off, y)  # the smoothness rows' N y
    dy, dz = solve(img[:, loc] + rs - sy, img[:, bsl].sum(0) + w_beta * (bprior - b_lin - z), refine=False)
    y, z = y + dy, z + dz
    return y[:, :3 * J].reshape(T, J, 3), z, y[:, 3 * J:].reshape(T, J, 3)


def _needs_grad(*tensors) -> bool:
    """Whether autograd records an operation on any of ``tensors`` (None entries skipped)."""
    return torch.is_grad_enabled() and any(t is not None and t.requires_grad for t in tensors)


def _image_residual(model, uv, K, R, betas, w, x, *, vertex_ids, linear_model, e=None, quadratic: bool = True):
    r"""The image rows' ``A^T (b + e - A x) [T, P]`` from the linear model's vertices,
    :math:`-\sum_i M_i^\top Q_i X_i(x)` (plus :math:`A^\top e`, the reprojection objective's pixel residual rows, when ``e`` is given; ``quadratic=False``:
    :math:`A^\top e` alone).

    Args: ``uv [T, n, 2]``, ``K [T, 3, 3]``, ``R [T, 24, 3, 3]``, ``betas [T, nb]`` (linearisation), ``w [T, n]`` or
    None, ``x [T, P]`` per-frame solutions in the public order; vertex_ids, linear_model as ``pliks.build_system``;
    ``e [T, n, 2]`` or None.
    :math:`-\nabla_x \tfrac12 \sum_{ir} (q_{ir}^\top X_i(x))^2` by autograd (kept in the graph when ``x`` needs a
    gradient); :math:`q_{ir} = w_i (K_r - u_{ir} e_3)` as in :func:`pliks_ref.pliks.build_system`.
    """
    need = torch.is_grad_enabled() and x.requires_grad
    e3 = torch.tensor([0.0, 0.0, 1.0], dtype=uv.dtype, device=uv.device)
    q = K[:, None, :2, :] - uv[..., None] * e3  # [T, n, 2, 3]
    if w is not None:
        q = q * w[:, :, None, None]
    tmpl, sd, W = model_arrays(model, vertex_ids, linear_model, uv.dtype)
    T, nb, n = x.shape[0], sd.shape[-1], sd.shape[0]
    xs = tmpl + blend_shapes(betas, sd)  # [T, n, 3] linearisation shape
    eye = torch.eye(3, dtype=uv.dtype, device=uv.device)
    with torch.enable_grad():
        xv = x if need else x.detach().requires_grad_()
        om, dbeta, t = xv[:, :3 * J].view(T, J, 3), xv[:, 3 * J:3 * J + nb], xv[:, 3 * J + nb:].view(T, J, 3)
        # X_i = sum_j W_ij ((I + [omega_j]x) R_j x~_i + R_j B_i dbeta + t_j) (pliks.linear_model_verts), as GEMMs
        Rl = (W @ ((eye + skew(om)) @ R).reshape(T, J, 9)).view(T, n, 3, 3)  # [T, n, 3, 3]
        Rb = (W @ R.reshape(T, J, 9)).view(T, n, 3, 3)
        Bd = (dbeta @ sd.reshape(n * 3, nb).T).view(T, n, 1, 3)  # [T, n, 1, 3]: B_i dbeta
        X = (Rl * xs[:, :, None, :]).sum(-1) + (Rb * Bd).sum(-1) + W @ t  # [T, n, 3]
        rho = (q * X[:, :, None, :]).sum(-1)  # [T, n, 2]
        loss = 0.5 * (rho ** 2).sum() if quadratic else rho.new_zeros(())
        if e is not None:
            loss = loss - (e * rho).sum()
        (g,) = torch.autograd.grad(loss, xv, create_graph=need)
    return -g


def _dense_system(model, uv, K, R, b_lin, w, *, vertex_ids, options: TemporalOptions, e=None):
    """The dense stacked system ``(A [T M + R_s, 144 T + nb], b)`` of one pass; columns ``[y_0 .. y_{T-1}, dbeta]``
    (``e [T, n, 2]``: added to the image rows' right-hand side, the reprojection objective)."""
    o = options
    T, nb = uv.shape[0], model.num_betas
    dt, dev = uv.dtype, uv.device
    w_beta, bprior, lp, lt, tj = o.w_beta, o.beta_prior, o.lambda_pose, o.lambda_transl, o.transl_joints
    loc, bsl = _local_index(nb, dev), slice(3 * J, 3 * J + nb)
    A1, b1 = pliks.build_system(model, uv, K, R, b_lin.expand(T, nb), w, vertex_ids=vertex_ids,
                                linear_model=o.linear_model, w_pose=o.w_pose)
    if e is not None:
        n = uv.shape[1]
        b1 = torch.cat([b1[:, :2 * n] + e.reshape(T, 2 * n), b1[:, 2 * n:]], 1)
    M, P = A1.shape[1], NL * T + nb
    rows_A, rows_b = [], []
    for f in range(T):  # image (+ pose) rows of frame f
        Af = A1.new_zeros(M, P)
        Af[:, NL * f:NL * (f + 1)] = A1[f][:, loc]
        Af[:, NL * T:] = A1[f][:, bsl]
        rows_A.append(Af), rows_b.append(b1[f])
    G = rotation_rows(R)  # [T, 24, 9, 3]
    for f in range(1, T):
        if lp > 0:  # sqrt(lp) (G_f w_f - G_{f-1} w_{f-1}) = -sqrt(lp) vec(R_f - R_{f-1})
            for j in range(J):
                Ar = A1.new_zeros(9, P)
                Ar[:, NL * f + 3 * j:NL * f + 3 * j + 3] = lp ** 0.5 * G[f, j]
                Ar[:, NL * (f - 1) + 3 * j:NL * (f - 1) + 3 * j + 3] = -lp ** 0.5 * G[f - 1, j]
                rows_A.append(Ar), rows_b.append(-lp ** 0.5 * (R[f, j] - R[f - 1, j]).reshape(9))
        if lt > 0:  # sqrt(lt) (t_fj - t_{f-1,j}) = 0
            for j in (range(J) if tj == "all" else [0]):
                Ar = A1.new_zeros(3, P)
                c = 3 * J + 3 * j
                Ar[:, NL * f + c:NL * f + c + 3] = lt ** 0.5 * torch.eye(3, dtype=dt, device=dev)
                Ar[:, NL * (f - 1) + c:NL * (f - 1) + c + 3] = -lt ** 0.5 * torch.eye(3, dtype=dt, device=dev)
                rows_A.append(Ar), rows_b.append(A1.new_zeros(3))
    if positive(w_beta):
        Ar = A1.new_zeros(nb, P)
        Ar[:, NL * T:] = w_beta ** 0.5 * torch.eye(nb, dtype=dt, device=dev)
        rows_A.append(Ar), rows_b.append(w_beta ** 0.5 * (bprior - b_lin))
    return torch.cat(rows_A), torch.cat(rows_b)


def _naive_step(model, uv, K, R, b_lin, w, *, vertex_ids, options: TemporalOptions, e=None):
    """One pass of :func:`solve_naive`: the dense stacked system and :func:`pliks_ref.pliks.solve_least_squares`."""
    T = uv.shape[0]
    A, b = _dense_system(model, uv, K, R, b_lin, w, vertex_ids=vertex_ids, options=options, e=e)
    x = pliks.solve_least_squares(A[None], b[None], options.method)[0]  # [144 T + nb]
    y = x[:NL * T].reshape(T, NL)  # [T, 144]
    return y[:, :3 * J].reshape(T, J, 3), x[NL * T:], y[:, 3 * J:].reshape(T, J, 3)


def _run(model, uv, K, R_init, w, betas_init, *, vertex_ids, options: TemporalOptions) -> TemporalResult:
    """Validate, then the Gauss-Newton passes (:func:`_fast_step`, or :func:`_naive_step` for a dense ``method``);
    rank errors get their cause."""
    if isinstance(K, torch.Tensor) and K.shape == (3, 3) and isinstance(uv, torch.Tensor) and uv.dim() == 3:
        K = K.expand(uv.shape[0], 3, 3)  # one camera for every frame
    validate_inputs(model, uv, K, R_init, w, betas_init, vertex_ids=vertex_ids, options=options)
    step = _fast_step if options.method == "structured" else _naive_step
    dt, out_dtype, nb = torch.float64, uv.dtype, model.num_betas  # float64 also for solve_dtype=float32 (solve's doc)
    uv_, K_, R = uv.to(dt), K.to(dt), R_init.to(dt)
    w_ = None if w is None else w.to(dt)
    beta0 = uv_.new_zeros(nb) if betas_init is None else betas_init.to(dt)
    bprior = uv_.new_zeros(nb) if options.beta_prior is None else options.beta_prior.to(dt)
    wt = lambda v: v.to(dt) if isinstance(v, torch.Tensor) else float(v)  # noqa: E731  (0-d tensors keep their grad)
    o = replace(options, beta_prior=bprior, **{f: wt(getattr(options, f)) for f in _WEIGHTS})
    idx = slice(None) if vertex_ids is None else vertex_ids
    T = uv.shape[0]
    beta, residuals = beta0, []
    reproj = o.objective == "reprojection"
    if reproj:  # the first pass's current model: R_init, betas_init, a rigid translation per frame
        bT = beta0.expand(T, nb)
        Xv = reprojection.posed_vertices(model, R, bT, reprojection.rigid_translation(
            model, uv_, K_, R, bT, w_, vertex_ids), vertex_ids)
    for _ in range(o.iters):
        b_lin = beta if o.linearize == "current" else beta0
        u_rows, w_rows, e = uv_, w_, None
        if reproj:  # rows at the model's projection, the pixel residual on the right-hand side
            u_rows, w_rows, _, z_ref = reprojection.gauss_newton_rows(Xv, uv_, K_, w_)
            e = z_ref[:, None, None] * (uv_ - u_rows) * (1.0 if w_ is None else w_[..., None])
        try:
            omega, dbeta, t = step(model, u_rows, K_, R, b_lin, w_rows, vertex_ids=vertex_ids, options=o, e=e)
        except RankDeficientError as e:
            if e.cause is not None:
                raise
            cause = rank_cause(model, w, e.batch, vertex_ids=vertex_ids, linear_model=o.linear_model, w_beta=o.w_beta)
            raise RankDeficientError(e.batch, "(frames) " + (cause or "an unknown has no equation (zero diagonal of "
                                                             "the normal matrix) or a frame's pivot is not positive "
                                                             "definite")) from None
        R = axis_angle_to_matrix(omega) @ R  # exact rotation update
        beta = b_lin + dbeta
        if use_fused(R, beta, t, uv_, K_, w_):  # posing and report in one numba pass
            verts, joints, transl, rms, zmin = pose_report(model, R, beta.expand(T, nb), t[:, 0], vertex_ids, uv_,
                                                           w_, K_)
            pose = relative_pose(model, R)[1]
        else:
            verts, joints, transl, R_rel = _pose(model, R, beta, t[:, 0], dt)
            pose = matrix_to_axis_angle(R_rel)
            z = verts[:, idx, 2]
            uv_hat = (K_[:, None, :2] @ verts[:, idx, :, None])[..., 0] / z.abs().clamp_min(1e-12)[..., None]
            err2 = ((uv_hat - uv_) ** 2).sum(-1)  # [T, n]
            ms = err2.mean(-1) if w_ is None else (w_ * err2).sum(-1) / w_.sum(-1)
            rms, zmin = ms.clamp_min(1e-300).sqrt(), z.amin(-1)
        Xv = verts[:, idx]  # [T, n, 3]
        if o.check_front and (zmin <= 0).any():
            bad = (zmin <= 0).nonzero().flatten().tolist()
            raise ValueError(f"the solved body has vertices behind the camera (z <= 0) in frames {bad}: uv, K and "
                             f"R_init are inconsistent")
        residuals.append(rms)
    cast = lambda x: x.to(out_dtype)  # noqa: E731
    return TemporalResult(pose=cast(pose), R_world=cast(R), betas=cast(beta.expand(T, nb)),
                          transl=cast(transl), verts=cast(verts), joints=cast(joints), t=cast(t),
                          residuals=cast(torch.stack(residuals, -1)), beta=cast(beta))


def solve(model, uv: torch.Tensor, K: torch.Tensor, R_init: torch.Tensor, w: torch.Tensor | None = None,
          betas_init: torch.Tensor | None = None, *, vertex_ids: torch.Tensor | None = None,
          options: TemporalOptions | None = None, **option_kw) -> TemporalResult:
    r"""Temporal PLIKS: per-frame pose and translation, one shared shape, smooth in time (module docstring).

    .. math::
        \min\ \sum_f \sum_i w_{fi}^2 \|(\hat K_{f,0:2} - u_{fi} e_3^\top) X_{fi}\|^2
        + \lambda_\theta \sum_{f\ge1} \|R_f - R_{f-1}\|_F^2 + \lambda_t \sum_{f\ge1}\|t_f - t_{f-1}\|^2
        + \omega_\beta \|\beta - \beta_{prior}\|^2 + \omega_\theta \sum_f \|\omega_f\|^2

    Each pass: the frames' structured normal equations, the smoothness blocks, block Thomas along the frames
    with a Schur complement on :math:`\delta\beta` (:func:`chain_solve`); updates as :func:`pliks_ref.pliks.solve`.
    For T = 1 and :math:`\lambda = 0` it is ``pliks.solve`` with the same arguments.

    The options are keywords (the fields of :class:`~pliks_ref.system.TemporalOptions`) or one
    ``options=TemporalOptions(...)``; giving both raises ``TypeError``.

    Args:
        model: :class:`~pliks_ref.body_model.BodyModel`.
        uv: ``[T, n, 2]`` pixels of the used vertices per frame; K: ``[T, 3, 3]`` or one ``[3, 3]``.
        R_init: ``[T, 24, 3, 3]`` initial world (camera-frame) rotations per frame.
        w: ``[T, n]`` confidences (default ones). betas_init, beta_prior: ``[nb]`` (default zeros).
        vertex_ids: optional ``[n]`` vertex indices of ``uv``'s vertices (default all N).
        options: a :class:`~pliks_ref.system.TemporalOptions`, instead of the keywords below.
        lambda_pose, lambda_transl: smoothness weights :math:`\lambda_\theta, \lambda_t` (floats >= 0 or 0-d
            tensors, differentiable, as ``w_beta`` and ``w_pose``).
        w_beta: shape prior weight (once for the sequence); w_pose: per-frame stabilisation weight.
        iters: passes (default 3); linearize, linear_model, check_front: as ``pliks.solve``.
        solve_dtype: accepted for symmetry with ``pliks.solve``; the system is always assembled and solved in
            float64 (in float32 the chain's Schur complement on the shared shape loses its digits), outputs in
            ``uv``'s dtype.
        transl_joints: ``"all"`` (smooth every joint's free translation) or ``"root"`` (module docstring).
        method: ``"structured"`` (default) or a dense method (:func:`solve_naive`).

    Returns:
        :class:`TemporalResult`: ``PliksResult`` fields with batch dimension T (``betas [T, nb]`` rows identical) and
        ``beta [nb]``; ``residuals [T, iters]``.
    """
    opts = make_options(TemporalOptions, options, option_kw, "solve")
    return _run(model, uv, K, R_init, w, betas_init, vertex_ids=vertex_ids, options=opts)


def solve_naive(model, uv, K, R_init, w=None, betas_init=None, *, vertex_ids=None,
                options: TemporalOptions | None = None, **option_kw) -> TemporalResult:
    """:func:`solve` with the dense stacked system (:func:`_dense_system`, small T): the reference. ``method``:
    ``"cholesky"`` (the default, also for ``"structured"``), ``"lstsq"`` or ``"qr"``; the rest as :func:`solve`."""
    opts = make_options(TemporalOptions, options, option_kw, "solve_naive")
    if opts.method == "structured":
        opts = replace(opts, method="cholesky")
    return _run(model, uv, K, R_init, w, betas_init, vertex_ids=vertex_ids, options=opts)

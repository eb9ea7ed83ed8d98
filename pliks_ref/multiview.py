r"""Multi-view PLIKS: one body in one world frame from the 2D vertices seen by C calibrated cameras.

The paper's conclusion names multi-view systems as an extension; this is it. Camera :math:`c` has
intrinsics :math:`K_c` and world-to-camera extrinsics :math:`(R_c, t_c)`, :math:`X^c = R_c X + t_c`.
The unknowns stay those of single-view :mod:`pliks_ref.pliks`,
:math:`x = [\omega_{0..23}\ (72),\ \delta\beta\ (n_\beta),\ t_{0..23}\ (72)]`, all in the world frame, and the
linear model :math:`X_i = c_i + M_i x` is unchanged. Every view adds the DLT rows of its pixels for
:math:`X^c_i`, i.e. the single-view rows with the 3x4 projection :math:`P_c = K_c [R_c \mid t_c]`
in place of :math:`K [I \mid 0]`:

.. math::
    w_{ci}\,(K_{c,r} - u_{cir} e_3)^\top (R_c X_i + t_c) = 0, \qquad r = 0, 1,

still linear in :math:`x` because :math:`R_c, t_c` are known. Confidences are per view and vertex
(``w [B, C, n]``; a vertex occluded in a view gets :math:`w = 0` there).

**The reduction to single-view systems** (exact, any skinning weights). Since
:math:`R_c [\omega]_\times R_j = [R_c\omega]_\times R_c R_j`, the camera-frame linear model is the
single-view one around the rotations :math:`R'_j = R_c \tilde R_j` with unknowns
:math:`x' = T_c x`, :math:`T_c = \mathrm{blockdiag}(I_{24} \otimes R_c,\ I_{n_\beta},\ I_{24} \otimes R_c)`
(:math:`\omega_j \mapsto R_c\omega_j`, :math:`t_j \mapsto R_c t_j`), plus the constant :math:`t_c`. With
:math:`(A'_c, b'_c)` the single-view system of view :math:`c` (``uv_c``, ``K_c``, :math:`R'`):

.. math::
    A_c = A'_c T_c, \quad b_c = b'_c - [q_{cir}^\top t_c]_{ir}, \qquad
    N = \sum_c T_c^\top A'^\top_c A'_c T_c, \quad
    A^\top b = \sum_c T_c^\top \big(A'^\top_c b'_c - \textstyle\sum_i M'^\top_i Q_{ci} t_c\big)

so the structured solver's moments and assembly (:mod:`pliks_ref.fast`, pure torch) run unchanged on the
``B*C`` single-view systems, and :math:`T_c` (3x3 blocks, exact) is applied to their normal equations. The
:math:`t_c` term is split for accuracy (:mod:`pliks_ref.fast.views`): the single-view unknowns are shifted,
:math:`t'_j = R_c t_j + t_c` (so the refinement step's residual is formed from the camera-frame vertices, with no
cancellation), and the few-ulp remainder :math:`(1 - \sum_j \mathcal W_{ij}) t_c` (float32 SMPL weights miss 1 by
3e-8) is added back exactly. That is the differentiable path.

**The world-frame rows** (the fused numba path, :mod:`pliks_ref.fast.views_kernels`). View c's rows of vertex i are
:math:`g^\top X_i + o` in the world frame (:math:`g = R_c^\top q_{cir}`, :math:`o = q_{cir}^\top t_c`); summed over
the views they are :math:`X_i^\top Q_i X_i + 2 l_i^\top X_i` + const, which the Cholesky factor of
:math:`Q_i = \sum g g^\top` turns into three rows with offsets. One pass of the single-view moments over those rows
gives :math:`N` and :math:`A^\top b` directly, so C views cost about one single-view solve plus a pass over the
views (4 views, batch 64: 543–778 fits/s against 671–1,206 for single-view ``pliks.solve`` on 2 cores,
``benchmarks/bench_multiview.py``). The stacked :math:`A` is never built; :func:`build_system` builds it
(:func:`pliks_ref.pliks.build_system` per view, then :math:`A'_c T_c`) for the reference :func:`solve_naive`.

**Not supported**: the depth prior / depth constraint of single-view ``solve`` (``w_depth``,
``depth_prior``) is camera-specific and C >= 2 calibrated views fix the depth already: passing it
raises ``ValueError``. The batch is solved in chunks of ``VIEWS_CHUNK`` views (:mod:`pliks_ref.fast.views`).

**Initialisation.** ``R_init`` is in the world frame. ARE on one view gives camera-frame rotations;
:func:`world_rotations` turns them into world ones (:math:`R = R_c^\top R^{cam}`) and :func:`are_init`
picks the view with the largest total confidence (``"best"``, default) or takes the weighted chordal
mean of all views' world rotations (``"mean"``, below).
"""
from __future__ import annotations

from dataclasses import replace

import torch

from . import pliks
from .camera import check_intrinsics
from .checks import (RankDeficientError, check_confidences, check_objective, check_pass_options, check_rotations,
                     check_tensor, check_vertex_ids, check_weight, rank_cause)
from .fast import rotate_unknowns, solve_views_structured, views_normal_equations
from .system import (J, MultiviewOptions, PliksResult, SolveOptions, make_options, num_unknowns, positive,
                     regulariser_rows)

__all__ = ["solve", "solve_naive", "build_system", "normal_equations", "world_rotations", "are_init",
           "look_at", "project_views", "validate_inputs", "MultiviewOptions"]


# ---------------------------------------------------------------- cameras and initialisation
def look_at(centre: torch.Tensor, target: torch.Tensor, down=(0.0, 1.0, 0.0)) -> tuple[torch.Tensor, torch.Tensor]:
    r"""World-to-camera extrinsics of OpenCV cameras at ``centre`` looking at ``target``.

    .. math::
        z_c = \frac{p - o}{\|p - o\|},\ x_c = \frac{d \times z_c}{\|d \times z_c\|},\ y_c = z_c \times x_c,
        \qquad R = [x_c; y_c; z_c],\ t = -R\,o

    Args:
        centre: ``[..., 3]`` camera centres :math:`o`; target: ``[..., 3]`` points :math:`p` looked at.
        down: the world direction :math:`d` that should point down in the image (not parallel to the view).

    Returns:
        ``(R [..., 3, 3], t [..., 3])`` with :math:`X^c = R X + t`.
    """
    d = torch.as_tensor(down, dtype=centre.dtype, device=centre.device).expand_as(centre)
    z = torch.nn.functional.normalize(target - centre, dim=-1)
    x = torch.nn.functional.normalize(torch.linalg.cross(d, z, dim=-1), dim=-1)
    R = torch.stack([x, torch.linalg.cross(z, x, dim=-1), z], -2)  # rows x_c, y_c, z_c
    return R, -(R @ centre[..., None])[..., 0]


def project_views(X: torch.Tensor, K: torch.Tensor, R_cam: torch.Tensor,
                  t_cam: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Pixels and depths of world points in every view, :math:`u = \pi(K_c (R_c X + t_c))`.

    Args:
        X: ``[B, n, 3]`` world points; K, R_cam: ``[B, C, 3, 3]``; t_cam: ``[B, C, 3]``.

    Returns:
        ``(uv [B, C, n, 2], z [B, C, n])``.
    """
    Xc = torch.einsum("bcij,bnj->bcni", R_cam, X) + t_cam[:, :, None]  # [B, C, n, 3] camera frames
    p = torch.einsum("bcij,bcnj->bcni", K, Xc)  # [B, C, n, 3]
    return p[..., :2] / p[..., 2:], Xc[..., 2]


def world_rotations(R_cam_frame: torch.Tensor, R_cam: torch.Tensor) -> torch.Tensor:
    r"""World rotations :math:`\tilde R_j = R_c^\top R^{cam}_j` from one view's camera-frame (ARE) rotations.

    Args:
        R_cam_frame: ``[B, 24, 3, 3]`` rotations in view c's camera frame (e.g. ARE on that view's lifted vertices).
        R_cam: ``[B, 3, 3]`` that view's world-to-camera rotation.

    Returns:
        ``[B, 24, 3, 3]`` world rotations (``R_init`` of :func:`solve`).
    """
    return R_cam.transpose(-1, -2)[:, None] @ R_cam_frame


def are_init(R_views: torch.Tensor, R_cam: torch.Tensor, weights: torch.Tensor | None = None,
             combine: str = "best") -> torch.Tensor:
    r"""World ``R_init`` from every view's camera-frame ARE rotations.

    * ``"best"`` (default): :func:`world_rotations` of the view with the largest weight (ties: the first);
    * ``"mean"``: per joint the weighted chordal mean
      :math:`\tilde R = \arg\min_{R \in SO(3)} \sum_c a_c \|R - R_c^\top R^{(c)}\|_F^2 = \mathrm{polar}(\sum_c a_c
      R_c^\top R^{(c)})` (SVD, det fixed to +1). Justification: the views' ARE errors come mostly from the
      lifting depth, which is wrong along each view's own optical axis, so they are roughly independent
      between views and the mean (the maximum-likelihood rotation for isotropic noise) averages them
      down; its weakness is a view with a grossly wrong (e.g. mirrored) segment, which pulls the mean
      where ``"best"`` would ignore it.

    Args:
        R_views: ``[B, C, 24, 3, 3]`` camera-frame rotations of each view.
        R_cam: ``[B, C, 3, 3]`` world-to-camera rotations.
        weights: ``[B, C]`` per-view weights (e.g. ``w.sum(-1)`` of :func:`solve`'s ``w [B, C, n]``), or
            ``[B, C, 24]`` per joint (e.g. each segment's confidence sum); default equal.
        combine: ``"best"`` or ``"mean"``.

    Returns:
        ``[B, 24, 3, 3]`` world rotations.

    Raises:
        ValueError: ``combine`` unknown, or ``weights`` not ``[B, C]`` / ``[B, C, 24]``, not finite, negative, or
        all zero over the views for some body (and joint).
    """
    B, C = R_views.shape[:2]
    if combine not in ("best", "mean"):
        raise ValueError(f"combine must be 'best' or 'mean', got {combine!r}")
    if weights is not None:
        if not isinstance(weights, torch.Tensor) or tuple(weights.shape) not in ((B, C), (B, C, J)):
            raise ValueError(f"weights must have shape [B, C] = [{B}, {C}] (per view) or [{B}, {C}, 24] (per view and "
                             f"joint), got {list(getattr(weights, 'shape', [])) or type(weights).__name__}")
        if not bool(torch.isfinite(weights).all()) or bool((weights < 0).any()):
            raise ValueError("weights must be finite and >= 0")
        dead = (weights.sum(1) <= 0).reshape(B, -1).any(-1).nonzero().flatten().tolist()
        if dead:
            raise ValueError(f"weights are all zero over the views for batch elements {dead}: no view to take the "
                             f"rotations from")
    Rw = R_cam.transpose(-1, -2)[:, :, None] @ R_views  # [B, C, 24, 3, 3] world rotations per view
    a = torch.ones(B, C, dtype=Rw.dtype, device=Rw.device) if weights is None else weights.to(Rw.dtype)
    a = a[..., None].expand(B, C, J) if a.dim() == 2 else a  # [B, C, 24]
    if combine == "best":
        best = a.argmax(1)  # [B, 24] (first maximum)
        return torch.gather(Rw, 1, best[:, None, :, None, None].expand(B, 1, J, 3, 3))[:, 0]
    M = (a[..., None, None] * Rw).sum(1)  # [B, 24, 3, 3]
    U, _, Vh = torch.linalg.svd(M)
    D = torch.ones(B, J, 3, dtype=M.dtype, device=M.device)
    D[..., 2] = torch.linalg.det(U @ Vh).sign()
    return U @ (D[..., None] * Vh)


# ---------------------------------------------------------------- input checks
def _expand_rig(uv, K, R_cam, t_cam):
    """One rig for the whole batch: ``K``/``R_cam`` ``[C, 3, 3]`` and ``t_cam`` ``[C, 3]`` -> with a batch dimension.

    Raises ``ValueError`` for such a rig when ``B == C > 1`` (it would read as well as one camera per body).
    """
    if isinstance(uv, torch.Tensor) and uv.dim() == 4:
        B, C = uv.shape[:2]
        for name, x, d in (("K", K, 3), ("R_cam", R_cam, 3), ("t_cam", t_cam, 2)):
            if B == C > 1 and isinstance(x, torch.Tensor) and x.dim() == d:
                raise ValueError(f"{name} of shape {list(x.shape)} is ambiguous for B = C = {B} (one rig [C, ...] or "
                                 f"one camera per body [B, ...]): give it as [B, C{', 3' * (d - 1)}] (one rig for "
                                 f"every body: {name}.expand({B}, *{name}.shape))")
        ex = lambda x, d: x.expand(B, *x.shape) if isinstance(x, torch.Tensor) and x.dim() == d else x  # noqa: E731
        K, R_cam, t_cam = ex(K, 3), ex(R_cam, 3), ex(t_cam, 2)
    return K, R_cam, t_cam


def validate_inputs(model, uv, K, R_cam, t_cam, R_init, w=None, betas_init=None, *, vertex_ids=None,
                    options: MultiviewOptions) -> None:
    """Every check of :func:`solve`'s arguments (shapes, finiteness, rotations, weights); raises naming the argument.

    The single-view checks of :func:`pliks_ref.checks.validate_inputs` for the shared arguments, per view
    where the argument has a view dimension; the equation count is ``2 n C`` image rows.

    Args:
        model, uv ``[B, C, n, 2]``, K, R_cam ``[B, C, 3, 3]``, t_cam ``[B, C, 3]``, R_init ``[B, 24, 3, 3]``,
        w ``[B, C, n]``, betas_init ``[B, nb]``, vertex_ids ``[n]``: as :func:`solve` (rigs with a batch dimension);
        options: the :class:`~pliks_ref.system.MultiviewOptions`.
    """
    o = options
    if positive(o.w_depth) or o.depth_prior is not None:
        raise ValueError("multi-view solve does not support depth_prior / w_depth: the root depth is camera-specific "
                         "and C >= 2 calibrated views determine it (for C = 1 use pliks_ref.pliks.solve)")
    if not (isinstance(o.w_joint, (int, float)) and o.w_joint == 0):
        raise ValueError(f"multi-view solve does not support w_joint (the joint-consistency rows; leave it 0), got "
                         f"{o.w_joint!r}")
    if not isinstance(uv, torch.Tensor) or uv.dim() != 4 or uv.shape[-1] != 2:
        raise ValueError(f"uv must have shape [B, C, n, 2], got {list(getattr(uv, 'shape', [])) or type(uv).__name__}")
    B, C, n = uv.shape[:3]
    N, nb = model.num_verts, model.num_betas
    if C < 1:
        raise ValueError("uv must hold at least one view (C >= 1)")
    n_exp = check_vertex_ids(vertex_ids, N)
    check_tensor("uv", uv, (B, C, n_exp, 2), "B, C views, n = number of model vertices or of vertex_ids, 2")
    check_tensor("K", K, (B, C, 3, 3), "B, C, 3, 3 intrinsics per view (or one rig [C, 3, 3])")
    check_intrinsics(K)
    check_tensor("R_cam", R_cam, (B, C, 3, 3), "B, C, 3, 3 world-to-camera rotations (or one rig [C, 3, 3])")
    check_rotations("R_cam", R_cam, "view", "Check the rig's world-to-camera rotations")
    check_tensor("t_cam", t_cam, (B, C, 3), "B, C, 3 world-to-camera translations (or one rig [C, 3])")
    check_tensor("R_init", R_init, (B, J, 3, 3), "B, 24, 3, 3 world rotations")
    check_rotations("R_init", R_init)
    if w is not None:
        dead = check_confidences(w, (B, C, n), "B, C, n confidences per view and vertex")
        if dead:
            raise ValueError(f"w is all zero (in every view) for batch elements {dead}: nothing constrains the "
                             f"per-joint translations t")
    for name, x in (("betas_init", betas_init), ("beta_prior", o.beta_prior)):
        if x is not None:
            check_tensor(name, x, (B, nb), f"B, num_betas={nb}")
    for name in ("w_beta", "w_pose", "w_prior"):
        check_weight(name, getattr(o, name), B)
    if o.pose_prior is not None:
        check_tensor("pose_prior", o.pose_prior, (B, J, 3), "B, 24, 3 relative axis-angle")
    check_pass_options(o.iters, o.linearize, o.linear_model, method=o.method, solve_dtype=o.solve_dtype)
    check_objective(o.objective, o.weight_units, o.linearize, allowed=("algebraic",), units=("raw",))
    rows = 2 * n * C + (nb if positive(o.w_beta) else 0) + (3 * J if positive(o.w_pose) else 0) \
        + (3 * (J - 1) if positive(o.w_prior) else 0)
    if rows < num_unknowns(nb):
        raise ValueError(f"{n} vertices in {C} views give {rows} equations for {num_unknowns(nb)} unknowns; use more "
                         f"vertices, views or regularisers")


# ---------------------------------------------------------------- the systems
def normal_equations(model, uv, K, R_cam, t_cam, R_world, betas=None, w=None, vertex_ids=None,
                     linear_model="blended", fused: bool | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """``(N [B, P, P], rhs [B, P])``: ``A^T A`` and ``A^T b`` of :func:`build_system`'s image rows (no regulariser
    rows), never building ``A``: :func:`pliks_ref.fast.views.views_normal_equations` (its docstring has the maths and
    the arguments)."""
    return views_normal_equations(model, uv, K, R_cam, t_cam, R_world, betas, w, vertex_ids=vertex_ids,
                                  linear_model=linear_model, fused=fused)


def build_system(model, uv, K, R_cam, t_cam, R_world, betas=None, w=None, vertex_ids=None, linear_model="blended",
                 w_beta=0.0, beta_prior=None, w_pose=0.0) -> tuple[torch.Tensor, torch.Tensor]:
    r"""The dense stacked system ``(A [B, 2nC + R, P], b)``: per view :math:`A_c = A'_c T_c,\ b_c = b'_c - q^\top t_c`.

    :math:`(A'_c, b'_c)` = :func:`pliks_ref.pliks.build_system` of view c around :math:`R_c \tilde R`; rows ordered
    view-major, then as in the single-view system; the regulariser rows (shape, pose) follow once.
    Arguments as in :func:`normal_equations` and :func:`solve`.
    """
    B, C, n = uv.shape[:3]
    dt, nb = uv.dtype, model.num_betas
    R = R_world.to(dt)
    bl = torch.zeros(B, nb, dtype=dt, device=uv.device) if betas is None else betas.to(dt)
    rows_A, rows_b = [], []
    for c in range(C):
        Rc, tc, Kc = R_cam[:, c].to(dt), t_cam[:, c].to(dt), K[:, c].to(dt)
        wc = None if w is None else w[:, c].to(dt)
        A1, b1 = pliks.build_system(model, uv[:, c], Kc, Rc[:, None] @ R, bl, wc, vertex_ids=vertex_ids,
                                    linear_model=linear_model)
        Kt = (Kc @ tc[..., None])[..., 0]  # [B, 3]
        qt = Kt[:, None, :2] - uv[:, c] * tc[:, None, 2:]  # [B, n, 2]: (K_r - u_r e3)^T t_c
        if wc is not None:
            qt = qt * wc[..., None]
        rows_A.append(rotate_unknowns(A1.transpose(1, 2), Rc, nb, True).transpose(1, 2))  # A' T_c
        rows_b.append(b1 - qt.reshape(B, 2 * n))
    Ar, br = regulariser_rows(model, R, bl, num_unknowns(nb),
                              options=SolveOptions(w_beta=w_beta, beta_prior=beta_prior, w_pose=w_pose, w_joint=0.0,
                                                   weight_units="raw"))
    if Ar is not None:
        rows_A.append(Ar), rows_b.append(br)
    return torch.cat(rows_A, 1), torch.cat(rows_b, 1)


# ---------------------------------------------------------------- solvers
def _checked(model, uv, K, R_cam, t_cam, R_init, w=None, betas_init=None, *, vertex_ids,
             options: MultiviewOptions):
    """Validate, then :func:`pliks_ref.fast.solve_views_structured` (a dense ``method``: the dense pass of
    :func:`build_system`); rank errors get their cause."""
    o = options
    K, R_cam, t_cam = _expand_rig(uv, K, R_cam, t_cam)
    validate_inputs(model, uv, K, R_cam, t_cam, R_init, w, betas_init, vertex_ids=vertex_ids, options=o)
    if uv.shape[0] == 0:  # an empty batch: empty results of the right shapes
        e = lambda *s: uv.new_zeros((0,) + s)  # noqa: E731
        return PliksResult(pose=e(J, 3), R_world=e(J, 3, 3), betas=e(model.num_betas), transl=e(3),
                           verts=e(model.num_verts, 3), joints=e(J, 3), t=e(J, 3), residuals=e(o.iters))

    def dense_step(uv_, K_, Rc, tc, R, b_lin, w_, options):  # the stacked A and pliks.solve_least_squares
        A, b = build_system(model, uv_, K_, Rc, tc, R, b_lin, w_, vertex_ids=vertex_ids,
                            linear_model=options.linear_model, w_beta=options.w_beta, beta_prior=options.beta_prior,
                            w_pose=options.w_pose)
        return pliks.solve_least_squares(A, b, options.method)

    try:
        return solve_views_structured(model, uv, K, R_cam, t_cam, R_init, w, betas_init, vertex_ids=vertex_ids,
                                      options=o, step=None if o.method == "structured" else dense_step)
    except RankDeficientError as e:  # name the cause from each vertex's largest confidence over the views
        if e.cause is not None:
            raise
        cause = rank_cause(model, None if w is None else w.amax(1), e.batch, vertex_ids=vertex_ids,
                           linear_model=o.linear_model, w_beta=o.w_beta)
        raise RankDeficientError(e.batch, cause) from None


def solve(model, uv: torch.Tensor, K: torch.Tensor, R_cam: torch.Tensor, t_cam: torch.Tensor, R_init: torch.Tensor,
          w: torch.Tensor | None = None, *, vertex_ids: torch.Tensor | None = None,
          betas_init: torch.Tensor | None = None, options: MultiviewOptions | None = None,
          **option_kw) -> PliksResult:
    r"""Multi-view PLIKS: pose, shape and world translation from C calibrated views (structured; never builds A).

    .. math::
        \min_{\omega, \delta\beta, t}\ \sum_c \sum_i w_{ci}^2 \big\|(K_{c,0:2} - u_{ci} e_3^\top)
        (R_c X_i(\omega, \delta\beta, t) + t_c)\big\|^2 + \omega_\beta \|\beta - \beta_{prior}\|^2
        + \omega_\theta \|\omega\|^2

    The passes, updates and ``linearize`` / ``linear_model`` are those of :func:`pliks_ref.pliks.solve`; each pass
    solves the summed normal equations (module docstring) by Jacobi-scaled Cholesky with one step of iterative
    refinement. For C = 1 and identity extrinsics it is single-view ``pliks.solve(method="structured")``.
    The options are keywords (the fields of :class:`~pliks_ref.system.MultiviewOptions`) or one
    ``options=MultiviewOptions(...)``; giving both raises ``TypeError``.

    Args:
        model: :class:`~pliks_ref.body_model.BodyModel`.
        uv: ``[B, C, n, 2]`` pixels of the used vertices in each view's image.
        K: ``[B, C, 3, 3]`` intrinsics (or one rig ``[C, 3, 3]``); R_cam: ``[B, C, 3, 3]`` (or ``[C, 3, 3]``)
            world-to-camera rotations; t_cam: ``[B, C, 3]`` (or ``[C, 3]``) translations, :math:`X^c = R_c X + t_c`.
            A rig without the batch dimension is refused (``ValueError``) when ``B == C > 1``: it is ambiguous.
        R_init: ``[B, 24, 3, 3]`` initial world rotations (:func:`are_init`).
        w: ``[B, C, n]`` confidences >= 0 per view and vertex (default ones; 0 = not seen in that view).
        vertex_ids: optional ``[n]`` vertex indices of ``uv``'s vertices (default all N).
        betas_init: ``[B, nb]`` initial shape (default zeros).
        options: a :class:`~pliks_ref.system.MultiviewOptions`, instead of the keywords below.
        iters: passes (default 3); w_beta, beta_prior, w_pose: as in :func:`pliks_ref.pliks.solve`.
        linearize, linear_model, solve_dtype: as in :func:`pliks_ref.pliks.solve`.
        check_front: raise if a vertex with w > 0 in a view ends up behind that camera.
        fused: None = numba kernels when possible, False = pure torch (differentiable path).
        method: ``"structured"`` (default) or a dense method (:func:`solve_naive`).
        depth_prior, w_depth, w_joint: not supported (module docstring): raise ``ValueError`` when given.

    Returns:
        :class:`~pliks_ref.system.PliksResult` in the world frame (``residuals``: the w-weighted RMS
        reprojection error in pixels over all views and vertices, per pass).
    """
    opts = make_options(MultiviewOptions, options, option_kw, "solve")
    return _checked(model, uv, K, R_cam, t_cam, R_init, w, betas_init, vertex_ids=vertex_ids, options=opts)


def solve_naive(model, uv, K, R_cam, t_cam, R_init, w=None, *, vertex_ids=None, betas_init=None,
                options: MultiviewOptions | None = None, **option_kw) -> PliksResult:
    """:func:`solve` with the dense stacked system (:func:`build_system`) and
    :func:`pliks_ref.pliks.solve_least_squares`: the reference. ``method``: ``"cholesky"`` (the default, also for
    ``"structured"``), ``"lstsq"`` or ``"qr"``; the other arguments as :func:`solve`."""
    opts = make_options(MultiviewOptions, options, option_kw, "solve_naive")
    if opts.method == "structured":
        opts = replace(opts, method="cholesky")
    return _checked(model, uv, K, R_cam, t_cam, R_init, w, betas_init, vertex_ids=vertex_ids, options=opts)

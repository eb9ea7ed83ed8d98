r"""PLIKS, the Pseudo-Linear Inverse Kinematic Solver (paper Sec. 3.2, Eqs. 5-7).

Given image points :math:`u_i = (u_i, v_i)` of (a subset of) the body's vertices, confidences
:math:`w_i`, intrinsics :math:`\hat K` and initial world rotations :math:`\tilde R_j` (from ARE),
solve for a rotation correction :math:`\omega_j`, a shape (increment) :math:`\delta\beta` and a
free translation :math:`t_j` per joint from the **linear model**

.. math::
    X_i = \sum_j \mathcal W_{ij}\big[(I + [\omega_j]_\times)\tilde R_j \tilde x_i + t_j\big]
          + \sum_j \mathcal W_{ij} \tilde R_j \mathbf B_i\, \delta\beta,
    \qquad \tilde x_i = \bar x_i + \mathbf B_i \beta_{lin}

(``linear_model="blended"``, the official code; ``"segment"`` uses only vertex i's own segment
k, i.e. the weights replaced by one-hot segment weights: the paper's Eq. 6 read literally).
Each vertex gives two DLT rows (Eq. 7), linear in the unknowns
:math:`x = [\omega_{0..23}\ (72),\ \delta\beta\ (n_\beta),\ t_{0..23}\ (72)]`:

.. math::
    w_i\,(\hat K_{0} - u_i e_3)^\top X_i = 0, \qquad w_i\,(\hat K_{1} - v_i e_3)^\top X_i = 0

(for :math:`\hat K = [[f_x, s, c_x], [0, f_y, c_y], [0, 0, 1]]` these are
:math:`f_x X + s Y + (c_x - u) Z = 0` and :math:`f_y Y + (c_y - v) Z = 0`; the general form
also covers rotated crops). A row's residual is :math:`w_i Z_i (\hat u_i - u_i)`: depth times
the reprojection error in pixels.

These are the rows of ``objective="algebraic"`` (``preset="paper"`` / ``"dlt"``). With noisy pixels they are biased:
:math:`u_i` sits inside :math:`A`, so the noise adds :math:`2\sigma^2 \sum_i w_i^2 Z_i^2` to the objective and the
body comes out smaller and nearer. The default, ``objective="reprojection"``, builds the same rows at the model's own
projection :math:`\hat u_i` with weights :math:`w_i \bar Z / Z_i` and puts the pixel residual
:math:`u_i - \hat u_i` on the right-hand side: a Gauss-Newton step on the reprojection error per pass, with the
joint-consistency rows on (``w_joint = 1``, image units) and the first pass started from a rigid translation fit
(:mod:`pliks_ref.reprojection`; docs/departures.md, docs/results/noise.md).

Optional regularisation rows (off in the paper's preset; the least-squares objective gains
:math:`\omega\,\|\cdot\|^2`, i.e. **rows are** :math:`\sqrt{\omega}\,(\cdot)`; to mimic code
that appends rows :math:`\omega(\cdot)`, pass :math:`\omega^2`):

* shape: :math:`\sqrt{\omega_\beta}\,(\beta_{lin} + \delta\beta - \beta_{prior})` (paper's :math:`\omega_\beta\|\beta\|`);
* pose (stabilisation, appendix): :math:`\sqrt{\omega_\theta}\,\omega` (pulls each pass's correction to 0);
* depth (appendix, translation constraint): :math:`\sqrt{\omega_t}\,(z_{root} - z_{prior})`, with
  :math:`z_{root}` the posed root joint's depth (``depth_target="joint"``, default; compare with
  another fit's ``joints[:, 0, 2]``) or the root's skinning translation :math:`t_{0,z}`
  (``"t"``, the appendix literally);
* joint consistency (not in the paper): :math:`\sqrt{\omega_J}\,(R_c j_c + t_c - R_p j_c - t_p)` for every joint
  :math:`c` with parent :math:`p`, linearised (:func:`pliks_ref.system.joint_rows`): the free per-joint
  translations of Eq. 6 tied to the kinematic tree, so that a segment's pixels also inform its neighbours.

Scale of the weights: the image rows are in metres x pixels (:math:`w Z` times a pixel error) and
there are 2n of them, so a raw regulariser weight's strength depends on n, the depth and the focal length
of :math:`\hat K` (a crop's K has a much smaller f than the full image's); ``weight_units="image"`` (the default)
rescales the weights so that they do not (:func:`pliks_ref.reprojection.raw_weights`).

Singular systems: every joint needs weighted vertices (its :math:`\omega_j, t_j` have no other
equation), and the shape space must not contain rigid motions of the segments (true for SMPL; the
stock toy model's affine shape fields do, use ``w_beta > 0`` there). :func:`solve_least_squares`
raises a ``ValueError`` naming the batch elements instead of returning garbage.

From exact pixels ``linearize="current"`` converges quadratically to round-off, ``"template"`` (the paper) only
linearly, and ``linear_model="segment"`` cannot fit blended skinning at all (the algebraic DLT error then prefers a
smaller, nearer body): ``notebooks/03_linearised_rotation.ipynb`` measures and asserts all three.

Derived in ``notebooks/03_linearised_rotation.ipynb`` (the linear model, blended vs segment, convergence) and
``notebooks/04_dlt_system.ipynb`` (the system A x = b, its structure and regularisers); the structured
assembly that never builds A is :mod:`pliks_ref.fast`; what every solver shares: :mod:`pliks_ref.system`,
:mod:`pliks_ref.checks`.
"""
from __future__ import annotations

import torch

from .are import world_to_relative
from .fast import solve_structured
from .lbs import blend_shapes, lbs
from . import reprojection
from .checks import BehindCameraError, RankDeficientError, rank_cause, singular_error, validate_inputs
from .rotations import axis_angle_to_matrix, matrix_to_axis_angle, skew
from .system import (J, PliksResult, SolveOptions, cast_inputs, few_threads, make_options, model_arrays, model_transl,
                     num_unknowns, positive, regulariser_rows, root_rest_joint, unpack)

__all__ = ["PliksResult", "SolveOptions", "num_unknowns", "unpack", "build_system", "linear_model_verts",
           "pose_from_solution", "solve_least_squares", "solve"]


def build_system(model, uv: torch.Tensor, K: torch.Tensor, R_world: torch.Tensor, betas: torch.Tensor | None = None,
                 w: torch.Tensor | None = None, vertex_ids: torch.Tensor | None = None, linear_model: str = "blended",
                 w_beta=0.0, beta_prior: torch.Tensor | None = None, w_pose=0.0,
                 depth_prior: torch.Tensor | None = None, w_depth=0.0,
                 depth_target: str = "joint", w_joint=0.0) -> tuple[torch.Tensor, torch.Tensor]:
    r"""The PLIKS linear system :math:`A x = b` (paper Eqs. 6-7) around ``(R_world, betas)``.

    .. math::
        A_{2i+r} = w_i\, q_{ir}^\top M_i, \quad b_{2i+r} = -w_i\, q_{ir}^\top c_i, \qquad
        q_{i0} = \hat K_0 - u_i e_3,\ q_{i1} = \hat K_1 - v_i e_3

    with :math:`X_i = c_i + M_i x` the linear model (module docstring):
    :math:`c_i = \sum_j \mathcal W_{ij}\tilde R_j \tilde x_i`, and for the blocks of
    :math:`q^\top M_i`: :math:`\omega_j \mapsto \mathcal W_{ij}\,(\tilde R_j \tilde x_i)\times q`
    (since :math:`q^\top [\omega]_\times p = \omega^\top (p \times q)`),
    :math:`\delta\beta \mapsto q^\top \sum_j \mathcal W_{ij}\tilde R_j \mathbf B_i`,
    :math:`t_j \mapsto \mathcal W_{ij}\, q`. Regularisation rows (module docstring) follow the
    ``2n`` image rows, in the order shape, pose, depth, joint consistency, and only those with a weight > 0.

    Inputs are not validated here (:func:`solve` does it); everything is computed in the dtype of ``uv``.

    Args:
        model: :class:`~pliks_ref.body_model.BodyModel`.
        uv: ``[B, n, 2]`` image points of the used vertices (pixels of the image ``K`` maps to).
        K: ``[B, 3, 3]`` intrinsics, last row ``[0, 0, 1]``.
        R_world: ``[B, 24, 3, 3]`` world rotations to linearise around.
        betas: ``[B, nb]`` shape to linearise around, :math:`\beta_{lin}` (default zeros).
        w: ``[B, n]`` confidences (default ones).
        vertex_ids: optional ``[n]`` vertex indices (default all ``N``).
        linear_model, w_beta, beta_prior, w_pose, depth_prior, w_depth, depth_target, w_joint: the fields of
            :class:`~pliks_ref.system.SolveOptions` of the same names.

    Returns:
        ``(A [B, 2n + R, P], b [B, 2n + R])``, ``P = 144 + nb``.
    """
    options = SolveOptions(objective="algebraic", weight_units="raw", linear_model=linear_model, w_beta=w_beta,
                           beta_prior=beta_prior, w_pose=w_pose, depth_prior=depth_prior, w_depth=w_depth,
                           depth_target=depth_target, w_joint=w_joint)
    return _build_system(model, uv, K, R_world, betas, w, vertex_ids=vertex_ids, options=options)


def _build_system(model, uv, K, R_world, betas, w, *, vertex_ids, options: SolveOptions):
    """:func:`build_system` with its options in a :class:`~pliks_ref.system.SolveOptions` (the dense passes')."""
    dtype = uv.dtype
    B, n = uv.shape[:2]
    tmpl, sd, W = model_arrays(model, vertex_ids, options.linear_model, dtype)
    nb = sd.shape[-1]
    R = R_world.to(dtype)
    K = K.to(dtype)
    bl = torch.zeros(B, nb, dtype=dtype, device=uv.device) if betas is None else betas.to(dtype)
    x = tmpl + blend_shapes(bl, sd)  # [B, n, 3] linearisation shape x~
    e3 = torch.tensor([0.0, 0.0, 1.0], dtype=dtype, device=uv.device)
    q = K[:, None, :2, :] - uv[..., None] * e3  # [B, n, 2, 3]: rows K_r - u_r e3
    if w is not None:
        q = q * w[:, :, None, None].to(dtype)  # every row is linear in q: weighting q weights the row
    Rb = torch.einsum("nj,bjac->bnac", W, R)  # [B, n, 3, 3]: blended rotation sum_j W_ij R_j
    c = (Rb @ x[..., None])[..., 0]  # [B, n, 3]
    # omega and t blocks only where W_ij != 0 (SMPL: ~1.9 joints per vertex, not 24)
    vi, jj = W.nonzero(as_tuple=True)  # [nnz] vertex and joint of each non-zero weight
    Wnz = W[vi, jj][None, :, None, None]  # [1, nnz, 1, 1]
    p = (R[:, jj] @ x[:, vi, :, None])[..., 0]  # [B, nnz, 3]: p_ij = R_j x_i
    qnz = q[:, vi]  # [B, nnz, 2, 3]
    om_nz = Wnz * torch.linalg.cross(p[:, :, None].expand_as(qnz), qnz, dim=-1)  # [B, nnz, 2, 3]: W_ij p_ij x q
    t_nz = Wnz * qnz  # [B, nnz, 2, 3]: W_ij q
    vi, jj = vi.to(uv.device), jj.to(uv.device)
    # A[b, n, r, :] = [omega block (3 j + axis) | dbeta | t block], written in place (autograd-safe)
    A = torch.zeros(B, n, 2, 6 * J + nb, dtype=dtype, device=uv.device)
    cols = 3 * jj[:, None] + torch.arange(3, device=uv.device)  # [nnz, 3]
    A[:, vi[:, None], :, cols] = om_nz.permute(1, 3, 0, 2)  # indexed dims first: [nnz, 3, B, 2]
    A[:, vi[:, None], :, cols + 3 * J + nb] = t_nz.permute(1, 3, 0, 2)
    A[..., 3 * J:3 * J + nb] = q @ (Rb @ sd)  # [B, n, 2, nb]: q^T (sum_j W_ij R_j) B_i
    b = -(q * c[:, :, None, :]).sum(-1)  # [B, n, 2]
    A, b = A.reshape(B, 2 * n, -1), b.reshape(B, 2 * n)  # [B, 2n, P], [B, 2n]
    P = A.shape[-1]
    Ar, br = regulariser_rows(model, R, bl, P, options=options)
    if Ar is None:  # no regulariser: avoid copying A
        return A, b
    return torch.cat([A, Ar], dim=1), torch.cat([b, br], dim=1)


def linear_model_verts(model, R_world: torch.Tensor, betas: torch.Tensor | None, x: torch.Tensor,
                       vertex_ids: torch.Tensor | None = None, linear_model: str = "blended") -> torch.Tensor:
    r"""Vertices :math:`X_i = c_i + M_i x` of the linear model for a solution ``x`` (module docstring).

    Args:
        model: body model.
        R_world: ``[B, 24, 3, 3]`` linearisation rotations :math:`\tilde R`.
        betas: ``[B, nb]`` linearisation shape :math:`\beta_{lin}` (None: zeros).
        x: ``[B, P]`` solution ``[omega, dbeta, t]``.
        vertex_ids, linear_model: as in :func:`build_system`.

    Returns:
        ``[B, n, 3]`` vertices.
    """
    dtype = x.dtype
    tmpl, sd, W = model_arrays(model, vertex_ids, linear_model, dtype)
    omega, dbeta, t = unpack(x, sd.shape[-1])
    B = x.shape[0]
    xs = tmpl.expand(B, *tmpl.shape) if betas is None else tmpl + blend_shapes(betas.to(dtype), sd)  # [B, n, 3]
    Rlin = (torch.eye(3, dtype=dtype, device=x.device) + skew(omega)) @ R_world.to(dtype)  # [B, 24, 3, 3]
    # X[b, n] = sum_j W[n, j] (Rlin[b, j] xs[b, n] + t[b, j] + R[b, j] B[n] dbeta[b])
    rot = torch.einsum("nj,bjac,bnc->bna", W, Rlin, xs)
    shp = torch.einsum("nj,bjac,ncl,bl->bna", W, R_world.to(dtype), sd, dbeta)
    return rot + shp + W @ t  # [B, n, 3]


def solve_least_squares(A: torch.Tensor, b: torch.Tensor, method: str = "cholesky") -> torch.Tensor:
    r"""Batched linear least squares :math:`x = \arg\min \|A x - b\|^2 = A^+ b`, differentiable.

    Columns are scaled to unit norm (Jacobi preconditioning: :math:`x = D y`,
    :math:`D = \mathrm{diag}(1/\|A_{:,c}\|)`), then:

    * ``"cholesky"``: normal equations :math:`D A^\top A D\, y = D A^\top b` by Cholesky (fast;
      squares the condition number, so one step of iterative refinement
      :math:`x \leftarrow x + D N_D^{-1} D A^\top (b - A x)` follows, reusing the factor);
    * ``"lstsq"``: ``torch.linalg.lstsq`` with driver ``"gels"`` (QR; full rank only);
    * ``"qr"``: explicit reduced QR of :math:`AD` and a triangular solve.

    Args:
        A: ``[B, M, P]`` with ``M >= P``.
        b: ``[B, M]``.
        method: ``"cholesky"``, ``"lstsq"`` or ``"qr"``.

    Returns:
        ``[B, P]``.

    Raises:
        ValueError: if the system is rank deficient for some batch element (names them).
    """
    if method not in ("cholesky", "lstsq", "qr"):
        raise ValueError(f"method must be 'cholesky', 'lstsq' or 'qr', got {method!r}")
    if method == "cholesky":
        N = A.transpose(-1, -2) @ A  # [B, P, P]
        d2 = torch.diagonal(N, dim1=-2, dim2=-1)  # [B, P] squared column norms
        if (d2 <= 0).any():
            raise singular_error((d2 <= 0).any(-1).nonzero().flatten().tolist())
        d = d2.sqrt()
        Ns = N / (d[:, :, None] * d[:, None, :])  # D N D, unit diagonal
        with few_threads(A):
            L, info = torch.linalg.cholesky_ex(Ns)
        if (info != 0).any():
            raise singular_error((info != 0).nonzero().flatten().tolist())
        with few_threads(A):
            x = torch.cholesky_solve((A.transpose(-1, -2) @ b[..., None]) / d[..., None], L) / d[..., None]
        r = b[..., None] - A @ x  # [B, M, 1]; one step of iterative refinement
        with few_threads(A):
            x = x + torch.cholesky_solve((A.transpose(-1, -2) @ r) / d[..., None], L) / d[..., None]
        y, D = x[..., 0], None
    else:
        norms = torch.linalg.vector_norm(A, dim=1)  # [B, P]
        if (norms <= 0).any():
            raise singular_error((norms <= 0).any(-1).nonzero().flatten().tolist())
        D = 1.0 / norms
        As = A * D[:, None, :]
        if method == "lstsq":
            y = torch.linalg.lstsq(As, b[..., None], driver="gels").solution[..., 0]
        else:
            Q, Rq = torch.linalg.qr(As, mode="reduced")  # [B, M, P], [B, P, P]
            y = torch.linalg.solve_triangular(Rq, Q.transpose(-1, -2) @ b[..., None], upper=True)[..., 0]
    if not torch.isfinite(y).all():
        raise singular_error((~torch.isfinite(y)).any(-1).nonzero().flatten().tolist())
    return y if D is None else y * D


def pose_from_solution(model, R_world: torch.Tensor, betas: torch.Tensor, t0: torch.Tensor, dtype=None):
    r"""The posed model (no pose blend shapes) of a PLIKS solution: world rotations, betas, root translation.

    The solution's root joint translation :math:`t_0` is the root's skinning translation; the model's
    ``transl`` follows from it (paper Sec. 3.2):

    .. math::
        \mathrm{transl} = t_0 - (j_0 - R_0 j_0), \qquad R^{rel} = \mathrm{world\_to\_relative}(R)

    (the root's skinning transform is :math:`[R_0,\; j_0 - R_0 j_0 + \mathrm{transl}]`, :math:`j_0` the rest root
    joint of shape ``betas``).

    Args:
        model: body model.
        R_world: ``[B, 24, 3, 3]`` world rotations.
        betas: ``[B, nb]`` shape.
        t0: ``[B, 3]`` the root joint's translation unknown :math:`t_0` (``unpack(x)[2][:, 0]``).
        dtype: computation dtype (default ``R_world``'s).

    Returns:
        ``(out, R_rel [B, 24, 3, 3], transl [B, 3])``, ``out`` the :func:`pliks_ref.lbs.lbs` output
        (``verts [B, N, 3]``, ``joints [B, 24, 3]``).
    """
    dtype = R_world.dtype if dtype is None else dtype
    j0, _ = root_rest_joint(model, betas)  # [B, 3]
    transl = model_transl(R_world[:, 0], j0, t0)  # [B, 3]
    R_rel = world_to_relative(R_world, model.parents)  # [B, 24, 3, 3]
    out = lbs(betas, R_rel, model.v_template.to(dtype), model.shapedirs.to(dtype), None, model.J_regressor.to(dtype),
              model.parents, model.weights.to(dtype), transl=transl)
    return out, R_rel, transl


def solve(model, uv: torch.Tensor, K: torch.Tensor, R_init: torch.Tensor, w: torch.Tensor | None = None,
          betas_init: torch.Tensor | None = None, *, vertex_ids: torch.Tensor | None = None,
          options: SolveOptions | None = None, preset: str | None = None, **option_kw) -> PliksResult:
    r"""PLIKS: pose, shape and translation from 2D vertices by (iterated) linear least squares (Eqs. 6-7).

    .. math::
        \min_{\omega, \delta\beta, t}\ \sum_i w_i^2 \big\|(\hat K_{0:2} - u_i e_3^\top) X_i(\omega, \delta\beta, t)\big\|^2
        + \omega_\beta \|\beta - \beta_{prior}\|^2 + \omega_\theta \|\omega\|^2 + \omega_t (z_{root} - z_{prior})^2
        + \omega_J \sum_c \|R_c j_c + t_c - R_{p(c)} j_c - t_{p(c)}\|^2

    (the algebraic objective, ``preset="paper"`` / ``"dlt"``). The default (``preset="robust"``) minimises the
    reprojection error instead, one Gauss-Newton step per pass,

    .. math::
        \sum_i w_i^2 \bar Z^2 \big\|\hat u_i + \tfrac{1}{Z_i}(\hat K_{0:2} - \hat u_i e_3^\top) X_i - u_i\big\|^2
        + \ldots

    (:math:`\hat u_i, Z_i` the projection and depth of the current model; :mod:`pliks_ref.reprojection`), with the
    joint rows on; the first pass starts from a rigid translation fit at ``R_init``. It does not pull noisy input
    towards the camera; on exact pixels it needs one pass more than the algebraic rows to reach round-off.

    Each pass builds :func:`build_system` around the current estimate, solves it, and updates
    :math:`\tilde R_j \leftarrow \mathrm{Rodrigues}(\omega_j)\tilde R_j` (the exact rotation, not
    :math:`I + [\omega]_\times`) and :math:`\beta \leftarrow \beta_{lin} + \delta\beta`.

    ``linearize="current"`` (default) linearises every pass around the *current* shape
    (:math:`\beta_{lin}` = the last pass's :math:`\beta`; the first pass uses ``betas_init``, else
    zeros): the rotation correction acts on :math:`\bar x + \mathbf B\beta`, and the passes converge
    quadratically. ``"template"`` keeps :math:`\beta_{lin}` = ``betas_init`` (zeros: the
    template, as in the paper and the official code) on every pass and re-solves the full
    :math:`\beta`; it drops the first-order term :math:`[\omega]_\times \tilde R \mathbf B\beta`
    and converges only linearly.

    The global translation follows from the root: :math:`transl = t_0 - (j_0 - R_0 j_0)`, with
    :math:`j_0` the rest-pose root joint of the solved shape (the paper's Sec. 3.2).

    Bad input raises ``ValueError`` naming the argument: shapes that disagree, NaN/inf, K
    without last row ``[0, 0, 1]``, negative or (per batch element) all-zero ``w`` (always an
    error: no regulariser constrains the 72 per-joint translations), fewer equations than
    unknowns, a rank-deficient system, and (``check_front``) a solution with a used vertex at
    :math:`z \le 0` (behind the camera: inconsistent ``uv``/``K``/``R_init``).

    Args:
        model: :class:`~pliks_ref.body_model.BodyModel` (``num_betas`` = nb; kid models work as is).
        uv: ``[B, n, 2]`` pixels of the used vertices in the image of ``K``.
        K: ``[B, 3, 3]`` (or one ``[3, 3]``) intrinsics of that image (the crop's :math:`\hat K`,
            see :mod:`pliks_ref.camera`).
        R_init: ``[B, 24, 3, 3]`` initial world rotations (ARE's :func:`~pliks_ref.are.estimate_rotations`).
        w: ``[B, n]`` per-vertex confidences >= 0 (default ones); rows are multiplied by ``w``.
        betas_init: ``[B, nb]`` initial shape :math:`\tilde\beta` (default zeros).
        vertex_ids: optional ``[n]`` indices of the vertices in ``uv`` (default all ``N``).
        options: a :class:`~pliks_ref.system.SolveOptions` instead of the keywords (giving both: ``TypeError``).
        preset: a name of :data:`~pliks_ref.system.PRESETS` (``"robust"`` the default, ``"paper"``, ``"dlt"``) that
            the keywords then override.
        **option_kw: its fields (defaults and shapes documented there): ``w_beta``, ``beta_prior``, ``w_pose``,
            ``depth_prior``, ``w_depth``, ``depth_target``, ``w_joint``, ``iters`` (1 = the paper), ``linearize``
            (above), ``linear_model``, ``method``, ``solve_dtype`` (default float64, even for float32 inputs: float32
            least squares silently loses accuracy), ``check_front``.

    Returns:
        :class:`PliksResult` in the dtype of ``uv``.
    """
    opts = make_options(SolveOptions, options, option_kw, "solve", preset)
    if isinstance(K, torch.Tensor) and K.shape == (3, 3) and isinstance(uv, torch.Tensor) and uv.dim() == 3:
        K = K.expand(uv.shape[0], 3, 3)  # one camera for the whole batch
    validate_inputs(model, uv, K, R_init, w, betas_init, vertex_ids=vertex_ids, options=opts)
    if uv.shape[0] == 0:  # an empty batch: empty results of the right shapes, for every method
        e = lambda *s: uv.new_zeros((0,) + s)  # noqa: E731
        return PliksResult(pose=e(J, 3), R_world=e(J, 3, 3), betas=e(model.num_betas), transl=e(3),
                           verts=e(model.num_verts, 3), joints=e(J, 3), t=e(J, 3), residuals=e(opts.iters))
    try:
        if opts.method == "structured":  # A never built (pliks_ref/fast/); the dense loop below is the reference
            return solve_structured(model, uv, K, R_init, w, betas_init, vertex_ids=vertex_ids, options=opts)
        return _solve_dense(model, uv, K, R_init, w, betas_init, vertex_ids=vertex_ids, options=opts)
    except RankDeficientError as e:  # name the cause (zero weights on a joint, scaling, a rigid shape space)
        if e.cause is not None:
            raise
        cause = rank_cause(model, w, e.batch, vertex_ids=vertex_ids, linear_model=opts.linear_model,
                           w_beta=opts.w_beta)
        raise RankDeficientError(e.batch, cause) from None


def _chord_residual(model, A, b, x, *, R, b_lin, uv, K, w, z_ref, o: SolveOptions, vertex_ids) -> torch.Tensor:
    r"""The dense chord step's right-hand side ``[B, M]`` (:mod:`pliks_ref.reprojection`): ``b - A x`` with the image
    rows' part :math:`w_i \bar Z (u_i - \pi(X_i^{\exp}(x)))` and the joint rows' :math:`-\sqrt{\omega_J}\, g_c(x)`."""
    B, n = uv.shape[:2]
    X = reprojection.chord_verts(model, R, b_lin, x, vertex_ids, o.linear_model)  # [B, n, 3]
    e = z_ref[:, None, None] * (uv - (K[:, None, :2] @ X[..., None])[..., 0] / X[..., 2:])  # [B, n, 2]
    r = b - (A @ x[..., None])[..., 0]  # [B, M]: image rows, then shape, pose, depth, joint rows
    parts = [(e if w is None else e * w[..., None]).reshape(B, 2 * n), r[:, 2 * n:]]
    if positive(o.w_joint):
        sw = torch.as_tensor(o.w_joint, dtype=x.dtype, device=x.device).sqrt().reshape(-1, 1)
        parts[1] = torch.cat([parts[1][:, :-3 * (J - 1)],
                              -sw * reprojection.chord_joint_gaps(model, R, b_lin, x).reshape(B, -1)], 1)
    return torch.cat(parts, 1)


def _solve_dense(model, uv, K, R_init, w, betas_init, *, vertex_ids, options: SolveOptions) -> PliksResult:
    """:func:`solve`'s dense path (``A`` built, :func:`solve_least_squares`); inputs already validated."""
    out_dtype, dt = uv.dtype, options.solve_dtype
    B, n = uv.shape[:2]
    nb = model.num_betas
    uv_, K_, R, w_, beta0, opts = cast_inputs(dt, nb, uv=uv, K=K, R_init=R_init, w=w, betas_init=betas_init,
                                              options=options)
    idx = slice(None) if vertex_ids is None else vertex_ids
    wsum = None if w_ is None else w_.sum(-1)
    betas, residuals = beta0, []
    Xv = None
    if reprojection.needs_start(opts):  # the first pass's current model: R_init, betas_init, a rigid translation
        t0 = reprojection.rigid_translation(model, uv_, K_, R, beta0, w_, vertex_ids)
        Xv = reprojection.posed_vertices(model, R, beta0, t0, vertex_ids)
    for _ in range(opts.iters):
        b_lin = betas if opts.linearize == "current" else beta0
        if Xv is not None:  # the weights in image units at the current depth
            z_ref = Xv[..., 2].mean(-1)
            o = reprojection.raw_weights(opts, w_, K_, z_ref, n)
        else:
            o = opts
        if opts.objective == "reprojection":  # rows at the model's projection, the pixel residual in b
            uv_hat, w_gn, _, z_ref = reprojection.gauss_newton_rows(Xv, uv_, K_, w_)
            A, b = _build_system(model, uv_hat, K_, R, b_lin, w_gn, vertex_ids=vertex_ids, options=o)
            e = (z_ref[:, None, None] * (uv_ - uv_hat)) * (1.0 if w_ is None else w_[..., None])  # [B, n, 2]
            b = torch.cat([b[:, :2 * n] + e.reshape(B, 2 * n), b[:, 2 * n:]], 1)
        else:
            A, b = _build_system(model, uv_, K_, R, b_lin, w_, vertex_ids=vertex_ids, options=o)
        x = solve_least_squares(A, b, opts.method)  # [B, P]
        if opts.objective == "reprojection":  # the chord step: the residuals of the exact rotations and projection
            r = _chord_residual(model, A, b, x, R=R, b_lin=b_lin, uv=uv_, K=K_, w=w_, z_ref=z_ref, o=o,
                                vertex_ids=vertex_ids)
            x = reprojection.chord_limit(x, x + solve_least_squares(A, r, opts.method), opts.chord_limit)
        omega, dbeta, t = unpack(x, nb)
        R = axis_angle_to_matrix(omega) @ R  # exact rotation update
        betas = b_lin + dbeta
        out, R_rel, transl = pose_from_solution(model, R, betas, t[:, 0], dt)
        Xv = out.verts[:, idx]  # [B, n, 3]
        z = Xv[..., 2]
        if opts.check_front and (z <= 0).any():
            bad = (z <= 0).any(-1).nonzero().flatten().tolist()
            raise BehindCameraError(bad, f"the solved body has vertices behind the camera (z <= 0) for batch elements "
                                    f"{bad}: uv, K and R_init are inconsistent (check K's pixel frame and R_init's "
                                    f"convention)")
        uv_hat = (K_[:, None, :2] @ Xv[..., None])[..., 0] / z.abs().clamp_min(1e-12)[..., None]  # [B, n, 2]
        err2 = ((uv_hat - uv_) ** 2).sum(-1)  # [B, n]
        ms = err2.mean(-1) if w_ is None else (w_ * err2).sum(-1) / wsum
        rms = ms.clamp_min(1e-300).sqrt()  # no inf gradient at an exact fit
        residuals.append(rms)
    cast = lambda x: x.to(out_dtype)  # noqa: E731
    return PliksResult(pose=cast(matrix_to_axis_angle(R_rel)), R_world=cast(R), betas=cast(betas),
                       transl=cast(transl), verts=cast(out.verts), joints=cast(out.joints), t=cast(t),
                       residuals=cast(torch.stack(residuals, dim=-1)))

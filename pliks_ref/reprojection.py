r"""The reprojection objective: each PLIKS pass as a Gauss-Newton step on the pixel error, not the algebraic one.

**Why.** The algebraic rows of Eq. 6, :math:`w_i (\hat K_r - u_{ir} e_3)^\top X_i = 0`, hold the observed pixel
:math:`u_i` *inside* :math:`A`. With i.i.d. pixel noise of variance :math:`\sigma^2` the expected normal matrix
gains :math:`\sigma^2 \sum_i w_i^2\, m_i m_i^\top` per image row (:math:`m_i = M_i^\top e_3`, the depth part of
vertex :math:`i`'s block), i.e. the objective gains :math:`2\sigma^2 \sum_i w_i^2 Z_i^2`: an errors-in-variables
bias that rewards a body nearer the camera. Size and depth trade against each other along an almost flat valley
of the data term (the free per-joint translations, the shape's scale), so one pixel of noise is enough to pull the
unregularised body to a fraction of its depth (docs/results/noise.md).

**The rows.** Linearise the true projection :math:`\pi` around the current posed model :math:`X_i^{cur}` (depth
:math:`Z_i`, projection :math:`\hat u_i`): since :math:`(\hat K_r - \hat u_{ir} e_3)^\top X_i^{cur} = 0`,

.. math::
    \pi_r(X_i) \approx \hat u_{ir} + \frac{1}{Z_i} (\hat K_r - \hat u_{ir} e_3)^\top X_i,
    \qquad\text{so}\qquad
    w_i \frac{\bar Z}{Z_i} (\hat K_r - \hat u_{ir} e_3)^\top X_i(x) = w_i \bar Z\, (u_{ir} - \hat u_{ir})

with :math:`X_i(x) = c_i + M_i x` the same linear model as Eq. 6 and :math:`\bar Z` the mean depth (so the rows
keep the algebraic rows' units, px m, and a regulariser weight means the same under both objectives). These are
the algebraic rows with the observation replaced by the model's own projection and the weight by
:math:`w_i \bar Z / Z_i`; the noise now sits only in :math:`b`. The right-hand side is that of the algebraic rows
for the shifted points :math:`c_i + D_i`, :math:`D_i = -Z_i [\hat K_{0:2,0:2}^{-1} (u_i - \hat u_i);\ 0]` (the pixel
residual carried back to depth :math:`Z_i`): :func:`gauss_newton_rows` returns :math:`(\hat u, w', D)` and the
solvers build the usual system from them (:mod:`pliks_ref.fast` without ever forming :math:`A`). The residual of
the pixel error is zero at an exact fit, so on exact input the passes converge quadratically like the
algebraic ones.

**The chord step.** The rows linearise twice: the projection around :math:`X_i^{cur}` and each rotation update,
:math:`\Delta R_j \approx I + [\omega_j]_\times`. After the pass's solve, one more step with the same factor uses the
residual of the model the pass then poses, the exact rotations :math:`e^{[\omega_j]_\times} \tilde R_j`
(:func:`chord_rotations`) and the true projection: the image rows' residual :math:`w_i \bar Z (u_i - \pi(X_i^{\exp}(x)))`
(:func:`chord_verts`), the joint rows' their gap at those rotations (:func:`chord_joint_gaps`). It takes the place
of the factor's refinement step (it corrects the rounding too), so it costs no extra pass over the vertices; on
exact input one pass from 10-degree errors then lands ~7x nearer and three passes reach ~1e-9 mm. The correction
is capped at ``chord_limit`` times the pass's own rotation step (:func:`chord_limit`): uncapped, it overshoots on
the few bodies whose network-like errors turn a limb far (docs/results/noise.md).

**The start.** The first pass needs a current model, hence a translation: :func:`rigid_translation` fits the root
translation of the body posed with ``R_init`` and ``betas_init`` (3 unknowns, the algebraic rows: with the shape
fixed the size is fixed and the noise bias is negligible, :math:`\sim\sigma^2 / \overline{u^2}`).

**Weights in image units** (``weight_units="image"``): :func:`raw_weights` scales each regulariser so that its
weight is per vertex in pixels: a unit of :math:`\beta` or of :math:`\omega` costs as much as a squared reprojection
error of ``w_beta`` (``w_pose``) px² on every vertex, a joint gap or a root-depth error of :math:`\delta` metres as much
as :math:`f\delta/\bar Z` px on every vertex (times ``w_joint``, ``w_depth``).
"""
from __future__ import annotations

from dataclasses import replace

import torch

from .checks import BehindCameraError
from .lbs import blend_shapes, lbs
from .are import world_to_relative
from .rotations import axis_angle_to_matrix
from .system import J, SolveOptions, model_arrays, model_transl, positive, regressed_joints, root_rest_joint, unpack

__all__ = ["rigid_translation", "rigid_moments", "rigid_solve", "posed_vertices", "gauss_newton_rows", "raw_weights",
           "needs_start", "chord_rotations", "chord_verts", "chord_joint_gaps", "chord_limit"]


def posed_vertices(model, R_world: torch.Tensor, betas: torch.Tensor, t0: torch.Tensor,
                   vertex_ids: torch.Tensor | None = None) -> torch.Tensor:
    r"""The used vertices ``[B, n, 3]`` of the model posed with world rotations, shape and root translation.

    .. math::
        X = \mathrm{LBS}(\bar x + \mathbf B\beta,\ R,\ \mathrm{transl}),\quad \mathrm{transl} = t_0 - (j_0 - R_0 j_0)

    (no pose blend shapes: the model PLIKS fits). Args: ``R_world [B, 24, 3, 3]``, ``betas [B, nb]``, ``t0 [B, 3]``
    the root's skinning translation, ``vertex_ids [n]`` or None (all).
    """
    dt = betas.dtype
    j0, _ = root_rest_joint(model, betas)  # [B, 3]
    transl = model_transl(R_world[:, 0], j0, t0)  # [B, 3]
    out = lbs(betas, world_to_relative(R_world, model.parents), model.v_template.to(dt), model.shapedirs.to(dt), None,
              model.J_regressor.to(dt), model.parents, model.weights.to(dt), transl=transl)  # as pliks.pose_from_solution
    return out.verts if vertex_ids is None else out.verts[:, vertex_ids]


def rigid_translation(model, uv: torch.Tensor, K: torch.Tensor, R_world: torch.Tensor, betas: torch.Tensor,
                      w: torch.Tensor | None = None, vertex_ids: torch.Tensor | None = None,
                      posed: torch.Tensor | None = None) -> torch.Tensor:
    r"""The root translation ``t0 [B, 3]`` that best places the body posed with ``(R_world, betas)`` on ``uv``.

    .. math::
        \min_T \sum_i w_i^2 \|(\hat K_{0:2} - u_i e_3^\top)(P_i + T)\|^2
        \;\Rightarrow\; \Big(\sum_i Q_i\Big) T = -\sum_i Q_i P_i,\quad Q_i = w_i^2 \sum_r q_{ir} q_{ir}^\top

    (the algebraic rows of Eq. 6 with 3 unknowns; :math:`P_i` the body posed at :math:`t_0 = 0`). Differentiable.

    Args:
        model: body model; uv: ``[B, n, 2]``; K: ``[B, 3, 3]``; R_world: ``[B, 24, 3, 3]``; betas: ``[B, nb]``;
        w: ``[B, n]`` or None; vertex_ids: ``[n]`` or None; posed: ``[B, n, 3]`` the used vertices posed at
        :math:`t_0 = 0` when the caller has them (else :func:`posed_vertices`).

    Returns:
        ``t0 [B, 3]`` (the :func:`posed_vertices` argument).
    """
    P = posed_vertices(model, R_world, betas, torch.zeros_like(R_world[:, 0, 0]), vertex_ids) if posed is None \
        else posed  # [B, n, 3]
    return rigid_solve(K, *rigid_moments(P, uv, w))


def rigid_moments(P: torch.Tensor, uv: torch.Tensor, w: torch.Tensor | None = None):
    r"""The weighted moments :func:`rigid_translation` needs: ``s [B, 5]`` :math:`= \sum_i w_i^2 (1, u, v, u^2, v^2)`
    and ``sp [B, 5, 3]`` the same times :math:`P_i` (``P [B, n, 3]``, ``uv [B, n, 2]``, ``w [B, n]`` or None)."""
    w2 = torch.ones_like(uv[..., 0]) if w is None else w ** 2  # [B, n]
    m = torch.stack([w2, w2 * uv[..., 0], w2 * uv[..., 1], w2 * uv[..., 0] ** 2, w2 * uv[..., 1] ** 2], -1)  # [B,n,5]
    return m.sum(1), torch.einsum("bnk,bnc->bkc", m, P)


def rigid_solve(K: torch.Tensor, s: torch.Tensor, sp: torch.Tensor) -> torch.Tensor:
    r"""``t0 [B, 3]`` from :func:`rigid_moments`: with :math:`q_r = k_r - u_r e_3` (:math:`k_r` = row r of ``K``),
    :math:`q q^\top = k k^\top - u (k e_3^\top + e_3 k^\top) + u^2 e_3 e_3^\top`, so both sums of
    :func:`rigid_translation` are linear in the moments (no per-vertex 3 x 3 matrices)."""
    k = K[:, :2, :]  # [B, 2, 3]
    e3 = torch.zeros_like(k[:, 0])
    e3[:, 2] = 1.0
    A = torch.zeros_like(K)
    rhs = torch.zeros_like(K[:, 0])
    for r in range(2):
        kr = k[:, r]  # [B, 3]
        kk, ke = kr[:, :, None] * kr[:, None, :], kr[:, :, None] * e3[:, None, :]
        A = A + s[:, :1, None] * kk - s[:, 1 + r, None, None] * (ke + ke.transpose(1, 2)) \
            + s[:, 3 + r, None, None] * (e3[:, :, None] * e3[:, None, :])
        kP, kuP = (sp[:, 0] * kr).sum(-1), (sp[:, 1 + r] * kr).sum(-1)  # [B]: sum w^2 k.P, sum w^2 u k.P
        zu, zuu = sp[:, 1 + r, 2], sp[:, 3 + r, 2]  # [B]: sum w^2 u Z, sum w^2 u^2 Z
        rhs = rhs + kr * (kP - zu)[:, None] + e3 * (zuu - kuP)[:, None]
    return torch.linalg.solve(A, -rhs)


def gauss_newton_rows(X: torch.Tensor, uv: torch.Tensor, K: torch.Tensor, w: torch.Tensor | None = None):
    r"""The inputs that turn the algebraic rows into a Gauss-Newton step on the pixel error (module docstring).

    .. math::
        \hat u_i = \pi(X_i),\quad w'_i = w_i \bar Z / Z_i,\quad
        D_i = -Z_i [\hat K_{0:2,0:2}^{-1}(u_i - \hat u_i);\ 0],\quad \bar Z = \tfrac1n \textstyle\sum_i Z_i

    Args:
        X: ``[B, n, 3]`` the current posed vertices (camera frame, :math:`Z > 0`); uv: ``[B, n, 2]`` observed pixels;
        K: ``[B, 3, 3]``; w: ``[B, n]`` or None.

    Returns:
        ``(uv_hat [B, n, 2], w_gn [B, n], D [B, n, 3], z_ref [B])``.
    """
    Z = X[..., 2]  # [B, n]
    if (Z <= 0).any():
        bad = (Z <= 0).any(-1).nonzero().flatten().tolist()
        raise BehindCameraError(bad, f"the current body has vertices behind the camera (z <= 0) for batch elements "
                                     f"{bad}: uv, K and R_init are inconsistent (check K's pixel frame and R_init's "
                                     f"convention)")
    uv_hat = torch.einsum("brc,bnc->bnr", K[:, :2], X) / Z[..., None]  # [B, n, 2]
    z_ref = Z.mean(-1)  # [B]
    w_gn = z_ref[:, None] / Z if w is None else w * z_ref[:, None] / Z
    D = torch.zeros_like(X)
    D[..., :2] = torch.einsum("brc,bnc->bnr", torch.linalg.inv(K[:, :2, :2]), uv - uv_hat) * -Z[..., None]
    return uv_hat, w_gn, D, z_ref


def needs_start(options: SolveOptions) -> bool:
    """Whether the solve needs :func:`rigid_translation` before its first pass (the reprojection objective, or
    image-unit weights, which need the depth)."""
    o = options
    return o.objective == "reprojection" or (
        o.weight_units == "image" and any(positive(getattr(o, f)) for f in ("w_beta", "w_pose", "w_depth", "w_joint",
                                                                       "w_prior")))


def raw_weights(options: SolveOptions, w: torch.Tensor | None, K: torch.Tensor, z_ref: torch.Tensor,
                n: int) -> SolveOptions:
    r"""``options`` with its weights in image units turned into the rows' raw weights (no-op for ``"raw"``).

    .. math::
        \omega^{raw}_{\beta,\theta,prior} = \omega_{\beta,\theta,prior}\, \bar Z^2 \textstyle\sum_i w_i^2,\qquad
        \omega^{raw}_{J,t} = \omega_{J,t}\, f^2 \textstyle\sum_i w_i^2,\qquad f^2 = |\det \hat K_{0:2,0:2}|

    (module docstring). Args: ``options``; ``w [B, n]`` or None (ones); ``K [B, 3, 3]``; ``z_ref [B]`` the mean depth
    of the current model; ``n`` the number of used vertices. Returns the options with ``[B]`` weights and
    ``weight_units="raw"``.
    """
    if options.weight_units == "raw":
        return options
    sw = float(n) if w is None else (w ** 2).sum(-1)  # [B] (or the count)
    scale = {"w_beta": lambda: sw * z_ref ** 2, "w_pose": lambda: sw * z_ref ** 2, "w_prior": lambda: sw * z_ref ** 2,
             "w_joint": lambda: sw * (K[:, 0, 0] * K[:, 1, 1] - K[:, 0, 1] * K[:, 1, 0]).abs(),  # f^2 = |det|
             "w_depth": lambda: sw * (K[:, 0, 0] * K[:, 1, 1] - K[:, 0, 1] * K[:, 1, 0]).abs()}
    out = {}
    for f, s in scale.items():  # only the weights in use (a per-call cost at batch 1)
        v = getattr(options, f)
        out[f] = torch.as_tensor(v, dtype=z_ref.dtype, device=z_ref.device) * s() if positive(v) else v
    return replace(options, weight_units="raw", **out)


def chord_rotations(R_world: torch.Tensor, omega: torch.Tensor) -> torch.Tensor:
    r"""The chord step's rotations :math:`e^{[\omega_j]_\times} \tilde R_j` ``[B, 24, 3, 3]`` (``R_world [B, 24, 3, 3]``
    the pass's linearisation rotations, ``omega [B, 24, 3]`` its solution), those the pass's update poses with."""
    return axis_angle_to_matrix(omega) @ R_world


def chord_verts(model, R_world: torch.Tensor, betas: torch.Tensor, x: torch.Tensor,
                vertex_ids: torch.Tensor | None = None, linear_model: str = "blended") -> torch.Tensor:
    r"""The chord step's vertices ``[B, n, 3]``: the linear model of Eq. 6 with the exact rotations at ``x``.

    .. math::
        X_i^{\exp}(x) = \sum_j W_{ij} \big(e^{[\omega_j]_\times} \tilde R_j (\tilde x_i + \mathbf B_i\,\delta\beta)
        + t_j\big)

    (:func:`pliks_ref.pliks.linear_model_verts` with :math:`I + [\omega_j]_\times` and the dropped
    :math:`\omega \delta\beta` term restored). Args: ``R_world [B, 24, 3, 3]``, ``betas [B, nb]`` the linearisation
    shape, ``x [B, P]``; ``vertex_ids``, ``linear_model`` as in :func:`pliks_ref.pliks.build_system`.
    """
    tmpl, sd, W = model_arrays(model, vertex_ids, linear_model, x.dtype)
    omega, dbeta, t = unpack(x, sd.shape[-1])
    xs = tmpl + blend_shapes(betas.to(x.dtype) + dbeta, sd)  # [B, n, 3]
    Rx = chord_rotations(R_world.to(x.dtype), omega)
    return torch.einsum("nj,bjac,bnc->bna", W, Rx, xs) + W @ t


def chord_joint_gaps(model, R_world: torch.Tensor, betas: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    r"""The joint rows' gaps ``[B, 23, 3]`` at ``x`` with the exact rotations (children 1..23).

    .. math::
        g_c = e^{[\omega_c]_\times} \tilde R_c\, j_c + t_c - e^{[\omega_p]_\times} \tilde R_p\, j_c - t_p,
        \qquad j_c = \mathcal J_c (\bar x + \mathbf B (\beta_{lin} + \delta\beta))

    (the left-hand side minus the right of :func:`pliks_ref.system.joint_blocks`' rows, which are its linearisation).
    """
    nb = betas.shape[-1]
    omega, dbeta, t = unpack(x, nb)
    j_tmpl, jB = regressed_joints(model, x.dtype, x.device)
    jr = j_tmpl + torch.einsum("jcl,bl->bjc", jB, betas.to(x.dtype) + dbeta)  # [B, 24, 3]
    child = torch.arange(1, J, device=x.device)
    par = torch.as_tensor(list(model.parents), device=x.device)[child]
    Rx = chord_rotations(R_world.to(x.dtype), omega)
    jc = jr[:, child, :, None]  # [B, 23, 3, 1]
    return (Rx[:, child] @ jc - Rx[:, par] @ jc)[..., 0] + t[:, child] - t[:, par]


#: the rotation correction (radians, norm over the 24 joints) that :func:`chord_limit` always lets pass
CHORD_FLOOR = 1e-4


def chord_limit(x0: torch.Tensor, x1: torch.Tensor, limit: float) -> torch.Tensor:
    r"""The chord step, safeguarded: ``x0 + s (x1 - x0)`` per body with :math:`s = \min(1, (\kappa \|\omega_0\| +
    \epsilon) / \|\omega_1 - \omega_0\|)`.

    The chord step corrects the pass's step ``x0 [B, P]`` (to ``x1``) by what the linearisations left out, which is
    second order in the rotation step :math:`\omega_0`. A correction larger than :math:`\kappa` (``limit``,
    ``SolveOptions.chord_limit``) times the step means the linearisation does not hold at this step (on correlated
    errors a limb may turn far) and the full correction would overshoot, so it is scaled down to that size; near
    convergence it is a small fraction of the step and passes whole (docs/results/noise.md measures the limit).
    :data:`CHORD_FLOOR` (:math:`\epsilon`, radians) lets a correction that small pass whatever the step: the step
    also refines the factor's rounding, which does not shrink with the step. ``limit`` 0: ``x0``, no chord step.
    """
    om = 3 * J  # the 24 joints' omega come first in x (system.unpack)
    step, corr = x0[:, :om].norm(dim=-1), (x1 - x0)[:, :om].norm(dim=-1)  # [B]
    s = ((limit * step + CHORD_FLOOR) / corr.clamp_min(1e-300)).clamp(max=1.0) if limit > 0 else 0.0 * step
    return x0 + s[:, None] * (x1 - x0)

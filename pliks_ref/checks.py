r"""The input checks of the PLIKS solvers and the diagnosis of a rank-deficient system.

Every solver (:mod:`pliks_ref.pliks`, :mod:`pliks_ref.temporal`, :mod:`pliks_ref.multiview`) checks its arguments up
front with these helpers, so that bad input raises a ``ValueError`` / ``TypeError`` naming the argument and the
expected shape instead of a wrong fit: :func:`validate_inputs` is single-view ``solve``'s, the others are its
parts. A singular system raises :class:`RankDeficientError` (:func:`singular_error`) naming the batch elements;
the solvers then ask :func:`rank_cause` why (a joint without weighted vertices, badly scaled confidences, a shape
space that holds rigid motions) and put the answer in the message.
"""
from __future__ import annotations

import math

import torch

from .camera import check_intrinsics
from .system import J, SolveOptions, num_unknowns, positive

__all__ = ["ROTATION_TOL", "check_tensor", "check_rotations", "check_weight", "check_confidences",
           "check_pass_options", "check_vertex_ids", "validate_inputs", "BehindCameraError", "RankDeficientError",
           "singular_error",
           "rank_cause"]


def check_tensor(name: str, x, shape: tuple, what: str) -> None:
    """Raise unless ``x`` is a finite floating-point tensor of ``shape`` (``what`` names the dimensions)."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if tuple(x.shape) != tuple(shape):
        raise ValueError(f"{name} must have shape [{', '.join(map(str, shape))}] ({what}), got {list(x.shape)}")
    if not x.is_floating_point():
        raise TypeError(f"{name} must be a floating-point tensor, got {x.dtype}")
    # fast path: a finite sum implies finite entries (NaN / inf propagate); only a non-finite sum (which may be an
    # overflow of large finite entries) needs the element-wise test (~10x the time of the sum on [64, 6890, 2])
    if not torch.isfinite(x.sum()) and not torch.isfinite(x).all():
        raise ValueError(f"{name} contains NaN or inf")


#: Largest accepted ``max |R^T R - I|`` and ``|det R - 1|`` of ``R_init`` (float32 SVD output is ~1e-6 off).
ROTATION_TOL = 1e-3


def check_rotations(name: str, R: torch.Tensor, item: str = "joint",
                    hint: str = "Project with pliks_ref.rotations or fix the initialisation") -> None:
    """Raise unless every finite ``R [B, K, 3, 3]`` is a rotation to :data:`ROTATION_TOL` (NaN sets pass: the caller's
    loss sees them); the message names the first bad batch element and ``item`` (joint, view) and ends with ``hint``."""
    Rd = R.detach().double()
    eye = torch.eye(3, dtype=Rd.dtype, device=Rd.device)
    orth = (Rd.transpose(-1, -2) @ Rd - eye).abs().amax((-1, -2))  # [B, K]
    det = torch.linalg.det(Rd)  # [B, K]
    bad = (orth > ROTATION_TOL) | ((det - 1).abs() > ROTATION_TOL)  # NaN compares False
    if bool(bad.any()):
        b, k = (int(i) for i in bad.nonzero()[0])
        raise ValueError(f"{name} must hold rotations (R^T R = I, det R = 1 within {ROTATION_TOL:g}); "
                         f"batch element {b}, {item} {k} has max|R^T R - I| = {float(orth[b, k]):.3g}, "
                         f"det = {float(det[b, k]):.4g} ({int(bad.sum())} matrices off). {hint}")


def check_weight(name: str, weight, B: int) -> None:
    """Raise unless a regulariser weight is a finite float >= 0 or a ``[B]`` tensor of them."""
    if isinstance(weight, (int, float)) and not isinstance(weight, bool):  # the common case, without torch ops
        if not math.isfinite(weight) or weight < 0:
            raise ValueError(f"{name} must be a finite float >= 0 or a [B={B}] tensor of them, got {weight!r}")
        return
    t = torch.as_tensor(weight)
    if t.dim() > 1 or (t.dim() == 1 and t.shape[0] != B) or not torch.isfinite(t).all() or (t < 0).any():
        raise ValueError(f"{name} must be a finite float >= 0 or a [B={B}] tensor of them, got {weight!r}")


def check_confidences(w: torch.Tensor, shape: tuple, desc: str) -> list[int]:
    """Check the confidences ``w`` (shape ``shape``, ``desc`` for the message; all >= 0).

    Returns:
        the indices (along dim 0: batch elements or frames) whose confidences are all zero, for the caller's error.
    """
    check_tensor("w", w, shape, desc)
    if (w < 0).any():
        raise ValueError("w must be >= 0")
    return (w.flatten(1).sum(-1) <= 0).nonzero().flatten().tolist()


def check_pass_options(iters, linearize: str, linear_model: str, method: str | None = None,
                       solve_dtype: torch.dtype | None = None) -> None:
    """Check the options every PLIKS solver shares: ``iters >= 1``, ``linearize``, ``linear_model`` (and, when
    given, ``method`` and ``solve_dtype``)."""
    if not isinstance(iters, int) or iters < 1:
        raise ValueError(f"iters must be an int >= 1, got {iters!r}")
    if linearize not in ("current", "template"):
        raise ValueError(f"linearize must be 'current' or 'template', got {linearize!r}")
    if linear_model not in ("blended", "segment"):
        raise ValueError(f"linear_model must be 'blended' or 'segment', got {linear_model!r}")
    if method is not None and method not in ("structured", "cholesky", "lstsq", "qr"):
        raise ValueError(f"method must be 'structured', 'cholesky', 'lstsq' or 'qr', got {method!r}")
    if solve_dtype is not None and solve_dtype not in (torch.float32, torch.float64):
        raise TypeError(f"solve_dtype must be torch.float32 or torch.float64, got {solve_dtype}")


def check_objective(objective: str, weight_units: str, linearize: str,
                    allowed: tuple = ("algebraic", "reprojection"), units: tuple = ("raw", "image")) -> None:
    """Check ``objective`` and ``weight_units`` (within what the solver supports: ``allowed``, ``units``); the
    reprojection objective linearises at the current model, so it needs ``linearize="current"``."""
    if objective not in allowed:
        raise ValueError(f"objective must be {' or '.join(map(repr, allowed))}, got {objective!r}")
    if weight_units not in units:
        raise ValueError(f"weight_units must be {' or '.join(map(repr, units))}, got {weight_units!r}")
    if objective == "reprojection" and linearize != "current":
        raise ValueError("objective='reprojection' linearises at the current model: it needs linearize='current' "
                         f"(got {linearize!r}; linearize='template' goes with objective='algebraic', the paper)")


def check_vertex_ids(vertex_ids, num_verts: int) -> int:
    """Check ``vertex_ids`` (None, or a 1-D integer tensor of distinct indices in ``[0, num_verts)``); returns ``n``.

    Returns:
        the number of used vertices: ``num_verts`` for None, else ``len(vertex_ids)``.
    """
    if vertex_ids is None:
        return num_verts
    if isinstance(vertex_ids, torch.Tensor) and vertex_ids.dtype == torch.bool:
        raise ValueError(f"vertex_ids must hold vertex indices, got a boolean mask of length {vertex_ids.numel()}; "
                         f"pass mask.nonzero().flatten()")
    if not isinstance(vertex_ids, torch.Tensor) or vertex_ids.dim() != 1 or vertex_ids.is_floating_point():
        raise ValueError("vertex_ids must be a 1-D integer tensor of vertex indices")
    if vertex_ids.numel() and (vertex_ids.min() < 0 or vertex_ids.max() >= num_verts):
        raise ValueError(f"vertex_ids must be in [0, {num_verts})")
    if vertex_ids.unique().numel() != vertex_ids.numel():
        raise ValueError("vertex_ids must not repeat a vertex")
    return vertex_ids.numel()


def validate_inputs(model, uv, K, R_init, w=None, betas_init=None, *, vertex_ids=None,
                    options: SolveOptions) -> None:
    """Every check of :func:`pliks_ref.pliks.solve`'s arguments (its docstring lists them); raises naming the argument.

    Args:
        model: body model; uv: ``[B, n, 2]``; K: ``[B, 3, 3]``; R_init: ``[B, 24, 3, 3]``; w: ``[B, n]`` or None;
        betas_init: ``[B, nb]`` or None; vertex_ids: ``[n]`` or None; options: the :class:`~pliks_ref.system.SolveOptions`
        (its priors ``[B, nb]`` / ``[B]``, weights floats or ``[B]``, pass options, method, depth target).
    """
    if not isinstance(uv, torch.Tensor) or uv.dim() != 3 or uv.shape[-1] != 2:
        raise ValueError(f"uv must have shape [B, n, 2], got {list(getattr(uv, 'shape', [])) or type(uv).__name__}")
    B, n = uv.shape[:2]
    N, nb = model.num_verts, model.num_betas
    o = options
    n_exp = check_vertex_ids(vertex_ids, N)
    check_tensor("uv", uv, (B, n_exp, 2), "B, n = number of model vertices or of vertex_ids, 2")
    check_tensor("K", K, (B, 3, 3), "B, 3, 3")
    check_intrinsics(K)
    check_tensor("R_init", R_init, (B, J, 3, 3), "B, 24, 3, 3 world rotations")
    check_rotations("R_init", R_init)
    if w is not None:
        dead = check_confidences(w, (B, n), "B, n")
        if dead:
            raise ValueError(f"w is all zero for batch elements {dead}: nothing constrains the per-joint "
                             f"translations t (regularisers only act on beta, omega and the root depth)")
    for name, x in (("betas_init", betas_init), ("beta_prior", o.beta_prior)):
        if x is not None:
            check_tensor(name, x, (B, nb), f"B, num_betas={nb}")
    for name in ("w_beta", "w_pose", "w_depth", "w_joint", "w_prior"):
        check_weight(name, getattr(o, name), B)
    if o.pose_prior is not None:
        check_tensor("pose_prior", o.pose_prior, (B, J, 3), "B, 24, 3 relative axis-angle")
    cl = getattr(o, "chord_limit", 0.0)
    if isinstance(cl, bool) or not isinstance(cl, (int, float)) or not cl >= 0:
        raise ValueError(f"chord_limit must be a float >= 0, got {cl!r}")
    if positive(o.w_depth):
        if o.depth_prior is None:
            raise ValueError("w_depth > 0 needs depth_prior, a [B] tensor of root depths (metres)")
        check_tensor("depth_prior", o.depth_prior, (B,), "B root depths in metres")
    check_pass_options(o.iters, o.linearize, o.linear_model, method=o.method, solve_dtype=o.solve_dtype)
    if o.depth_target not in ("joint", "t"):
        raise ValueError(f"depth_target must be 'joint' or 't', got {o.depth_target!r}")
    check_objective(o.objective, o.weight_units, o.linearize)
    rows = 2 * n + (nb if positive(o.w_beta) else 0) + (3 * J if positive(o.w_pose) else 0) \
        + int(positive(o.w_depth)) + (3 * (J - 1) if positive(o.w_joint) else 0) \
        + (3 * (J - 1) if positive(o.w_prior) else 0)
    if rows < num_unknowns(nb):
        raise ValueError(f"{n} vertices give {rows} equations for {num_unknowns(nb)} unknowns; use more vertices "
                         f"or regularisers")


class BehindCameraError(ValueError):
    """A body of the batch has vertices at ``z <= 0`` (behind the camera); ``batch`` lists those batch elements."""

    def __init__(self, batch: list[int], message: str):
        self.batch = list(batch)
        super().__init__(message)


class RankDeficientError(ValueError):
    """The PLIKS system is rank deficient for some batch elements (``batch``); the message names the cause."""

    def __init__(self, batch: list[int], cause: str | None = None):
        self.batch = list(batch)
        self.cause = cause
        super().__init__(f"linear system is rank deficient for batch elements {self.batch}: " + (cause or (
            "some unknowns have no or dependent equations (e.g. a joint none of whose weighted vertices has "
            "confidence > 0, or all-zero w); give those joints' vertices weight (w_pose / w_beta only constrain "
            "rotations and shape, never a joint's free translation)")))


def singular_error(bad: list[int]) -> RankDeficientError:
    """The error for a rank-deficient system (names the batch elements ``bad``; :func:`rank_cause` adds why)."""
    return RankDeficientError(bad)


def rank_cause(model, w, bad: list[int], vertex_ids=None, linear_model: str = "blended", w_beta=0.0) -> str | None:
    r"""Why the PLIKS system of batch element ``bad[0]`` (and the others) is rank deficient, in words.

    Checked in order, each naming what to change:

    1. **Zero weights on a joint**: joint :math:`k`'s 6 unknowns (:math:`\omega_k`, :math:`t_k`) need at least
       3 vertices with skinning weight :math:`W_{ik} > 0` *and* confidence :math:`w_i > 0`.
    2. **Scaling**: the confidences are so small, large or spread that :math:`w_i^2` under- or overflows in the
       normal equations: largest :math:`w < 10^{-100}` or :math:`> 10^{100}`, or positive :math:`w` spanning more
       than 100 orders of magnitude.
    3. **A shape space holding rigid motions** (only without a shape prior, ``w_beta = 0``): some combination of
       the shape directions moves every segment rigidly, which the joints' free rotations and translations absorb.
       Tested as the smallest singular value of the shape directions after projecting out, per segment (argmax
       skinning weight), the span of :math:`\{e_x, e_y, e_z, [x]_\times e_x, [x]_\times e_y, [x]_\times e_z\}`,
       relative to the largest: below :math:`10^{-6}`.

    Args:
        model: body model; w: ``[B, n]`` confidences or None; bad: the rank-deficient batch elements.
        vertex_ids, linear_model, w_beta: as given to :func:`pliks_ref.pliks.solve`.

    Returns:
        the cause as a sentence, or None when none of the three is found.
    """
    idx = slice(None) if vertex_ids is None else torch.as_tensor(vertex_ids)
    Wskin = model.weights[idx].double()  # [n, 24]
    if linear_model == "segment":
        Wskin = torch.nn.functional.one_hot(model.segments[idx], J).double()
    names = getattr(model, "joint_names", None) or [str(k) for k in range(J)]
    for b in bad:
        wb = torch.ones(Wskin.shape[0], dtype=torch.float64) if w is None else w[b].detach().double().cpu()
        count = ((Wskin.cpu() > 0) & (wb[:, None] > 0)).sum(0)  # [24] usable vertices per joint
        starved = [k for k in range(J) if count[k] < 3]
        if starved:
            return (f"joint(s) {[names[k] for k in starved]} of batch element {b} have fewer than 3 vertices with "
                    f"skinning weight > 0 and confidence w > 0 ({[int(count[k]) for k in starved]}); their rotation "
                    f"and free translation are undetermined: give those vertices weight, or drop the joint's unknowns")
        pos = wb[wb > 0]
        if pos.numel() and (float(pos.max()) < 1e-100 or float(pos.max()) > 1e100
                            or float(pos.max() / pos.min()) > 1e100):
            return (f"the confidences w of batch element {b} are badly scaled (largest {float(pos.max()):.3g}, "
                    f"smallest positive {float(pos.min()):.3g}): w^2 under- or overflows in the normal equations; "
                    f"scale w to about 1 (only its ratios matter)")
    if not positive(w_beta):
        X = model.v_template[idx].double().cpu()  # [n, 3]
        S = model.shapedirs[idx].double().cpu()  # [n, 3, L]
        seg = model.segments[idx].cpu()
        resid = torch.empty_like(S)
        for k in range(J):
            m = seg == k
            if not bool(m.any()):
                continue
            x = X[m]  # [m, 3]
            eye = torch.eye(3, dtype=torch.float64).expand(x.shape[0], 3, 3)
            rot = torch.stack([torch.linalg.cross(torch.eye(3, dtype=torch.float64)[a].expand_as(x), x)
                               for a in range(3)], -1)  # [m, 3, 3]: columns e_a x x
            Rb = torch.cat([eye, rot], -1).reshape(-1, 6)  # [3m, 6] rigid motions of the segment
            Sk = S[m].reshape(-1, S.shape[-1])  # [3m, L]
            coef = torch.linalg.lstsq(Rb, Sk).solution  # [6, L]
            resid[m] = (Sk - Rb @ coef).reshape(-1, 3, S.shape[-1])
        sv_all = torch.linalg.svdvals(S.reshape(-1, S.shape[-1]))
        sv = torch.linalg.svdvals(resid.reshape(-1, S.shape[-1]))
        if float(sv.min()) < 1e-6 * float(sv_all.max()):
            return (f"the shape space holds a rigid motion: a combination of the shape directions moves every segment "
                    f"rigidly (singular value {float(sv.min() / sv_all.max()):.2e} of the largest after removing "
                    f"each segment's rigid motions), which the joints' free rotations and translations absorb; "
                    f"use w_beta > 0 (a shape prior) or a shape space without rigid motions")
    return None

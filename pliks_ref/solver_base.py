r"""What both PLIKS solvers share: the result type, the unknowns, input checks and casting, the regulariser rows.

:mod:`pliks_ref.pliks` (the dense system :math:`A x = b`, as the paper writes it) and :mod:`pliks_ref.fast`
(the structured normal equations, the default) both import from here and from the body-level modules
(rotations, lbs, camera) only, so neither imports the other at module level: :func:`pliks_ref.pliks.solve`
validates its inputs (:func:`validate_inputs`) and hands ``method="structured"`` to
:func:`pliks_ref.fast.solve_structured`, whose passes cast (:func:`cast_inputs`), add the regulariser rows
(:func:`regulariser_rows`, the same rows :func:`~pliks_ref.pliks.build_system` appends) and return a
:class:`PliksResult`.

The unknowns: :math:`x = [\omega_{0..23}\ (72),\ \delta\beta\ (n_\beta),\ t_{0..23}\ (72)]`
(:func:`num_unknowns`, :func:`unpack`); the regulariser rows are the module docstring of :mod:`pliks_ref.pliks`.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import torch

from .camera import check_intrinsics
from .rotations import skew

__all__ = ["J", "PliksResult", "num_unknowns", "unpack", "model_arrays", "root_rest_joint", "model_transl", "positive",
           "joint_rows", "regulariser_rows", "ROTATION_TOL", "check_tensor", "check_rotations", "check_weight", "validate_inputs",
           "cast_inputs", "one_torch_thread", "few_threads", "singular_error", "RankDeficientError", "rank_cause",
           "check_vertex_ids", "check_confidences", "check_pass_options"]

J = 24


@dataclass
class PliksResult:
    """Result of :func:`pliks_ref.pliks.solve` (all in the input dtype).

    Attributes:
        pose: ``[B, 24, 3]`` relative axis-angle rotations (SMPL's ``pose``).
        R_world: ``[B, 24, 3, 3]`` solved world rotations.
        betas: ``[B, nb]`` solved shape.
        transl: ``[B, 3]`` global translation (SMPL's ``transl``).
        verts: ``[B, N, 3]`` all vertices of the model posed with ``(betas, pose, transl)``
            without pose blend shapes.
        joints: ``[B, 24, 3]`` posed joints of that model.
        t: ``[B, 24, 3]`` the solver's free per-joint translations (last pass).
        residuals: ``[B, iters]`` after each pass, the w-weighted RMS reprojection error in
            pixels of the *true* (posed) model on the input vertices,
            :math:`\\sqrt{\\sum_i w_i \\|\\hat u_i - u_i\\|^2 / \\sum_i w_i}`.
    """

    pose: torch.Tensor
    R_world: torch.Tensor
    betas: torch.Tensor
    transl: torch.Tensor
    verts: torch.Tensor
    joints: torch.Tensor
    t: torch.Tensor
    residuals: torch.Tensor


def num_unknowns(num_betas: int) -> int:
    """Number of unknowns ``P = 72 + num_betas + 72`` (154 for SMPL's 10 betas, 155 for kid's 11)."""
    return 6 * J + num_betas


def unpack(x: torch.Tensor, num_betas: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Split a solution ``x [B, P]`` into ``(omega [B, 24, 3], dbeta [B, nb], t [B, 24, 3])``."""
    B = x.shape[0]
    return x[:, :3 * J].reshape(B, J, 3), x[:, 3 * J:3 * J + num_betas], x[:, 3 * J + num_betas:].reshape(B, J, 3)


def model_arrays(model, vertex_ids, linear_model: str, dtype):
    """Template, shape dirs and (blend or one-hot) weights of the used vertices, in ``dtype``."""
    if linear_model not in ("blended", "segment"):
        raise ValueError(f"linear_model must be 'blended' or 'segment', got {linear_model!r}")
    idx = slice(None) if vertex_ids is None else vertex_ids
    tmpl = model.v_template[idx].to(dtype)  # [n, 3]
    sd = model.shapedirs[idx].to(dtype)  # [n, 3, nb]
    if linear_model == "blended":
        W = model.weights[idx].to(dtype)  # [n, 24]
    else:
        W = torch.nn.functional.one_hot(model.segments[idx], J).to(dtype)  # [n, 24]
    return tmpl, sd, W


def root_rest_joint(model, betas: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Rest root joint ``j0 = J_0 (x_bar + B beta)`` ``[B, 3]`` and its shape Jacobian ``J_0 B`` ``[3, nb]``."""
    dtype = betas.dtype
    Jr0 = model.J_regressor[0].to(dtype)  # [N]
    j0_tmpl = Jr0 @ model.v_template.to(dtype)  # [3]
    j0_B = torch.einsum("n,ncl->cl", Jr0, model.shapedirs.to(dtype))  # [3, nb]
    return j0_tmpl + betas @ j0_B.T, j0_B
def model_transl(R0: torch.Tensor, j0: torch.Tensor, t0: torch.Tensor) -> torch.Tensor:
    r"""The model's ``transl`` from the root's skinning translation :math:`t_0` (paper Sec. 3.2).

    .. math::
        \mathrm{transl} = t_0 - (j_0 - R_0 j_0)

    (the root's skinning transform is :math:`[R_0,\; j_0 - R_0 j_0 + \mathrm{transl}]`).

    Args:
        R0: ``[B, 3, 3]`` root world rotations; j0: ``[B, 3]`` (or ``[1, 3]``, one shape) rest root joint
            (:func:`root_rest_joint`); t0: ``[B, 3]``.

    Returns:
        ``[B, 3]``.
    """
    return t0 - (j0 - (R0 @ j0[..., None])[..., 0])


def positive(weight) -> bool:
    """Whether a regulariser weight (float, 0-d or ``[B]``) is > 0 anywhere."""
    t = torch.as_tensor(weight)
    return bool((t > 0).any())


def joint_rows(model, R: torch.Tensor, bl: torch.Tensor, P: int) -> tuple[torch.Tensor, torch.Tensor]:
    r"""The kinematic-consistency rows ``(A_k [B, 3 (J-1), P], b_k [B, 3 (J-1)])``: child and parent agree on the joint.

    Skinning poses segment :math:`j` rigidly, :math:`x \mapsto R_j x + t_j`, and a child rotates about its joint,
    so the child's and the parent's transforms map the rest joint :math:`j_c(\beta)` to the same point:
    :math:`R_c j_c + t_c = R_p j_c + t_p` for every joint :math:`c` with parent :math:`p`. PLIKS leaves the 24
    translations free (paper Eq. 6); these rows tie them to the kinematic tree. Linearised like the image rows,
    :math:`R = (I + [\omega]_\times)\tilde R` and :math:`j_c(\beta) = \tilde j_c + J_c \mathbf B\, \delta\beta`
    (:math:`\tilde j_c = J_c(\bar x + \mathbf B \beta_{lin})`, the rotation correction acting on :math:`\tilde j_c`):

    .. math::
        -[\tilde R_c \tilde j_c]_\times \omega_c + [\tilde R_p \tilde j_c]_\times \omega_p
        + (\tilde R_c - \tilde R_p) J_c \mathbf B\, \delta\beta + t_c - t_p = -(\tilde R_c - \tilde R_p)\,\tilde j_c

    (metres; exact at any true skinned pose). Not in the paper: an optional constraint (``w_joint``).

    Args:
        model: body model (``J_regressor [24, N]``, ``v_template``, ``shapedirs``, ``parents``).
        R: ``[B, 24, 3, 3]`` linearisation world rotations. bl: ``[B, nb]`` linearisation shape. P: unknowns.

    Returns:
        ``A_k [B, 69, P]``, ``b_k [B, 69]`` in ``bl``'s dtype, children in order 1..23.
    """
    dtype, device = bl.dtype, bl.device
    B, nb = bl.shape
    Jr = model.J_regressor.to(dtype)  # [24, N]
    jB = torch.einsum("jn,ncl->jcl", Jr, model.shapedirs.to(dtype))  # [24, 3, nb]
    jrest = (Jr @ model.v_template.to(dtype)) + torch.einsum("jcl,bl->bjc", jB, bl)  # [B, 24, 3] rest joints
    child = torch.arange(1, J, device=device)  # [23]
    par = torch.as_tensor(list(model.parents), device=device)[child]  # [23]
    Rc, Rp = R[:, child].to(dtype), R[:, par].to(dtype)  # [B, 23, 3, 3]
    jc = jrest[:, child]  # [B, 23, 3]
    pc, pp = (Rc @ jc[..., None])[..., 0], (Rp @ jc[..., None])[..., 0]  # [B, 23, 3]: the joint by child / parent
    Ak = torch.zeros(B, J - 1, 3, P, dtype=dtype, device=device)
    eye = torch.eye(3, dtype=dtype, device=device)
    k = torch.arange(J - 1, device=device)[:, None]  # [23, 1]
    ax = torch.arange(3, device=device)  # [3]
    Ak[:, k, :, 3 * child[:, None] + ax] = -skew(pc).permute(1, 3, 0, 2)  # indexed dims first: [23, 3, B, 3]
    Ak[:, k, :, 3 * par[:, None] + ax] += skew(pp).permute(1, 3, 0, 2)
    Ak[..., 3 * J:3 * J + nb] = (Rc - Rp) @ jB[child]  # [B, 23, 3, nb]
    t0 = 3 * J + nb
    Ak[:, k, :, t0 + 3 * child[:, None] + ax] = eye.expand(B, J - 1, 3, 3).permute(1, 3, 0, 2)
    Ak[:, k, :, t0 + 3 * par[:, None] + ax] -= eye.expand(B, J - 1, 3, 3).permute(1, 3, 0, 2)
    bk = -(pc - pp)  # [B, 23, 3]
    return Ak.reshape(B, 3 * (J - 1), P), bk.reshape(B, 3 * (J - 1))


def regulariser_rows(model, R: torch.Tensor, bl: torch.Tensor, P: int, w_beta=0.0,
                     beta_prior: torch.Tensor | None = None, w_pose=0.0, depth_prior: torch.Tensor | None = None,
                     w_depth=0.0, depth_target: str = "joint",
                     w_joint=0.0) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    r"""The regulariser rows ``(A_r [B, R, P], b_r [B, R])`` of :func:`~pliks_ref.pliks.build_system`, or Nones.

    In the order shape, pose, depth, joint consistency (:func:`joint_rows`), and only those with a weight > 0
    (module docstring of :mod:`pliks_ref.pliks`), around the linearisation rotations ``R [B, 24, 3, 3]`` and shape
    ``bl [B, nb]`` (both in the system's dtype).
    """
    dtype, device = bl.dtype, bl.device
    B, nb = bl.shape
    e3 = torch.tensor([0.0, 0.0, 1.0], dtype=dtype, device=device)
    rows_A, rows_b = [], []

    def sq(weight):  # sqrt of a float / 0-d / [B] weight, as [B, 1]
        return torch.as_tensor(weight, dtype=dtype, device=device).sqrt().reshape(-1, 1).expand(B, 1)

    if positive(w_beta):
        Ab = torch.zeros(B, nb, P, dtype=dtype, device=device)
        Ab[:, :, 3 * J:3 * J + nb] = torch.eye(nb, dtype=dtype, device=device)
        prior = torch.zeros_like(bl) if beta_prior is None else beta_prior.to(dtype)
        rows_A.append(sq(w_beta)[..., None] * Ab)
        rows_b.append(sq(w_beta) * (prior - bl))
    if positive(w_pose):
        Ap = torch.zeros(B, 3 * J, P, dtype=dtype, device=device)
        Ap[:, :, :3 * J] = torch.eye(3 * J, dtype=dtype, device=device)
        rows_A.append(sq(w_pose)[..., None] * Ap)
        rows_b.append(torch.zeros(B, 3 * J, dtype=dtype, device=device))
    if positive(w_depth):
        Ad = torch.zeros(B, 1, P, dtype=dtype, device=device)
        Ad[:, 0, 3 * J + nb + 2] = 1.0  # t_0z
        rhs = depth_prior.to(dtype)[:, None]  # [B, 1]
        if depth_target == "joint":  # z of (I + [w0]x) R0 j0 + R0 (J0 B) dbeta + t0
            j0, j0_B = root_rest_joint(model, bl)
            p0 = (R[:, 0] @ j0[..., None])[..., 0]  # [B, 3]
            Ad[:, 0, 0:3] = torch.linalg.cross(p0, e3.expand(B, 3), dim=-1)
            Ad[:, 0, 3 * J:3 * J + nb] = R[:, 0, 2] @ j0_B  # [B, nb]
            rhs = rhs - p0[:, 2:]
        rows_A.append(sq(w_depth)[..., None] * Ad)
        rows_b.append(sq(w_depth) * rhs)
    if positive(w_joint):
        Ak, bk = joint_rows(model, R, bl, P)
        rows_A.append(sq(w_joint)[..., None] * Ak)
        rows_b.append(sq(w_joint) * bk)
    if not rows_A:
        return None, None
    return torch.cat(rows_A, dim=1), torch.cat(rows_b, dim=1)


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


def check_rotations(name: str, R: torch.Tensor) -> None:
    """Raise unless every finite ``R [..., 3, 3]`` is a rotation to :data:`ROTATION_TOL` (NaN sets pass: the caller's loss sees them)."""
    Rd = R.detach().double()
    eye = torch.eye(3, dtype=Rd.dtype, device=Rd.device)
    orth = (Rd.transpose(-1, -2) @ Rd - eye).abs().amax((-1, -2))  # [B, 24]
    det = torch.linalg.det(Rd)  # [B, 24]
    bad = (orth > ROTATION_TOL) | ((det - 1).abs() > ROTATION_TOL)  # NaN compares False
    if bool(bad.any()):
        b, k = (int(i) for i in bad.nonzero()[0])
        raise ValueError(f"{name} must hold rotations (R^T R = I, det R = 1 within {ROTATION_TOL:g}); "
                         f"batch element {b}, joint {k} has max|R^T R - I| = {float(orth[b, k]):.3g}, "
                         f"det = {float(det[b, k]):.4g} ({int(bad.sum())} matrices off). Project with "
                         f"pliks_ref.rotations or fix the initialisation")


def check_weight(name: str, weight, B: int) -> None:
    """Raise unless a regulariser weight is a finite float >= 0 or a ``[B]`` tensor of them."""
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


def check_pass_options(iters, linearize: str, linear_model: str) -> None:
    """Check the options every PLIKS solver shares: ``iters >= 1``, ``linearize``, ``linear_model``."""
    if not isinstance(iters, int) or iters < 1:
        raise ValueError(f"iters must be an int >= 1, got {iters!r}")
    if linearize not in ("current", "template"):
        raise ValueError(f"linearize must be 'current' or 'template', got {linearize!r}")
    if linear_model not in ("blended", "segment"):
        raise ValueError(f"linear_model must be 'blended' or 'segment', got {linear_model!r}")


def check_vertex_ids(vertex_ids, num_verts: int) -> int:
    """Check ``vertex_ids`` (None, or a 1-D integer tensor of distinct indices in ``[0, num_verts)``); returns ``n``.

    Returns:
        the number of used vertices: ``num_verts`` for None, else ``len(vertex_ids)``.
    """
    if vertex_ids is None:
        return num_verts
    if not isinstance(vertex_ids, torch.Tensor) or vertex_ids.dim() != 1 or vertex_ids.is_floating_point():
        raise ValueError("vertex_ids must be a 1-D integer tensor of vertex indices")
    if vertex_ids.numel() and (vertex_ids.min() < 0 or vertex_ids.max() >= num_verts):
        raise ValueError(f"vertex_ids must be in [0, {num_verts})")
    if vertex_ids.unique().numel() != vertex_ids.numel():
        raise ValueError("vertex_ids must not repeat a vertex")
    return vertex_ids.numel()


def validate_inputs(model, uv, K, R_init, w, betas_init, beta_prior, depth_prior, w_beta, w_pose, w_depth, iters,
                    method, vertex_ids, linearize, linear_model, depth_target, w_joint=0.0) -> None:
    """Every check of :func:`pliks_ref.pliks.solve`'s arguments (its docstring lists them); raises naming it."""
    if not isinstance(uv, torch.Tensor) or uv.dim() != 3 or uv.shape[-1] != 2:
        raise ValueError(f"uv must have shape [B, n, 2], got {list(getattr(uv, 'shape', [])) or type(uv).__name__}")
    B, n = uv.shape[:2]
    N, nb = model.num_verts, model.num_betas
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
    for name, x in (("betas_init", betas_init), ("beta_prior", beta_prior)):
        if x is not None:
            check_tensor(name, x, (B, nb), f"B, num_betas={nb}")
    for name, x in (("w_beta", w_beta), ("w_pose", w_pose), ("w_depth", w_depth), ("w_joint", w_joint)):
        check_weight(name, x, B)
    if positive(w_depth):
        if depth_prior is None:
            raise ValueError("w_depth > 0 needs depth_prior, a [B] tensor of root depths (metres)")
        check_tensor("depth_prior", depth_prior, (B,), "B root depths in metres")
    check_pass_options(iters, linearize, linear_model)
    if method not in ("structured", "cholesky", "lstsq", "qr"):
        raise ValueError(f"method must be 'structured', 'cholesky', 'lstsq' or 'qr', got {method!r}")
    if depth_target not in ("joint", "t"):
        raise ValueError(f"depth_target must be 'joint' or 't', got {depth_target!r}")
    rows = 2 * n + (nb if positive(w_beta) else 0) + (3 * J if positive(w_pose) else 0) + int(positive(w_depth)) \
        + (3 * (J - 1) if positive(w_joint) else 0)
    if rows < num_unknowns(nb):
        raise ValueError(f"{n} vertices give {rows} equations for {num_unknowns(nb)} unknowns; use more vertices "
                         f"or regularisers")


def cast_inputs(dt, nb, uv, K, R_init, w, betas_init, beta_prior, depth_prior):
    """The solver inputs in the solve dtype ``dt`` (``betas_init`` None -> zeros ``[B, nb]``; other Nones stay None)."""
    opt = lambda x: None if x is None else x.to(dt)  # noqa: E731
    beta0 = torch.zeros(uv.shape[0], nb, dtype=dt, device=uv.device) if betas_init is None else betas_init.to(dt)
    return uv.to(dt), K.to(dt), R_init.to(dt), opt(w), beta0, opt(beta_prior), opt(depth_prior)


@contextmanager
def one_torch_thread(active: bool = True):
    """Run the block with one torch intra-op thread (restored after); a no-op when not ``active``.

    Used around the small batched P x P factorisations on CPU (measured here, torch 2.13 + MKL, 2 cores:
    ``cholesky_ex`` of ``[64, 154, 154]`` takes 0.48 s with 2 threads and 0.009 s with 1: thread
    oversubscription in the batched LAPACK path), and by :mod:`pliks_ref.fast` around the torch
    glue between its numba kernels.
    """
    n = torch.get_num_threads()
    if not active or n == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def few_threads(A: torch.Tensor):
    """:func:`one_torch_thread` for a factorisation of ``A`` (CPU tensors only)."""
    return one_torch_thread(A.device.type == "cpu")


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
    2. **Scaling**: the confidences are so small (or so spread) that :math:`w_i^2` underflows in the normal
       equations: largest :math:`w < 10^{-100}`, or positive :math:`w` spanning more than 100 orders of magnitude.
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
        if pos.numel() and (float(pos.max()) < 1e-100 or float(pos.max() / pos.min()) > 1e100):
            return (f"the confidences w of batch element {b} are badly scaled (largest {float(pos.max()):.3g}, "
                    f"smallest positive {float(pos.min()):.3g}): w^2 underflows in the normal equations; scale w to "
                    f"about 1 (only its ratios matter)")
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

r"""What every PLIKS solver shares: the unknowns, the result, the options, the regulariser rows, casting, threads.

The dense (:mod:`pliks_ref.pliks`), structured (:mod:`pliks_ref.fast`), temporal and multi-view solvers import
from here and :mod:`pliks_ref.checks`, never from each other. :func:`pliks_ref.pliks.solve` builds one
:class:`SolveOptions`, validates it and hands it by name to the structured or the dense loop.

The unknowns: :math:`x = [\omega_{0..23}\ (72),\ \delta\beta\ (n_\beta),\ t_{0..23}\ (72)]`
(:func:`num_unknowns`, :func:`unpack`); the regulariser rows are the module docstring of :mod:`pliks_ref.pliks`.
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass, fields, replace

import torch

from .pose_prior import prior_rows
from .rotations import skew
from .threads import few_threads, one_torch_thread  # noqa: F401  (re-exported: the solvers import them from here)

__all__ = ["J", "PliksResult", "SolveOptions", "TemporalOptions", "MultiviewOptions", "PRESETS", "make_options",
           "num_unknowns",
           "unpack", "model_arrays", "root_rest_joint", "model_transl", "positive", "joint_blocks", "joint_blocks_cols",
           "joint_rows",
           "weighted_joint_blocks", "joint_normal", "blocks_residual", "regulariser_rows",
           "cast_inputs", "one_torch_thread", "few_threads"]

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

    @classmethod
    def cat(cls, parts: list) -> "PliksResult":
        """One result from the results of consecutive parts of a batch (every field concatenated on the batch)."""
        return cls(**{f.name: torch.cat([getattr(p, f.name) for p in parts]) for f in fields(cls)})

    def take(self, idx) -> "PliksResult":
        """The bodies ``idx`` (a slice, or a ``[k]`` index tensor) of the batch, every field cut alike."""
        return type(self)(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})


#: The options that may hold one value per body (``[B]`` weights, ``[B, nb]`` / ``[B]`` priors).
PER_BODY = ("w_beta", "beta_prior", "w_pose", "depth_prior", "w_depth", "w_joint", "w_prior", "pose_prior")


@dataclass(frozen=True, eq=False)
class SolveOptions:
    r"""The options of one PLIKS solve: objective, regularisers, passes, linear model, method, dtype.

    The algebraic objective of :func:`pliks_ref.pliks.solve` (``objective="algebraic"``): Eqs. 6-7 (appendix Eq. 2)
    plus the pose and depth constraints of appendix Sec. 1.2 and 3.2 and the joint-consistency rows (not in the paper):

    .. math::
        \sum_i w_i^2 \|(\hat K_{0:2} - u_i e_3^\top) X_i\|^2 + \omega_\beta \|\beta - \beta_{prior}\|^2
        + \omega_\theta \|\omega\|^2 + \omega_t (z_{root} - z_{prior})^2
        + \omega_J \sum_c \|R_c j_c + t_c - R_{p(c)} j_c - t_{p(c)}\|^2

    Each regulariser enters as rows :math:`\sqrt{\omega}\,(\cdot)` and only when its weight is > 0 somewhere. Built
    once per solve (from ``solve``'s keywords or given as ``options=``) and passed down by name; frozen, the tensors
    it holds are not copied. Checked by the solver it is given to (:func:`pliks_ref.checks.validate_inputs`), which
    names the bad field.

    The default is the *robust* solver, which departs from the paper in three measured ways (docs/results/noise.md):
    ``objective="reprojection"`` (each pass a Gauss-Newton step on the pixel error, :mod:`pliks_ref.reprojection`:
    the algebraic rows' :math:`u_i` inside :math:`A` make noisy pixels pull the body smaller and nearer),
    ``w_joint = 1`` in ``weight_units="image"``. :data:`PRESETS` names the others: ``"paper"`` (the authors' solver)
    and ``"dlt"`` (the algebraic solver with this package's linearisation at the current shape).
    """

    objective: str = "reprojection"
    r"""``"reprojection"``: every pass is a Gauss-Newton step on the reprojection error, its rows built at the
    model's own projection :math:`\hat u_i` and the pixel residual :math:`u_i - \hat u_i` on the right-hand side, the
    first pass started from a rigid translation fit at ``R_init`` (:mod:`pliks_ref.reprojection`); ``"algebraic"``:
    the DLT rows of Eqs. 6-7 (the paper), unbiased only on exact pixels."""
    weight_units: str = "image"
    r"""``"image"``: the regulariser weights are per vertex in pixels, the same for a crop and a full image and any
    number of vertices (:func:`pliks_ref.reprojection.raw_weights`); ``"raw"``: they multiply the rows as given
    (the paper's convention, in units of the image rows, :math:`\text{px} \cdot \text{m}` summed over vertices)."""
    w_beta: float | torch.Tensor = 0.0
    r"""Shape prior weight :math:`\omega_\beta` >= 0, a float or ``[B]``: rows
    :math:`\sqrt{\omega_\beta}\,(\beta_{lin} + \delta\beta - \beta_{prior})` (Eq. 7's :math:`\omega_\beta\|\beta\|`)."""
    beta_prior: torch.Tensor | None = None
    """``[B, nb]`` shape the prior pulls toward (None: zeros, the mean shape)."""
    w_pose: float | torch.Tensor = 0.0
    r"""Pose stabilisation weight :math:`\omega_\theta` >= 0, a float or ``[B]``: rows :math:`\sqrt{\omega_\theta}\,
    \omega` pull each pass's rotation correction to 0 (the pose constraint of appendix Sec. 1.2)."""
    depth_prior: torch.Tensor | None = None
    """``[B]`` root depth targets :math:`z_{prior}` in metres; needed when ``w_depth > 0``."""
    w_depth: float | torch.Tensor = 0.0
    r"""Depth constraint weight :math:`\omega_t` >= 0, a float or ``[B]``: one row
    :math:`\sqrt{\omega_t}\,(z_{root} - z_{prior})` (the translation constraint of appendix Sec. 3.2)."""
    depth_target: str = "joint"
    r"""What ``depth_prior`` constrains: ``"joint"`` the posed root joint's depth (compare with another fit's
    ``joints[:, 0, 2]``) or ``"t"`` the root's skinning translation :math:`t_{0,z}` (the appendix literally)."""
    w_joint: float | torch.Tensor = 1.0
    r"""Joint-consistency weight :math:`\omega_J` >= 0, a float or ``[B]``: 69 rows :func:`joint_rows` tying the free
    per-joint translations of Eq. 6 to the kinematic tree (not in the paper; 0 = the paper's free translations). In
    ``"image"`` units, 1 = a gap of :math:`\delta` metres costs as much as :math:`f\delta/\bar Z` px on every
    vertex."""
    w_prior: float | torch.Tensor = 0.0
    r"""Joint-range pose prior weight :math:`\omega_{prior}` >= 0, a float or ``[B]``: 69 rows pulling each joint's
    relative rotation towards ``pose_prior`` in units of its range (:mod:`pliks_ref.pose_prior`; not in the paper; for
    sparse input such as keypoints, :mod:`pliks_ref.keypoints`). In ``"image"`` units scaled as ``w_pose``."""
    pose_prior: torch.Tensor | None = None
    """``[B, 24, 3]`` relative axis-angle the prior pulls towards (None: zeros, the rest pose; the root unused)."""
    chord_limit: float = 0.2
    r"""The reprojection objective's chord step (:mod:`pliks_ref.reprojection`), at most this share of each pass's
    rotation step, a float >= 0 (0: no chord step)."""
    iters: int = 1
    """Number of Gauss-Newton passes, an int >= 1 (1 = the paper)."""
    linearize: str = "current"
    r"""``"current"``: linearise each pass around the last pass's shape (quadratic convergence); ``"template"``:
    always around ``betas_init`` (the paper and the official code; linear convergence)."""
    linear_model: str = "blended"
    """``"blended"`` (blend weights, the official code) or ``"segment"`` (one-hot segment weights: Eq. 6 literally)."""
    method: str = "structured"
    r"""``"structured"``: :math:`A^\top A` from per-vertex blocks, :mod:`pliks_ref.fast`; or a dense :math:`A` and
    ``"cholesky"``, ``"lstsq"``, ``"qr"`` (:func:`pliks_ref.pliks.solve_least_squares`)."""
    solve_dtype: torch.dtype = torch.float64
    """dtype of the system and its solution (float32 or float64; outputs are cast back to the inputs' dtype)."""
    check_front: bool = True
    """Raise if the solved body has a used vertex at ``z <= 0`` (behind the camera)."""

    def rows(self, sl: slice) -> "SolveOptions":
        """The options of the bodies ``sl`` of the batch: per-body tensors (``[B]`` weights, priors) cut, rest as is."""
        cut = {f: getattr(self, f)[sl] for f in PER_BODY
               if isinstance(getattr(self, f), torch.Tensor) and getattr(self, f).dim() >= 1}
        return replace(self, **cut) if cut else self

    def cast(self, dtype) -> "SolveOptions":
        """The options with the priors ``beta_prior``, ``depth_prior`` in ``dtype`` (the solve dtype)."""
        cut = {f: getattr(self, f).to(dtype) for f in ("beta_prior", "depth_prior", "pose_prior")
               if getattr(self, f) is not None}
        return replace(self, **cut) if cut else self

    def tensors(self) -> tuple:
        """The options that are tensors (priors, tensor weights), for device and autograd decisions."""
        return tuple(v for f in PER_BODY if isinstance(v := getattr(self, f), torch.Tensor))


@dataclass(frozen=True, eq=False)
class TemporalOptions(SolveOptions):
    r""":class:`SolveOptions` of :func:`pliks_ref.temporal.solve`: T frames, one shared shape, smoothness in time.

    .. math::
        \lambda_\theta \sum_{f \ge 1} \|R_f - R_{f-1}\|_F^2 + \lambda_t \sum_{f \ge 1} \|t_f - t_{f-1}\|^2

    (module docstring of :mod:`pliks_ref.temporal`). ``w_beta``, ``w_pose`` are single floats here (one weight for the
    sequence) and ``beta_prior`` is ``[nb]``; ``iters`` defaults to 3. ``method``: ``"structured"`` (block Thomas
    along the frames) or a dense method of the stacked system (:func:`pliks_ref.temporal.solve_naive`).
    ``objective``: ``"algebraic"`` (default) or ``"reprojection"`` (each frame's rows at the model's projection, the
    pixel residual on the right-hand side, as single-view ``solve``'s default; no chord step; raw units). Not
    supported (rejected when set): the depth prior, the joint-consistency rows and the joint-range prior.
    """

    objective: str = "algebraic"
    """Only ``"algebraic"`` (the DLT rows)."""
    weight_units: str = "raw"
    """Only ``"raw"``."""
    w_joint: float | torch.Tensor = 0.0
    """Not supported: 0."""
    iters: int = 3
    """Number of passes, an int >= 1."""
    lambda_pose: float = 0.0
    r"""Rotation smoothness :math:`\lambda_\theta` >= 0 (chordal distance of neighbouring frames' world rotations)."""
    lambda_transl: float = 0.0
    r"""Translation smoothness :math:`\lambda_t` >= 0 on neighbouring frames' free translations :math:`t_j`."""
    transl_joints: str = "all"
    """``"all"``: smooth every joint's free translation; ``"root"``: only :math:`t_0`."""


@dataclass(frozen=True, eq=False)
class MultiviewOptions(SolveOptions):
    r""":class:`SolveOptions` of :func:`pliks_ref.multiview.solve`: one body seen by C calibrated cameras.

    ``iters`` defaults to 3. ``method``: ``"structured"`` (the views' summed normal equations) or a dense method of
    the stacked system (:func:`pliks_ref.multiview.solve_naive`). Not supported (rejected when set): the depth prior
    (C >= 2 calibrated views fix the depth) and the joint-consistency rows.
    """

    objective: str = "algebraic"
    """Only ``"algebraic"`` (the DLT rows)."""
    weight_units: str = "raw"
    """Only ``"raw"``."""
    w_joint: float | torch.Tensor = 0.0
    """Not supported: 0."""
    iters: int = 3
    """Number of passes, an int >= 1."""
    fused: bool | None = None
    """None: the numba kernels when possible; False: pure torch (the differentiable path)."""


#: Named solvers of :func:`pliks_ref.pliks.solve` (``preset=``; keywords given beside override their fields):
#: ``"robust"`` the default; ``"paper"`` the authors' solver (algebraic rows, raw weights, free per-joint
#: translations, every pass linearised at ``betas_init``: Eq. 6 and the official code; no regulariser unless
#: given, as in Table 2); ``"dlt"`` the same rows linearised at the current shape (this package's algebraic solver,
#: quadratic convergence on exact pixels).
PRESETS = {"robust": SolveOptions(),
           "paper": SolveOptions(objective="algebraic", weight_units="raw", w_joint=0.0, linearize="template"),
           "dlt": SolveOptions(objective="algebraic", weight_units="raw", w_joint=0.0)}


def make_options(cls, options, option_kw: dict, where: str, preset: str | None = None):
    """The options of a solver call: ``options`` as given, or ``cls(**option_kw)`` from the call's keywords.

    Args:
        cls: the options class (:class:`SolveOptions` or a subclass); options: an instance or None;
        option_kw: the option keywords of the call; where: the function's name, for the messages;
        preset: a name of :data:`PRESETS` (``SolveOptions`` only) whose fields ``option_kw`` then override.

    Raises:
        TypeError: an unknown keyword or preset, ``options`` of another type, or both ``options`` and option keywords.
    """
    if preset is not None:
        if cls is not SolveOptions or options is not None:
            raise TypeError(f"{where}(): preset= goes with option keywords only (not with options=)")
        if preset not in PRESETS:
            raise TypeError(f"{where}(): preset must be one of {sorted(PRESETS)}, got {preset!r}")
    if options is None:
        unknown = sorted(set(option_kw) - {f.name for f in fields(cls)})
        if unknown:
            raise TypeError(f"{where}() got unexpected keyword argument(s) {unknown}")
        return cls(**option_kw) if preset is None else replace(PRESETS[preset], **option_kw)
    if type(options) is not cls:
        raise TypeError(f"{where}(): options must be a {cls.__name__}, got {type(options).__name__}")
    if option_kw:
        raise TypeError(f"{where}(): pass the options either as options={cls.__name__}(...) or as keywords, not both "
                        f"(got options and {sorted(option_kw)})")
    return options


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


_REGRESSED: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def regressed_joints(model, dtype, device) -> tuple[torch.Tensor, torch.Tensor]:
    r"""The rest joints' template and shape parts, :math:`\mathcal J \bar x` ``[24, 3]`` and :math:`\mathcal J \mathbf B`
    ``[24, 3, nb]`` (the regressor applied to the template and the shape directions), cached per model, dtype and
    device; keyed on the arrays' storage and in-place version (an edited model gets new entries), and never cached
    when one of them requires grad."""
    arrays = (model.J_regressor, model.v_template, model.shapedirs)
    key = (dtype, str(device)) + tuple((t.data_ptr(), t._version, tuple(t.shape)) for t in arrays)
    cache = _REGRESSED.setdefault(model, {})
    if key not in cache:
        Jr = model.J_regressor.to(dtype=dtype, device=device)  # [24, N]
        out = (Jr @ model.v_template.to(dtype=dtype, device=device),
               torch.einsum("jn,ncl->jcl", Jr, model.shapedirs.to(dtype=dtype, device=device)))
        if any(t.requires_grad for t in arrays):
            return out
        cache[key] = out
    return cache[key]


def root_rest_joint(model, betas: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Rest root joint ``j0 = J_0 (x_bar + B beta)`` ``[B, 3]`` and its shape Jacobian ``J_0 B`` ``[3, nb]``."""
    j_tmpl, jB = regressed_joints(model, betas.dtype, betas.device)
    return j_tmpl[0] + betas @ jB[0].T, jB[0]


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
    if isinstance(weight, (int, float)):  # the common case, without a tensor (a per-call cost at batch 1)
        return weight > 0
    t = torch.as_tensor(weight)
    return bool((t > 0).any())


def joint_blocks(model, R: torch.Tensor, bl: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    r"""The kinematic-consistency rows as compact blocks: child and parent agree on the joint (:func:`joint_rows`).

    Skinning poses segment :math:`j` rigidly, :math:`x \mapsto R_j x + t_j`, and a child rotates about its joint,
    so the child's and the parent's transforms map the rest joint :math:`j_c(\beta)` to the same point:
    :math:`R_c j_c + t_c = R_p j_c + t_p` for every joint :math:`c` with parent :math:`p`. PLIKS leaves the 24
    translations free (paper Eq. 6); these rows tie them to the kinematic tree. Linearised like the image rows,
    :math:`R = (I + [\omega]_\times)\tilde R` and :math:`j_c(\beta) = \tilde j_c + J_c \mathbf B\, \delta\beta`
    (:math:`\tilde j_c = J_c(\bar x + \mathbf B \beta_{lin})`, the rotation correction acting on :math:`\tilde j_c`):

    .. math::
        -[\tilde R_c \tilde j_c]_\times \omega_c + [\tilde R_p \tilde j_c]_\times \omega_p
        + (\tilde R_c - \tilde R_p) J_c \mathbf B\, \delta\beta + t_c - t_p = -(\tilde R_c - \tilde R_p)\,\tilde j_c

    (metres; exact at any true skinned pose). Not in the paper: an optional constraint (``w_joint``). Each child's
    3 rows touch only :math:`k = 12 + n_\beta` unknowns (its and its parent's :math:`\omega, t`, and :math:`\delta\beta`).

    Args:
        model: body model (``J_regressor [24, N]``, ``v_template``, ``shapedirs``, ``parents``).
        R: ``[B, 24, 3, 3]`` linearisation world rotations. bl: ``[B, nb]`` linearisation shape.

    Returns:
        ``cols [23, k]`` (the unknowns, public order), ``A [B, 23, 3, k]``, ``b [B, 23, 3]`` in ``bl``'s dtype,
        children in order 1..23.
    """
    dtype, device = bl.dtype, bl.device
    B, nb = bl.shape
    j_tmpl, jB = regressed_joints(model, dtype, device)  # [24, 3], [24, 3, nb]
    jrest = j_tmpl + torch.einsum("jcl,bl->bjc", jB, bl)  # [B, 24, 3] rest joints
    child = torch.arange(1, J, device=device)  # [23]
    par = torch.as_tensor(list(model.parents), device=device)[child]  # [23]
    Rc, Rp = R[:, child].to(dtype), R[:, par].to(dtype)  # [B, 23, 3, 3]
    jc = jrest[:, child]  # [B, 23, 3]
    pc, pp = (Rc @ jc[..., None])[..., 0], (Rp @ jc[..., None])[..., 0]  # [B, 23, 3]: the joint by child / parent
    eye = torch.eye(3, dtype=dtype, device=device).expand(B, J - 1, 3, 3)
    A = torch.cat([-skew(pc), skew(pp), (Rc - Rp) @ jB[child], eye, -eye], -1)  # [B, 23, 3, 12 + nb]
    return joint_blocks_cols(model, nb, device), A, -(pc - pp)


def joint_blocks_cols(model, nb: int, device=None) -> torch.Tensor:
    """``cols [23, 12 + nb]``: the unknowns (public order) of :func:`joint_blocks`' child-parent blocks."""
    child = torch.arange(1, J, device=device)
    par = torch.as_tensor(list(model.parents), device=device)[child]
    ax, t0 = torch.arange(3, device=device), 3 * J + nb
    return torch.cat([3 * child[:, None] + ax, 3 * par[:, None] + ax, (3 * J + torch.arange(nb, device=device)).expand(
        J - 1, nb), t0 + 3 * child[:, None] + ax, t0 + 3 * par[:, None] + ax], 1)


def joint_rows(model, R: torch.Tensor, bl: torch.Tensor, P: int) -> tuple[torch.Tensor, torch.Tensor]:
    r"""The kinematic-consistency rows ``(A_k [B, 3 (J-1), P], b_k [B, 3 (J-1)])``: :func:`joint_blocks` written out.

    Args:
        model: body model. R: ``[B, 24, 3, 3]`` linearisation world rotations. bl: ``[B, nb]`` linearisation shape.
        P: unknowns.

    Returns:
        ``A_k [B, 69, P]``, ``b_k [B, 69]`` in ``bl``'s dtype, children in order 1..23.
    """
    cols, A, b = joint_blocks(model, R, bl)
    B = bl.shape[0]
    Ak = A.new_zeros(B, J - 1, 3, P)
    Ak[:, torch.arange(J - 1, device=A.device)[:, None], :, cols] = A.permute(1, 3, 0, 2)  # indexed dims first
    return Ak.reshape(B, 3 * (J - 1), P), b.reshape(B, 3 * (J - 1))


def weighted_joint_blocks(model, R: torch.Tensor, bl: torch.Tensor, w_joint) -> tuple:
    r""":func:`joint_blocks` ``(cols, A, b)`` with the rows multiplied by :math:`\sqrt{\omega_J}` (``w_joint``: a float or
    ``[B]``)."""
    cols, A, b = joint_blocks(model, R, bl)
    sw = torch.as_tensor(w_joint, dtype=A.dtype, device=A.device).sqrt().reshape(-1, 1, 1).expand(bl.shape[0], 1, 1)
    return cols, A * sw[..., None], b * sw


def joint_normal(model, R: torch.Tensor, bl: torch.Tensor, w_joint, N: torch.Tensor, rhs: torch.Tensor) -> tuple:
    r"""Add the joint rows' share to the normal equations ``N [B, P, P]``, ``rhs [B, P]``, from :func:`joint_blocks`.

    .. math::
        N \mathrel{+}= \omega_J \sum_c A_c^\top A_c,\qquad \mathrm{rhs} \mathrel{+}= \omega_J \sum_c A_c^\top b_c

    scattered to the blocks' columns (no ``[B, 69, P]`` matrix; in place when no gradient is recorded). Args:
    ``R [B, 24, 3, 3]``, ``bl [B, nb]``, ``w_joint`` (float or ``[B]``), ``N``, ``rhs``. Returns ``(N, rhs, blocks)``,
    ``blocks = (cols, sqrt(w) A, sqrt(w) b)`` for :func:`blocks_residual`.
    """
    cols, A, b = weighted_joint_blocks(model, R, bl, w_joint)
    B, P, k = bl.shape[0], N.shape[-1], cols.shape[1]
    At = A.reshape(B * (J - 1), 3, k).transpose(1, 2)  # [B 23, k, 3]
    G = (At @ At.transpose(1, 2)).reshape(B, -1)  # [B, 23 k k]
    g = (At @ b.reshape(B * (J - 1), 3, 1)).reshape(B, -1)  # [B, 23 k]
    flat = (cols[:, :, None] * P + cols[:, None, :]).flatten()  # [23 k k]
    grad = torch.is_grad_enabled() and any(t.requires_grad for t in (N, rhs, G))
    if grad:
        N = N.reshape(B, P * P).index_add(1, flat, G).view(B, P, P)
        rhs = rhs.index_add(1, cols.flatten(), g)
    else:
        N.view(B, P * P).index_add_(1, flat, G)
        rhs.index_add_(1, cols.flatten(), g)
    return N, rhs, (cols, A, b)


def blocks_residual(blocks, x: torch.Tensor, e: torch.Tensor | None = None) -> torch.Tensor:
    """``A^T e [B, P]`` of :func:`joint_normal`'s weighted blocks, ``e = b - A x [B, 23, 3]`` at a solution ``x [B, P]``
    unless given (the chord step's, :func:`pliks_ref.reprojection.chord_joint_gaps`)."""
    cols, A, b = blocks
    e = b - torch.einsum("bgrk,bgk->bgr", A, x[:, cols]) if e is None else e  # [B, 23, 3]
    return torch.zeros_like(x).index_add_(1, cols.flatten(), torch.einsum("bgrk,bgr->bgk", A, e).reshape(x.shape[0], -1))


def regulariser_rows(model, R: torch.Tensor, bl: torch.Tensor, P: int,
                     options: SolveOptions) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    r"""The regulariser rows ``(A_r [B, R, P], b_r [B, R])`` of :func:`~pliks_ref.pliks.build_system`, or Nones.

    .. math::
        \sqrt{\omega_\beta}\,(\beta_{lin} + \delta\beta - \beta_{prior}),\quad \sqrt{\omega_\theta}\,\omega,\quad
        \sqrt{\omega_t}\,(z_{root} - z_{prior}),\quad \text{the prior rows},\quad \sqrt{\omega_J}\,(\text{joint rows})

    In that order (shape: Eq. 7; pose and depth: the constraints appendix Sec. 1.2 and 3.2 add to appendix Eq. 2;
    joint consistency :func:`joint_rows`, not in the paper), and only those with a weight > 0 (module docstring of
    :mod:`pliks_ref.pliks`).

    Args:
        model: body model; R: ``[B, 24, 3, 3]`` linearisation rotations; bl: ``[B, nb]`` linearisation shape (both in
            the system's dtype); P: unknowns; options: the weights and priors (:class:`SolveOptions`).

    Returns:
        ``(A_r, b_r)`` in ``bl``'s dtype, or ``(None, None)`` when every weight is 0.
    """
    dtype, device = bl.dtype, bl.device
    B, nb = bl.shape
    e3 = torch.tensor([0.0, 0.0, 1.0], dtype=dtype, device=device)
    rows_A, rows_b = [], []
    w_beta, w_pose, w_depth, w_joint = options.w_beta, options.w_pose, options.w_depth, options.w_joint

    def sq(weight):  # sqrt of a float / 0-d / [B] weight, as [B, 1]
        return torch.as_tensor(weight, dtype=dtype, device=device).sqrt().reshape(-1, 1).expand(B, 1)

    if positive(w_beta):
        Ab = torch.zeros(B, nb, P, dtype=dtype, device=device)
        Ab[:, :, 3 * J:3 * J + nb] = torch.eye(nb, dtype=dtype, device=device)
        prior = torch.zeros_like(bl) if options.beta_prior is None else options.beta_prior.to(dtype)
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
        rhs = options.depth_prior.to(dtype)[:, None]  # [B, 1]
        if options.depth_target == "joint":  # z of (I + [w0]x) R0 j0 + R0 (J0 B) dbeta + t0
            j0, j0_B = root_rest_joint(model, bl)
            p0 = (R[:, 0] @ j0[..., None])[..., 0]  # [B, 3]
            Ad[:, 0, 0:3] = torch.linalg.cross(p0, e3.expand(B, 3), dim=-1)
            Ad[:, 0, 3 * J:3 * J + nb] = R[:, 0, 2] @ j0_B  # [B, nb]
            rhs = rhs - p0[:, 2:]
        rows_A.append(sq(w_depth)[..., None] * Ad)
        rows_b.append(sq(w_depth) * rhs)
    if positive(options.w_prior):
        Aq, bq = prior_rows(R, P, options.w_prior, options.pose_prior)
        rows_A.append(Aq)
        rows_b.append(bq)
    if positive(w_joint):
        Ak, bk = joint_rows(model, R, bl, P)
        rows_A.append(sq(w_joint)[..., None] * Ak)
        rows_b.append(sq(w_joint) * bk)
    if not rows_A:
        return None, None
    return torch.cat(rows_A, dim=1), torch.cat(rows_b, dim=1)


def cast_inputs(dt, nb: int, uv, K, R_init, w, betas_init, options: SolveOptions):
    """The solver inputs in the solve dtype ``dt``: ``(uv, K, R, w, beta0, options)``.

    ``betas_init`` None -> zeros ``[B, nb]``, ``w`` None stays None; the options' priors are cast
    (:meth:`SolveOptions.cast`).
    """
    beta0 = torch.zeros(uv.shape[0], nb, dtype=dt, device=uv.device) if betas_init is None else betas_init.to(dt)
    return uv.to(dt), K.to(dt), R_init.to(dt), None if w is None else w.to(dt), beta0, options.cast(dt)

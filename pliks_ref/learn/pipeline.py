r"""The end-to-end PLIKS pipeline: network outputs -> back-projection -> ARE -> PLIKS (paper Sec. 3, Fig. 2).

A network (:mod:`pliks_ref.learn.models`) maps a crop of size :math:`S \times S` to, for ``n`` used
vertices (a subset, ``vertex_ids``), pixel-aligned :math:`X^I_{uvd}` in *normalised* crop
coordinates, confidences :math:`w`, a shape :math:`\tilde\beta` and a weak-perspective camera
:math:`\tilde c = (s, t_x, t_y)`. Conventions used everywhere in training and evaluation:

* normalised coordinates: :math:`u_{px} = (u + 1)\,S / 2` (the crop's pixel frame of
  :func:`pliks_ref.camera.project`: the box edges are at 0 and S);
* :math:`d` = vertex depth minus root-joint depth (metres, camera frame);
* weak perspective: a root-relative camera-frame point :math:`X` (metres) lands at
  :math:`u = s X_x + t_x,\ v = s X_y + t_y`; under a pinhole of focal :math:`f` (pixels) at the
  crop centre this is the depth :math:`c_d = 2 f / (s S)` (:func:`weak_perspective_depth`).

Then (paper Eq. 2) the mesh is lifted with a *fixed* camera :math:`K_f` (focal 1000 px for a
224 crop, scaled to ``S``, principal point at the centre):

.. math::
    X = K_f^{-1} [u_{px}, v_{px}, 1]^\top (d + c_d)

ARE (:func:`pliks_ref.are.estimate_rotations`) turns :math:`X` into world rotations
:math:`\tilde R`; **ARE-only** output poses the body with :math:`\tilde R, \tilde\beta` and puts
its root on the ray of :math:`(t_x, t_y)` at depth :math:`c_d` (weak perspective, Table 7 row 1).
**PLIKS** (:func:`pliks_ref.pliks.solve`) refines :math:`\tilde R, \tilde\beta` from the pixels
:math:`u_{px}` and :math:`w` under the intrinsics it is given: the crop's known :math:`\hat K`
(``"known"``), a full-image guess :math:`f = \sqrt{W^2 + H^2}` cropped like the image
(``"fov"``), or a near-orthographic :math:`K` (``"weak"``, focal 5000 px per 224): the ablation
rows of the paper's Table 7 (:func:`solver_intrinsics`).

Regulariser weights are given in *pixel units*: the image rows of the DLT system have residual
:math:`w_i Z_i \delta u_i` (metres x pixels), so :func:`regulariser_scale` multiplies a weight
:math:`\omega` by :math:`\sum_i w_i^2 \hat Z^2` (:math:`\hat Z` = an estimate of the root depth
under the solver's K), making :math:`\omega = 1` cost one unit of :math:`\|\beta - \tilde\beta\|^2`
(or :math:`\|\omega\|^2`) as much as a 1-pixel RMS reprojection error over the used vertices.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..are import estimate_rotations, world_to_relative
from ..camera import FIXED_FOCAL_224, crop_intrinsics, fixed_intrinsics, split_inplane_rotation
from ..pliks import solve
from ..rotations import axis_angle_to_matrix

__all__ = ["FIXED_FOCAL_224", "WEAK_FOCAL_224", "MODES", "fixed_intrinsics", "to_pixels", "to_normalised",
           "weak_perspective_depth", "weak_perspective_project", "lift_mesh", "regulariser_scale",
           "solver_intrinsics", "targets", "are_stage", "pliks_stage", "StageOutput"]

WEAK_FOCAL_224 = 5000.0   # a near-orthographic camera (the weak-perspective convention of SPIN-like codes)
MODES = ("are", "weak", "fov", "known")


def to_pixels(uv: torch.Tensor, size: int) -> torch.Tensor:
    """Normalised crop coordinates ``[..., 2]`` in [-1, 1] -> pixels: :math:`(u + 1) S / 2`."""
    return (uv + 1.0) * (size / 2.0)


def to_normalised(uv_px: torch.Tensor, size: int) -> torch.Tensor:
    """Pixels ``[..., 2]`` -> normalised crop coordinates: :math:`2 u / S - 1`."""
    return uv_px * (2.0 / size) - 1.0


def weak_perspective_depth(cam: torch.Tensor, size: int, focal: float | torch.Tensor) -> torch.Tensor:
    r"""Root depth equivalent to the weak-perspective scale: :math:`c_d = 2 f / (s S)`.

    Args:
        cam: ``[B, 3]`` (s, tx, ty), s > 0.
        size: crop side S.
        focal: focal length in pixels of the crop camera (float or ``[B]``).

    Returns:
        ``[B]`` depth in metres.
    """
    return 2.0 * focal / (cam[:, 0] * size)


def weak_perspective_project(X: torch.Tensor, cam: torch.Tensor) -> torch.Tensor:
    r"""Weak perspective: :math:`u = s (X_x - X_{0,x}) + t_x`, :math:`v = s (X_y - X_{0,y}) + t_y` (normalised).

    Args:
        X: ``[B, J, 3]`` camera-frame points; joint 0 (the root) is the reference.
        cam: ``[B, 3]`` (s, tx, ty).

    Returns:
        ``[B, J, 2]`` normalised crop coordinates.
    """
    rel = X[..., :2] - X[:, :1, :2]  # [B, J, 2] root-relative
    return cam[:, None, :1] * rel + cam[:, None, 1:]


def lift_mesh(uvd: torch.Tensor, cam: torch.Tensor, size: int, K: torch.Tensor | None = None) -> torch.Tensor:
    r"""Network mesh in the camera frame, paper Eq. 2: :math:`X = K^{-1}[u_{px}, v_{px}, 1]^\top (d + c_d)`.

    Args:
        uvd: ``[B, n, 3]`` normalised (u, v) and root-relative depth d (metres).
        cam: ``[B, 3]`` weak-perspective camera; :math:`c_d` from :func:`weak_perspective_depth`.
        size: crop side S.
        K: ``[B, 3, 3]`` crop intrinsics (default: the fixed :func:`fixed_intrinsics`).

    Returns:
        ``[B, n, 3]`` camera-frame vertices (metres).
    """
    B = uvd.shape[0]
    if K is None:
        K = fixed_intrinsics(size, batch=B, dtype=uvd.dtype, device=uvd.device)
    f = K[:, 0, 0]
    cd = weak_perspective_depth(cam, size, f)  # [B]
    uv1 = torch.cat([to_pixels(uvd[..., :2], size), torch.ones_like(uvd[..., :1])], -1)  # [B, n, 3]
    rays = torch.linalg.solve(K[:, None], uv1[..., None])[..., 0]  # [B, n, 3], rays_z == 1
    return rays * (uvd[..., 2:] + cd[:, None, None])


def regulariser_scale(w: torch.Tensor, K: torch.Tensor, cam: torch.Tensor, size: int) -> torch.Tensor:
    r"""Pixel-unit scale of the PLIKS regularisers: :math:`\sum_i w_i^2\, \hat Z^2` (module docstring).

    :math:`\hat Z = c_d\, f_K / f_f`: the weak-perspective root depth re-expressed for the solver's
    focal :math:`f_K = \sqrt{|\det \hat K_{0:2,0:2}|}` (the same image size at another focal).
    Detached: it sets units, it is not learnt through.

    Args:
        w: ``[B, n]`` confidences. K: ``[B, 3, 3]`` solver intrinsics. cam: ``[B, 3]``. size: S.

    Returns:
        ``[B]``.
    """
    fK = K[:, :2, :2].det().abs().sqrt()  # [B]
    z = weak_perspective_depth(cam, size, fK)
    return ((w ** 2).sum(-1) * z ** 2).detach()


def solver_intrinsics(mode: str, K: torch.Tensor, size: int, K_full: torch.Tensor | None = None,
                      bbox_center: torch.Tensor | None = None, bbox_size: torch.Tensor | None = None,
                      rotation: torch.Tensor | None = None) -> torch.Tensor:
    r"""The crop intrinsics PLIKS is given in each ablation row (paper Table 7).

    * ``"known"``: the crop's true :math:`\hat K` (``K``);
    * ``"fov"``: the full image's size from ``K_full`` (:math:`W = 2 c_x`, :math:`H = 2 c_y`), focal
      :math:`\sqrt{W^2 + H^2}` at the image centre, then the same crop (``bbox_*``, ``rotation``);
    * ``"weak"``: :func:`fixed_intrinsics` with focal 5000 per 224 (near orthographic).

    Args:
        mode: one of ``"known"``, ``"fov"``, ``"weak"``.
        K: ``[B, 3, 3]`` true crop intrinsics. size: crop side S.
        K_full, bbox_center, bbox_size, rotation: ``[B, 3, 3]``, ``[B, 2]``, ``[B]``, ``[B]`` (``"fov"`` only).

    Returns:
        ``[B, 3, 3]``.
    """
    B = K.shape[0]
    if mode == "known":
        return K
    if mode == "weak":
        return fixed_intrinsics(size, WEAK_FOCAL_224, batch=B, dtype=K.dtype, device=K.device)
    if mode == "fov":
        if K_full is None or bbox_center is None or bbox_size is None:
            raise ValueError("mode='fov' needs K_full [B, 3, 3], bbox_center [B, 2] and bbox_size [B]")
        W, H = 2 * K_full[:, 0, 2], 2 * K_full[:, 1, 2]  # [B]
        f = (W ** 2 + H ** 2).sqrt()
        Kg = torch.zeros_like(K_full)
        Kg[:, 0, 0], Kg[:, 1, 1], Kg[:, 0, 2], Kg[:, 1, 2], Kg[:, 2, 2] = f, f, W / 2, H / 2, 1.0
        rot = torch.zeros(B, dtype=K.dtype, device=K.device) if rotation is None else rotation
        Kc = crop_intrinsics(Kg, bbox_center.to(K.dtype), bbox_size.to(K.dtype), size, rot)
        # the stored true K is the roll-free factor of the rotated crop; do the same for the guess
        return split_inplane_rotation(Kc)[0] if rotation is not None and bool((rot != 0).any()) else Kc
    raise ValueError(f"mode must be one of 'known', 'fov', 'weak', got {mode!r}")


def targets(model, pose: torch.Tensor, betas: torch.Tensor, transl: torch.Tensor, K: torch.Tensor, size: int,
            vertex_ids: torch.Tensor) -> dict[str, torch.Tensor]:
    r"""Ground truth for a batch, computed with the body model (vertices are not stored on disk).

    .. math::
        uvd_i = \big(2\,\pi_{\hat K}(X_i)/S - 1,\ Z_i - Z_{root}\big)

    Args:
        model: the body model the data was rendered with.
        pose: ``[B, 24, 3]``; betas: ``[B, nb]``; transl: ``[B, 3]``; K: ``[B, 3, 3]`` crop intrinsics.
        size: crop side S. vertex_ids: ``[n]`` the network's vertices.

    Returns:
        dict ``verts [B, N, 3]``, ``joints [B, 24, 3]``, ``R_rel [B, 24, 3, 3]``, ``betas [B, nb]``,
        ``uvd [B, n, 3]``, ``joints2d [B, 24, 2]`` (normalised).
    """
    out = model(betas=betas, pose=pose, transl=transl, pose_blendshapes=False)
    Kx = K[:, None]  # [B, 1, 3, 3]

    def proj(X):  # [B, m, 3] -> normalised [B, m, 2]
        p = (Kx @ X[..., None])[..., 0]  # [B, m, 3]
        return to_normalised(p[..., :2] / p[..., 2:], size)

    Xs = out.verts[:, vertex_ids]  # [B, n, 3]
    d = Xs[..., 2:] - out.joints[:, :1, 2:]  # [B, n, 1]
    return dict(verts=out.verts, joints=out.joints, R_rel=axis_angle_to_matrix(pose), betas=betas,
                uvd=torch.cat([proj(Xs), d], -1), joints2d=proj(out.joints))


@dataclass
class StageOutput:
    """A pipeline stage's body: ``R_rel [B,24,3,3]``, ``R_world``, ``betas [B,nb]``, ``transl [B,3]``,
    ``verts [B,N,3]``, ``joints [B,24,3]`` (camera frame), ``joints2d [B,24,2]`` (normalised crop)."""

    R_rel: torch.Tensor
    R_world: torch.Tensor
    betas: torch.Tensor
    transl: torch.Tensor
    verts: torch.Tensor
    joints: torch.Tensor
    joints2d: torch.Tensor


def are_stage(model, uvd: torch.Tensor, w: torch.Tensor, betas: torch.Tensor, cam: torch.Tensor, size: int,
              vertex_ids: torch.Tensor) -> StageOutput:
    r"""ARE only (weak perspective): lift (Eq. 2), Kabsch per segment (Eq. 3), pose the body with :math:`\tilde\beta`.

    The root goes on the fixed camera's ray through :math:`(t_x, t_y)` at depth :math:`c_d`;
    ``joints2d`` is the weak-perspective projection (used by :math:`L_{2d}` in pre-training).

    Args:
        model: body model. uvd: ``[B, n, 3]``. w: ``[B, n]``. betas: ``[B, nb]``. cam: ``[B, 3]``.
        size: crop side S. vertex_ids: ``[n]``.

    Returns:
        :class:`StageOutput`.
    """
    B = uvd.shape[0]
    X = lift_mesh(uvd, cam, size)  # [B, n, 3]
    R_world = estimate_rotations(model, X, betas, w=w, vertex_ids=vertex_ids)  # [B, 24, 3, 3]
    R_rel = world_to_relative(R_world, model.parents)
    out = model(betas=betas, pose=R_rel, pose_blendshapes=False)
    Kf = fixed_intrinsics(size, batch=B, dtype=uvd.dtype, device=uvd.device)
    cd = weak_perspective_depth(cam, size, Kf[:, 0, 0])  # [B]
    root_px = to_pixels(cam[:, 1:], size)  # [B, 2]
    root = torch.linalg.solve(Kf, torch.cat([root_px, torch.ones_like(root_px[:, :1])], -1)[..., None])[..., 0]
    transl = root * cd[:, None] - out.joints[:, 0]  # [B, 3]
    return StageOutput(R_rel=R_rel, R_world=R_world, betas=betas, transl=transl, verts=out.verts + transl[:, None],
                       joints=out.joints + transl[:, None], joints2d=weak_perspective_project(out.joints, cam))


def pliks_stage(model, uvd: torch.Tensor, w: torch.Tensor, betas: torch.Tensor, cam: torch.Tensor, size: int,
                vertex_ids: torch.Tensor, R_init: torch.Tensor, K: torch.Tensor, w_beta: float = 0.1,
                w_pose: float = 0.0, method: str = "structured", iters: int = 1, w_joint: float = 0.0,
                solver: str = "dlt") -> StageOutput:
    r"""PLIKS refinement (Eqs. 6-7) of the ARE rotations from the predicted pixels under the intrinsics ``K``.

    .. math::
        \min\ \sum_i w_i^2 \|(\hat K_{0:2} - u_i e_3^\top) X_i\|^2 + \lambda\,\omega_\beta \|\beta - \tilde\beta\|^2
        + \lambda\,\omega_\theta \|\omega\|^2
        + \lambda\,\omega_J\, (f / \hat Z)^2 \sum_c \|R_c j_c + t_c - R_{p(c)} j_c - t_{p(c)}\|^2,
        \qquad \lambda = \texttt{regulariser\_scale}

    One pass by default (``iters``), linearised at :math:`(\tilde R, \tilde\beta)`; float64 solve; no
    front-of-camera check (early in training the predictions can be inconsistent; the loss sees the result).

    Args:
        model, uvd, w, betas, cam, size, vertex_ids: as in :func:`are_stage`.
        R_init: ``[B, 24, 3, 3]`` ARE world rotations. K: ``[B, 3, 3]`` solver intrinsics.
        w_beta, w_pose: regulariser weights in pixel units (module docstring).
        w_joint: joint-consistency weight (:func:`pliks_ref.system.joint_rows`; not in the paper), in pixel
            units too: a gap between child and parent of :math:`\delta` metres costs as much as a reprojection
            error of :math:`f\delta/\hat Z` px (its size in the image) on every used vertex. 0 = the paper's solver.
        method: :func:`pliks_ref.pliks.solve` method.
        iters: Gauss-Newton passes (1 = the paper).
        solver: ``"dlt"`` (default; training and the shipped numbers): the algebraic rows above, weights scaled by
            ``regulariser_scale``; ``"robust"``: :func:`~pliks_ref.pliks.solve`'s ``preset="robust"`` (a Gauss-Newton
            step on the pixel error per pass), given ``w_beta`` / ``w_pose`` / ``w_joint`` unscaled in its image units
            (``w_joint = 0`` gives the preset's 1.0).

    Returns:
        :class:`StageOutput` (``joints2d`` = perspective projection with ``K``).
    """
    if solver not in ("dlt", "robust"):
        raise ValueError(f"solver must be 'dlt' or 'robust', got {solver!r}")
    if w_joint < 0:
        raise ValueError(f"w_joint must be >= 0 (pixel units), got {w_joint}")
    uv = to_pixels(uvd[..., :2], size)
    if solver == "robust":  # the preset scales its weights itself (pliks_ref.reprojection.raw_weights)
        res = solve(model, uv, K, R_init, w=w, betas_init=betas, preset="robust", w_beta=w_beta, beta_prior=betas,
                    w_pose=w_pose, w_joint=w_joint if w_joint > 0 else 1.0, vertex_ids=vertex_ids, method=method,
                    iters=iters, check_front=False)
    else:
        lam = regulariser_scale(w, K, cam, size)  # [B]
        wb = lam * w_beta
        wp = lam * w_pose if w_pose > 0 else 0.0
        # lam (f / Z)^2 = sum_i w_i^2 f^2 (f^2 = |det K_{0:2,0:2}|): a joint gap in pixels of its image
        wj = (w_joint * (w ** 2).sum(-1) * K[:, :2, :2].det().abs()).detach() if w_joint > 0 else 0.0  # [B]
        res = solve(model, uv, K, R_init, w=w, betas_init=betas, preset="dlt", w_beta=wb, beta_prior=betas,
                    w_pose=wp, vertex_ids=vertex_ids, method=method, iters=iters, check_front=False, w_joint=wj)
    p = (K[:, None] @ res.joints[..., None])[..., 0]  # [B, 24, 3]
    j2d = to_normalised(p[..., :2] / p[..., 2:].clamp_min(1e-3), size)
    R_rel = world_to_relative(res.R_world, model.parents)
    return StageOutput(R_rel=R_rel, R_world=res.R_world, betas=res.betas, transl=res.transl, verts=res.verts,
                       joints=res.joints, joints2d=j2d)

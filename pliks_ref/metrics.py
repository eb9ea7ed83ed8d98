r"""Evaluation metrics of 3D human pose and shape estimation, each with its convention stated.

All inputs are in metres and all errors are returned in **millimetres**. Shapes: ``pred`` and
``gt`` are ``[B, J, 3]`` (joints) or ``[B, N, 3]`` (vertices). Functions return per-sample values
``[B]``; average them over a data set yourself (so that sets of different sizes combine exactly).

* **MPJPE** (mean per-joint position error): mean Euclidean joint distance after aligning the
  root (``root_relative=True``: subtract each skeleton's root joint, the usual protocol) or in the
  camera frame (``root_relative=False``: absolute).
* **PA-MPJPE**: MPJPE after the similarity Procrustes alignment (rotation, uniform scale,
  translation; with the reflection fix) of ``pred`` onto ``gt``.
* **PVE** (per-vertex error, a.k.a. MPVPE / V2V): mean vertex distance, root-aligned with the
  given root joints or absolute.
* **MRPE** (mean root position error): distance of the absolute root positions, and its
  ``x, y, z`` parts (absolute differences per axis).
* **Pixel error**: per-sample median (and any quantile) of the 2D distance between predicted and
  ground-truth vertex pixels (:func:`pixel_error`; pixels of the crop, not mm).
* **Mirror confusion** (:func:`mirror_confusion`): the fraction of distal limb segments (forearms,
  wrists, hands, shins, ankles, feet) whose predicted 2D centroid lies closer to the ground-truth
  centroid of the *mirror* segment (left <-> right) than to its own; ~0 for a network that tells
  left from right, ~0.5 for one that cannot.
* **PCK@τ** (τ = 150 mm): fraction of root-relative joints within τ; **AUC**: mean PCK over
  thresholds 0, 5, ..., 150 mm (31 thresholds, as for MPI-INF-3DHP).
"""
from __future__ import annotations

import torch

__all__ = ["procrustes_align", "procrustes_align_naive", "mpjpe", "pa_mpjpe", "pve", "mrpe", "accel_error", "pck", "auc",
           "pixel_error", "mirror_confusion", "segment_means", "DISTAL_SEGMENTS"]

#: Distal limb segments (SMPL joint index of the segment): knees, ankles, feet, elbows, wrists, hands.
DISTAL_SEGMENTS: tuple[int, ...] = (4, 5, 7, 8, 10, 11, 18, 19, 20, 21, 22, 23)


def _check_pair(pred: torch.Tensor, gt: torch.Tensor) -> None:
    for name, x in (("pred", pred), ("gt", gt)):
        if not isinstance(x, torch.Tensor) or not x.is_floating_point():
            raise TypeError(f"{name} must be a floating-point tensor (metres), got "
                            f"{x.dtype if isinstance(x, torch.Tensor) else type(x).__name__}")
    if pred.shape != gt.shape or pred.dim() != 3 or pred.shape[-1] != 3:
        raise ValueError(f"pred and gt must both have shape [B, J, 3]; got {list(pred.shape)} and {list(gt.shape)}")


def _wide(x: torch.Tensor) -> torch.Tensor:
    """float16 / bfloat16 -> float32 (millimetre errors and SVDs need the range); other dtypes unchanged."""
    return x.float() if x.dtype in (torch.float16, torch.bfloat16) else x


def _root_align(x: torch.Tensor, root: int | torch.Tensor | None) -> torch.Tensor:
    if root is None:
        return x
    if isinstance(root, int):
        return x - x[:, root:root + 1]
    return x - root[:, None, :]


def procrustes_align(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    r"""Similarity Procrustes (Umeyama): the :math:`s, R, t` minimising :math:`\sum_i \|s R p_i + t - g_i\|^2`, applied to ``pred``.

    .. math::
        \Sigma = \tfrac{1}{n}\sum_i (g_i - \bar g)(p_i - \bar p)^\top = U S V^\top, \quad
        R = U D V^\top,\ D = \mathrm{diag}(1, 1, \det(UV^\top)), \quad
        s = \frac{\mathrm{tr}(SD)}{\tfrac{1}{n}\sum_i\|p_i - \bar p\|^2}, \quad t = \bar g - sR\bar p

    Args:
        pred: ``[B, J, 3]`` points to align.
        gt: ``[B, J, 3]`` target points.

    Returns:
        ``[B, J, 3]`` aligned ``pred``.
    """
    _check_pair(pred, gt)
    pred, gt = _wide(pred), _wide(gt)
    mp, mg = pred.mean(1, keepdim=True), gt.mean(1, keepdim=True)
    p, g = pred - mp, gt - mg
    cov = g.transpose(1, 2) @ p / pred.shape[1]  # [B, 3, 3]
    bad = ~torch.isfinite(cov).flatten(1).all(1)  # [B] a non-finite sample: NaN out, the others unaffected
    cov = torch.where(bad[:, None, None], torch.eye(3, dtype=cov.dtype, device=cov.device), cov)
    U, S, Vh = torch.linalg.svd(cov)
    d = torch.ones_like(S)
    d[:, 2] = torch.sign(torch.linalg.det(U @ Vh))
    R = U @ torch.diag_embed(d) @ Vh  # [B, 3, 3]
    var = (p * p).sum((1, 2)) / pred.shape[1]
    s = torch.where(var > 0, (S * d).sum(1) / torch.where(var > 0, var, torch.ones_like(var)), torch.zeros_like(var))
    # [B]; a degenerate pred (all points equal, var = 0) aligns to gt's centroid instead of NaN
    out = s[:, None, None] * (p @ R.transpose(1, 2)) + mg
    return torch.where(bad[:, None, None], torch.full_like(out, float("nan")), out)


def procrustes_align_naive(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Per-sample numpy twin of :func:`procrustes_align` (float64), the readable reference."""
    import numpy as np

    out = []
    for P, G in zip(pred.detach().double().cpu().numpy(), gt.detach().double().cpu().numpy()):
        mp, mg = P.mean(0), G.mean(0)
        U, S, Vt = np.linalg.svd((G - mg).T @ (P - mp))
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
        R = U @ D @ Vt
        s = np.trace(np.diag(S) @ D) / ((P - mp) ** 2).sum()
        out.append(s * (P - mp) @ R.T + mg)
    return torch.as_tensor(np.stack(out), dtype=pred.dtype)


def mpjpe(pred: torch.Tensor, gt: torch.Tensor, root: int | None = 0) -> torch.Tensor:
    """Mean per-joint position error in mm, ``[B]``; ``root`` = joint index to align (None: absolute)."""
    _check_pair(pred, gt)
    pred, gt = _wide(pred), _wide(gt)
    return (_root_align(pred, root) - _root_align(gt, root)).norm(dim=-1).mean(-1) * 1000


def pa_mpjpe(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Procrustes-aligned MPJPE in mm, ``[B]`` (similarity transform with reflection fix)."""
    return (procrustes_align(pred, gt) - gt).norm(dim=-1).mean(-1) * 1000


def pve(pred_verts: torch.Tensor, gt_verts: torch.Tensor, pred_root: torch.Tensor | None = None,
        gt_root: torch.Tensor | None = None) -> torch.Tensor:
    """Per-vertex error in mm, ``[B]``: absolute, or root-aligned when both ``[B, 3]`` roots are given."""
    _check_pair(pred_verts, gt_verts)
    if (pred_root is None) != (gt_root is None):
        raise ValueError("give both pred_root and gt_root, or neither")
    return (_root_align(pred_verts, pred_root) - _root_align(gt_verts, gt_root)).norm(dim=-1).mean(-1) * 1000


def mrpe(pred_root: torch.Tensor, gt_root: torch.Tensor) -> dict[str, torch.Tensor]:
    """Mean root position error in mm: ``{"mrpe": [B], "x": [B], "y": [B], "z": [B]}`` (roots ``[B, 3]``, camera frame)."""
    if pred_root.shape != gt_root.shape or pred_root.dim() != 2 or pred_root.shape[-1] != 3:
        raise ValueError(f"pred_root and gt_root must be [B, 3]; got {list(pred_root.shape)}, {list(gt_root.shape)}")
    d = (pred_root - gt_root) * 1000
    return {"mrpe": d.norm(dim=-1), "x": d[:, 0].abs(), "y": d[:, 1].abs(), "z": d[:, 2].abs()}


def accel_error(pred: torch.Tensor, gt: torch.Tensor, root: int | None = 0) -> torch.Tensor:
    r"""Acceleration error of a joint sequence in mm/frame², ``[T - 2]`` (the video literature's jitter measure).

    .. math::
        e_f = \frac{1}{J}\sum_j \big\| \ddot X_{fj} - \ddot X^{gt}_{fj} \big\|, \qquad
        \ddot X_f = X_{f+1} - 2 X_f + X_{f-1}, \quad f = 1 \dots T - 2,

    on root-aligned joints (``root`` = joint index; None: absolute).

    Args:
        pred, gt: ``[T, J, 3]`` joints (metres), ``T >= 3``.

    Returns:
        ``[T - 2]`` per-frame error (mm/frame²); ``.mean()`` is the sequence's acceleration error.
    """
    _check_pair(pred, gt)
    if pred.dim() != 3 or pred.shape[0] < 3:
        raise ValueError(f"pred and gt must be [T, J, 3] sequences with T >= 3, got {list(pred.shape)}")
    a, b = _root_align(_wide(pred), root), _root_align(_wide(gt), root)
    acc = lambda x: x[2:] - 2 * x[1:-1] + x[:-2]  # noqa: E731  [T - 2, J, 3]
    return (acc(a) - acc(b)).norm(dim=-1).mean(-1) * 1000


def pck(pred: torch.Tensor, gt: torch.Tensor, threshold_mm: float = 150.0, root: int | None = 0) -> torch.Tensor:
    """Fraction of (root-relative) joints within ``threshold_mm``, ``[B]``."""
    _check_pair(pred, gt)
    dist = (_root_align(pred, root) - _root_align(gt, root)).norm(dim=-1) * 1000
    return (dist <= threshold_mm).to(pred.dtype).mean(-1)


def auc(pred: torch.Tensor, gt: torch.Tensor, max_mm: float = 150.0, step_mm: float = 5.0,
        root: int | None = 0) -> torch.Tensor:
    """Area under the PCK curve, thresholds 0, step, ..., max mm (mean PCK), ``[B]``."""
    if not (step_mm > 0 and max_mm > 0):
        raise ValueError(f"step_mm and max_mm must be > 0, got step_mm={step_mm}, max_mm={max_mm}")
    n = int(round(max_mm / step_mm)) + 1
    return torch.stack([pck(pred, gt, i * step_mm, root) for i in range(n)]).mean(0)


def pixel_error(uv: torch.Tensor, uv_gt: torch.Tensor, q: float = 0.5) -> torch.Tensor:
    r"""Per-sample quantile ``q`` of the 2D vertex error :math:`\|\hat u_i - u_i\|` (pixels), ``[B]``.

    Args:
        uv: ``[B, n, 2]`` predicted pixels.
        uv_gt: ``[B, n, 2]`` ground-truth pixels.
        q: quantile in [0, 1] (0.5: the median over the ``n`` vertices).

    Returns:
        ``[B]`` pixels.
    """
    if uv.shape != uv_gt.shape or uv.dim() != 3 or uv.shape[-1] != 2:
        raise ValueError(f"uv and uv_gt must both have shape [B, n, 2]; got {list(uv.shape)} and {list(uv_gt.shape)}")
    if not 0.0 <= q <= 1.0:
        raise ValueError(f"q must be in [0, 1], got {q}")
    return torch.quantile((uv - uv_gt).norm(dim=-1), q, dim=1)


def mirror_confusion(uv: torch.Tensor, uv_gt: torch.Tensor, segments: torch.Tensor,
                     distal: tuple[int, ...] = DISTAL_SEGMENTS) -> torch.Tensor:
    r"""Which distal segments sit nearer their mirror's ground truth than their own, ``[B, S]`` bool.

    With :math:`c_k` the mean predicted pixel of segment :math:`k`'s vertices, :math:`g_k` the
    ground-truth one and :math:`m(k)` the mirror segment (``skeleton.MIRROR_JOINTS``), segment
    :math:`k` is *confused* when :math:`\|c_k - g_{m(k)}\| < \|c_k - g_k\|`.

    Args:
        uv: ``[B, n, 2]`` predicted pixels of ``n`` vertices.
        uv_gt: ``[B, n, 2]`` ground-truth pixels.
        segments: ``[n]`` segment (SMPL joint index) of each vertex; every segment of ``distal``
            and its mirror must have a vertex.
        distal: the segments scored (default :data:`DISTAL_SEGMENTS`).

    Returns:
        ``[B, len(distal)]`` bool; ``.float().mean()`` is the mirror-confusion rate.
    """
    from .skeleton import MIRROR_JOINTS

    if uv.shape != uv_gt.shape or uv.dim() != 3 or uv.shape[-1] != 2:
        raise ValueError(f"uv and uv_gt must both have shape [B, n, 2]; got {list(uv.shape)} and {list(uv_gt.shape)}")
    if segments.shape != (uv.shape[1],):
        raise ValueError(f"segments must have shape [n] = [{uv.shape[1]}], got {list(segments.shape)}")
    c, count = segment_means(uv, segments)  # [B, 24, 2] predicted centroids
    if bool((count[list(distal) + [MIRROR_JOINTS[k] for k in distal]] == 0).any()):
        raise ValueError("segments must give every distal segment and its mirror at least one vertex")
    g = segment_means(uv_gt, segments)[0]  # [B, 24, 2] ground-truth centroids
    own = (c[:, list(distal)] - g[:, list(distal)]).norm(dim=-1)  # [B, S]
    mir = (c[:, list(distal)] - g[:, [MIRROR_JOINTS[k] for k in distal]]).norm(dim=-1)  # [B, S]
    return mir < own


def segment_means(x: torch.Tensor, segments: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Per-segment means of per-vertex values: :math:`\bar x_k = \sum_{i: s_i = k} x_i / |\{i: s_i = k\}|`.

    Args:
        x: ``[B, n, D]`` per-vertex values (e.g. ``uv`` with D = 2, depths with D = 1).
        segments: ``[n]`` segment (joint) index in ``0..23`` of each vertex.

    Returns:
        ``[B, 24, D]`` means (0 for a segment without vertices) and ``[24]`` vertex counts.
    """
    if x.dim() != 3 or segments.shape != (x.shape[1],):
        raise ValueError(f"x must have shape [B, n, D] and segments [n]; got {list(x.shape)} and {list(segments.shape)}")
    onehot = torch.stack([(segments == k) for k in range(24)], 1).to(x.dtype)  # [n, 24]
    count = onehot.sum(0)  # [24]
    return torch.einsum("bni,nk->bki", x, onehot) / count.clamp(min=1)[:, None], count  # [B, 24, D]

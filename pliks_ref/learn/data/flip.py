r"""Horizontal-flip augmentation of a training batch, with the labels mirrored to match.

Flipping a crop of side :math:`S` maps pixel column :math:`u` to :math:`S - 1 - u` (pixel centres on
the integers, :mod:`pliks_ref.camera`'s convention). The flipped image is exactly the image of the
body mirrored through the camera's :math:`x = 0` plane, :math:`X' = M X`, :math:`M = \mathrm{diag}(-1, 1, 1)`,
seen by the mirrored intrinsics:

.. math::
    u' = S - 1 - u = f_x \frac{-X}{Z} - s\,\frac{Y}{Z} + (S - 1 - c_x)
    \;\Rightarrow\; K' = \begin{bmatrix} f_x & -s & S - 1 - c_x \\ 0 & f_y & c_y \\ 0 & 0 & 1 \end{bmatrix}.

For a left/right symmetric body model (the embedded open model is, to round-off: its
``mirror_index`` maps every vertex to its mirror image), the mirrored body is the body model with the
mirrored pose (:func:`pliks_ref.skeleton.mirror_pose`: left and right joints swap, axis-angle
:math:`(\omega_x, -\omega_y, -\omega_z)`, the root included), the same shape, and the translation
:math:`t' = M t`; joints swap sides, :math:`J'_k = M J_{m(k)}`. So every ground truth that
:func:`pliks_ref.learn.pipeline.targets` derives (vertices, uvd, 2D joints, rotations) follows from the
flipped ``pose``, ``transl`` and ``K``: vertex :math:`i` of the flipped image is vertex :math:`i` of
the mirrored body, the network's left arm is the image's left arm, and no label is swapped by hand.

The crop's roll changes sign. The full-image fields (``K_full``, ``bbox_center``, ``bbox_size``,
used only by the evaluation's ``fov`` / ``weak`` intrinsics) have no flipped counterpart without the
full image's width, so :func:`flip_batch` drops them rather than leave them silently wrong.
"""
from __future__ import annotations

import torch

from ...skeleton import MIRROR_JOINTS, mirror_pose

__all__ = ["flip_batch", "FULL_IMAGE_KEYS"]

#: Batch keys that describe the full image (dropped by :func:`flip_batch`).
FULL_IMAGE_KEYS = ("K_full", "bbox_center", "bbox_size")


def flip_batch(batch: dict, p: float = 0.5, generator: torch.Generator | None = None,
               which: torch.Tensor | None = None) -> dict:
    r"""Flip a random subset of a collated batch horizontally and mirror its labels (module docstring).

    Args:
        batch: a collated :class:`~pliks_ref.learn.data.ImageDataset` batch: ``image [B, 3, S, S]``,
            ``pose [B, 24, 3]``, ``transl [B, 3]``, ``K [B, 3, 3]``; ``joints [B, 24, 3]`` and
            ``rotation [B]`` are mirrored when present.
        p: probability that a sample is flipped, in [0, 1].
        generator: torch generator for the draw.
        which: optional ``[B]`` bool choosing the flipped samples (overrides ``p``).

    Returns:
        a new dict (the input is not modified) without the :data:`FULL_IMAGE_KEYS`; other keys as given.
    """
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"p must be in [0, 1], got {p}")
    for k in ("image", "pose", "transl", "K"):
        if k not in batch:
            raise ValueError(f"batch must have key {k!r} (a collated ImageDataset batch)")
    img = batch["image"]
    B, S = img.shape[0], img.shape[-1]
    if img.dim() != 4 or img.shape[-2] != S:
        raise ValueError(f"batch['image'] must be [B, 3, S, S], got {list(img.shape)}")
    if which is None:
        which = torch.rand(B, generator=generator) < p
    which = torch.as_tensor(which, dtype=torch.bool)
    if which.shape != (B,):
        raise ValueError(f"which must be a [B] = [{B}] bool tensor, got {list(which.shape)}")
    out = {k: v for k, v in batch.items() if k not in FULL_IMAGE_KEYS}
    if not bool(which.any()):
        return out
    f = which.to(img.device)

    def sel(a, b):  # per-sample choice between the flipped ``b`` and the original ``a``
        return torch.where(f.reshape((B,) + (1,) * (a.dim() - 1)), b, a)

    M = torch.tensor([-1.0, 1.0, 1.0], dtype=batch["transl"].dtype, device=img.device)
    out["image"] = sel(img, img.flip(-1))
    out["pose"] = sel(batch["pose"], mirror_pose(batch["pose"]))
    out["transl"] = sel(batch["transl"], batch["transl"] * M)
    K = batch["K"]
    Kf = K.clone()
    Kf[:, 0, 1] = -K[:, 0, 1]
    Kf[:, 0, 2] = (S - 1) - K[:, 0, 2]
    out["K"] = sel(K, Kf)
    if "joints" in batch:
        out["joints"] = sel(batch["joints"], batch["joints"][:, list(MIRROR_JOINTS)] * M)
    if "rotation" in batch:
        out["rotation"] = sel(batch["rotation"], -batch["rotation"])
    return out

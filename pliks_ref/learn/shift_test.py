r"""Shift test-time augmentation: average the network's outputs over the crop and four translated copies.

Translating a crop of side :math:`S` by :math:`(\delta_x, \delta_y)` whole pixels moves every image point from
:math:`(u_{px}, v_{px})` to :math:`(u_{px} + \delta_x, v_{px} + \delta_y)`; in the network's normalised coordinates
:math:`u = 2 u_{px} / S - 1` (:func:`pliks_ref.learn.pipeline.to_normalised`) that is

.. math::
    u' = u + 2\delta_x / S, \qquad v' = v + 2\delta_y / S, \qquad d' = d,

so the prediction from the translated crop, mapped back, is :math:`\hat u_j = u'_j - 2\delta_x / S`,
:math:`\hat v_j = v'_j - 2\delta_y / S` with the depths, confidences and betas unchanged; the weak-perspective
camera's :math:`(t_x, t_y)` maps like a point (:func:`pliks_ref.learn.pipeline.weak_perspective_project`), its
scale :math:`s` is unchanged. The test-time estimate is the mean over the offsets
:math:`\{(0, 0), (\pm\delta, 0), (0, \pm\delta)\}` (:func:`cross_offsets`). The border pixels the translation
uncovers repeat the edge (replicate padding), so no offset needs pixels the crop does not have.

A translation-equivariant network would give the same answer five times; ours is not (strided convolutions,
the soft-argmax's finite bins, the zero-padded border), so the average is a small ensemble. Composes with the
flip test (:mod:`.flip_test`): pass ``forward = lambda im: flip_test(net, im, mirror_pos)``. Not in the paper;
a standard keypoint-network test-time augmentation, measured in docs/results/training.md.
"""
from __future__ import annotations

from typing import Callable

import torch
import torch.nn.functional as F

from .flip_test import KEYS  # the outputs both test-time augmentations average

__all__ = ["cross_offsets", "shift_image", "unshift_outputs", "shift_test"]


def cross_offsets(shift: int) -> tuple[tuple[int, int], ...]:
    """The five pixel offsets :math:`(0, 0), (\\pm\\delta, 0), (0, \\pm\\delta)` for ``shift`` = δ ≥ 1."""
    if int(shift) != shift or shift < 1:
        raise ValueError(f"shift must be a whole number of pixels >= 1, got {shift!r}")
    s = int(shift)
    return ((0, 0), (s, 0), (-s, 0), (0, s), (0, -s))


def shift_image(image: torch.Tensor, dx: int, dy: int) -> torch.Tensor:
    r"""Translate a batch of crops by whole pixels: ``out[..., y, x] = image[..., y - dy, x - dx]`` (edge-replicated).

    Args:
        image: ``[B, C, S, S]``.
        dx, dy: offsets in pixels, ``|dx|, |dy| < S``; content moves right / down for positive values.

    Returns:
        ``[B, C, S, S]``.
    """
    if image.dim() != 4 or image.shape[-1] != image.shape[-2]:
        raise ValueError(f"image must be [B, C, S, S], got {list(image.shape)}")
    S = image.shape[-1]
    if int(dx) != dx or int(dy) != dy or max(abs(dx), abs(dy)) >= S:
        raise ValueError(f"dx, dy must be whole pixels with |dx|, |dy| < S = {S}, got ({dx}, {dy})")
    p = max(abs(int(dx)), abs(int(dy)))
    if p == 0:
        return image
    padded = F.pad(image, (p, p, p, p), mode="replicate")  # [B, C, S + 2p, S + 2p]
    return padded[..., p - dy:p - dy + S, p - dx:p - dx + S]  # [B, C, S, S]


def unshift_outputs(out: dict, dx: int, dy: int, size: int) -> dict:
    """The network's outputs on a crop translated by ``(dx, dy)`` px, expressed for the original crop (module docstring).

    Args:
        out: ``uvd [B, n, 3]`` (normalised u, v; depth d), ``w [B, n]``, ``betas [B, b]``, ``cam [B, 3]`` (s, tx, ty).
        dx, dy: the offsets :func:`shift_image` applied.
        size: crop side ``S``.

    Returns:
        dict with the :data:`KEYS` (new tensors; ``w`` and ``betas`` unchanged).
    """
    off = torch.tensor([2.0 * dx / size, 2.0 * dy / size], dtype=out["uvd"].dtype, device=out["uvd"].device)  # [2]
    uvd = torch.cat([out["uvd"][..., :2] - off, out["uvd"][..., 2:]], -1)  # [B, n, 3]
    cam = torch.cat([out["cam"][:, :1], out["cam"][:, 1:] - off.to(out["cam"].dtype)], -1)  # [B, 3]
    return {"uvd": uvd, "w": out["w"], "betas": out["betas"], "cam": cam}


def shift_test(forward: Callable[[torch.Tensor], dict], image: torch.Tensor, shift: int) -> dict:
    """Network outputs averaged over the crop and its four translations by ``shift`` pixels (module docstring).

    Args:
        forward: ``image [B, 3, S, S] -> dict`` with the :data:`KEYS` (a network, or its flip test).
        image: ``[B, 3, S, S]``.
        shift: δ in pixels (:func:`cross_offsets`).

    Returns:
        dict with the :data:`KEYS`: the mean of the five passes.
    """
    if image.dim() != 4 or image.shape[-1] != image.shape[-2]:
        raise ValueError(f"image must be [B, 3, S, S], got {list(image.shape)}")
    size = image.shape[-1]
    acc = None
    offsets = cross_offsets(shift)
    for dx, dy in offsets:
        o = unshift_outputs(forward(shift_image(image, dx, dy)), dx, dy, size)
        acc = o if acc is None else {k: acc[k] + o[k] for k in KEYS}
    return {k: acc[k] / len(offsets) for k in KEYS}

r"""Which mesh vertices a camera sees: a point z-buffer over the crop, for training targets (not in the paper).

Issue 11's analysis (docs/results/training.md, tenth session): a distal limb hidden behind its mirror is confused
with it far more often than others (16 % against 6 %; a quarter of all confusions), placed on the visible one. A loss
that knows which vertices are hidden needs their visibility for every training crop; rendering a z-buffer per crop in
the loop would add about half a training step (~7 ms a crop on one core), so this module approximates it from the
ground-truth vertices alone. Measured (eleventh session, arm H3 against its control E1): the hidden-vertex term
(``loss_weights["hidden"]`` = 3) moved the hidden limbs' confusion 13.0 -> 12.4 % and cost 0.8 mm of PLIKS-known, so
no recipe uses it.

**Point z-buffer.** Project every vertex :math:`X_i` (camera frame) with the crop intrinsics, :math:`p_i = \pi(K X_i)`
(pixels), and bin it into square cells of ``cell`` pixels, :math:`c_i = \lfloor p_i / \mathrm{cell} \rfloor`. The
nearest depth in each cell is :math:`z^{min}_c = \min_{j: c_j = c} Z_j`, and vertex :math:`i` counts as visible when

.. math::  0 \le p_i < S \quad\text{and}\quad Z_i \le z^{min}_{c_i} + \tau.

Measured against the rasteriser's triangle z-buffer (:func:`vertex_visibility_naive`, a vertex visible when at most
2 cm behind the surface at its pixel; 32 validation crops at 128 px, 53 % of the vertices visible), the defaults
(2-pixel cells, :math:`\tau` = 5 cm) agree on 85 % of the vertices (9 % false visible, 6 % false hidden; larger
cells or other tolerances agree less), and per body segment the visible fractions correlate at 0.90, with 96 % of the
segments on the same side of "mostly hidden" (under 20 % visible). The loss needs the hidden limbs, and those
come out right. ``tests/test_visibility.py`` holds it to these figures.
"""
from __future__ import annotations

import numpy as np
import torch

__all__ = ["vertex_visibility", "vertex_visibility_naive"]


def _check(verts, K, size, cell, tol):
    if verts.dim() != 3 or verts.shape[-1] != 3:
        raise ValueError(f"verts must be [B, N, 3] camera-frame points, got {list(verts.shape)}")
    if K.shape != (verts.shape[0], 3, 3):
        raise ValueError(f"K must be [B, 3, 3] = [{verts.shape[0]}, 3, 3], got {list(K.shape)}")
    if not (isinstance(size, int) and size > 0):
        raise ValueError(f"size must be a positive int (the crop side in pixels), got {size!r}")
    if not cell > 0 or not tol >= 0:
        raise ValueError(f"cell must be > 0 and tol >= 0, got cell={cell}, tol={tol}")


def vertex_visibility(verts: torch.Tensor, K: torch.Tensor, size: int, cell: float = 2.0,
                      tol: float = 0.05) -> torch.Tensor:
    r"""Per-vertex visibility by a point z-buffer (module docstring): :math:`Z_i \le z^{min}_{c_i} + \tau`.

    Args:
        verts: ``[B, N, 3]`` camera-frame vertices (metres, z forward).
        K: ``[B, 3, 3]`` crop intrinsics (pixels).
        size: crop side ``S`` in pixels.
        cell: z-buffer cell side in pixels.
        tol: depth tolerance :math:`\tau` in metres.

    Returns:
        ``[B, N]`` bool: inside the crop and at most ``tol`` behind the nearest vertex of its cell. No gradient.
    """
    _check(verts, K, size, cell, tol)
    with torch.no_grad():
        B, N, _ = verts.shape
        p = (K[:, None] @ verts[..., None])[..., 0]  # [B, N, 3]
        z = verts[..., 2]  # [B, N]
        uv = p[..., :2] / p[..., 2:].clamp(min=1e-9)  # [B, N, 2] pixels
        inside = (z > 1e-6) & (uv >= 0).all(-1) & (uv < size).all(-1)  # [B, N]
        g = int(np.ceil(size / cell))  # cells per side
        c = (uv / cell).floor().clamp(0, g - 1).long()  # [B, N, 2]
        flat = (c[..., 1] * g + c[..., 0]) + torch.arange(B, device=verts.device)[:, None] * (g * g)  # [B, N]
        zz = torch.where(inside, z, torch.full_like(z, float("inf")))
        zmin = torch.full((B * g * g,), float("inf"), dtype=z.dtype, device=z.device)
        zmin.scatter_reduce_(0, flat.flatten(), zz.flatten(), reduce="amin")  # [B * g * g]
        return inside & (z <= zmin[flat] + tol)


def vertex_visibility_naive(verts, faces, K, size: int, tol: float = 0.02) -> torch.Tensor:
    r"""Visibility from the rasteriser's triangle z-buffer: a vertex inside the crop is visible when its depth is at
    most ``tol`` behind the visible surface at its pixel (slow: one :func:`render_mesh` per sample).

    Args:
        verts: ``[B, N, 3]`` camera-frame vertices; faces: ``[F, 3]``; K: ``[B, 3, 3]``; size: crop side.
        tol: depth tolerance in metres.

    Returns:
        ``[B, N]`` bool.
    """
    from .data.render import render_mesh

    _check(verts, K, size, 1.0, tol)
    f = np.asarray(faces, dtype=np.int64)
    out = torch.zeros(verts.shape[:2], dtype=torch.bool)
    for b in range(verts.shape[0]):
        V, Kb = verts[b].double().cpu().numpy(), K[b].double().cpu().numpy()
        _, _, depth = render_mesh(V, f, Kb, (size, size), np.full((V.shape[0], 3), 0.5))
        p = V @ Kb.T  # [N, 3]
        uv = p[:, :2] / np.maximum(p[:, 2:], 1e-9)
        inside = (V[:, 2] > 1e-6) & (uv >= 0).all(1) & (uv < size).all(1)
        ix = np.clip(np.rint(uv).astype(np.int64), 0, size - 1)  # the rasteriser samples integer pixel centres
        zb = depth[ix[:, 1], ix[:, 0]]  # [N] the visible surface's depth at the vertex's pixel
        out[b] = torch.from_numpy(inside & (V[:, 2] <= zb + tol))
    return out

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

**Part map** (twelfth session; the target of the part-segmentation term ``loss_weights["parts"]``). The same point
z-buffer on the backbone's stride-4 grid labels each cell with the body segment of its nearest vertex,

.. math::  y_c = 1 + s_{i^*(c)}, \quad i^*(c) = \arg\min_{i: c_i = c} Z_i \qquad (y_c = 0 \text{ where no vertex falls}),

with :math:`s_i` the vertex's segment (argmax of its skinning weights, ``BodyModel.segments``). It tells every cell
which limb the camera sees there, left and right apart: the evidence a network needs to keep a limb off its mirror.
Against the rasteriser (each vertex's segment rendered as its colour; the test's 12 crops), on the cells both call
body the label is the cell's majority segment 88 % of the time and one of the segments it shows 97 % of the time.
Measured (twelfth session, arm DP1 against v7's step 2): the term (weight 1) left every validation number level or a
little worse, the mirror rate 8.3 -> 8.5 % in the loop; the part head's own labels confuse the same limbs, so the
left/right error is in the backbone's features. No recipe uses it.
"""
from __future__ import annotations

import numpy as np
import torch

__all__ = ["vertex_visibility", "vertex_visibility_naive", "part_map", "part_map_naive"]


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
        inside, zz, flat, zmin, _ = _zbuffer(verts, K, size, cell)
        return inside & (zz <= zmin[flat] + tol)


def _zbuffer(verts: torch.Tensor, K: torch.Tensor, size: int, cell: float):
    r"""The point z-buffer of the module docstring, shared by :func:`vertex_visibility` and :func:`part_map`.

    Returns ``inside [B, N]`` (in the crop, in front of the camera), ``zz [B, N]`` (depth, ``inf`` outside),
    ``flat [B, N]`` (each vertex's cell, flattened over the batch), ``zmin [B g g]`` (each cell's nearest depth) and
    ``g`` (cells per side, :math:`\lceil S / \mathrm{cell} \rceil`). Call under ``torch.no_grad``.
    """
    B = verts.shape[0]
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
    return inside, zz, flat, zmin, g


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


def part_map(verts: torch.Tensor, K: torch.Tensor, size: int, segments: torch.Tensor, cell: int = 4) -> torch.Tensor:
    r"""Segment label of the nearest vertex in each ``cell``-pixel cell (module docstring, "Part map").

    Args:
        verts: ``[B, N, 3]`` camera-frame vertices (metres, z forward).
        K: ``[B, 3, 3]`` crop intrinsics (pixels).
        size: crop side ``S`` in pixels (a multiple of ``cell``).
        segments: ``[N]`` long, each vertex's segment in ``[0, 24)``.
        cell: cell side in pixels (4: the backbone's stride-4 feature map).

    Returns:
        ``[B, S/cell, S/cell]`` long: 0 where no vertex inside the crop falls in the cell, else ``1 + segment`` of
        the cell's nearest vertex (rows = v, columns = u). No gradient.
    """
    _check(verts, K, size, cell, 0.0)
    if not isinstance(cell, int) or size % cell:
        raise ValueError(f"cell must be an int dividing size={size}, got {cell!r}")
    if segments.shape != verts.shape[1:2] or segments.dtype != torch.long:
        raise ValueError(f"segments must be a LongTensor [N] = [{verts.shape[1]}], got {segments.dtype} "
                         f"{list(segments.shape)}")
    with torch.no_grad():
        B, N, _ = verts.shape
        inside, zz, flat, zmin, g = _zbuffer(verts, K, size, cell)
        win = inside & (zz == zmin[flat])  # [B, N] the nearest vertex of its cell (ties: the largest index)
        idx = torch.where(win, torch.arange(N, device=verts.device), torch.full_like(flat, -1))  # [B, N]
        best = torch.full((B * g * g,), -1, dtype=torch.long, device=verts.device)
        best.scatter_reduce_(0, flat.flatten(), idx.flatten(), reduce="amax")  # [B * g * g] winner's index or -1
        lab = torch.where(best >= 0, 1 + segments.to(verts.device)[best.clamp(min=0)], torch.zeros_like(best))
        return lab.reshape(B, g, g)  # [B, g, g]


def part_map_naive(verts, K, size: int, segments, cell: int = 4) -> torch.Tensor:
    """:func:`part_map` by a plain loop over vertices (slow; for tests): each cell keeps its nearest vertex."""
    B, N, _ = verts.shape
    g = size // cell
    out = torch.zeros(B, g, g, dtype=torch.long)
    for b in range(B):
        best = {}
        for i in range(N):
            X = verts[b, i].double()
            if X[2] <= 1e-6:
                continue
            q = K[b].double() @ X
            u, v = float(q[0] / q[2]), float(q[1] / q[2])
            if not (0 <= u < size and 0 <= v < size):
                continue
            key = (int(v // cell), int(u // cell))
            if key not in best or float(X[2]) <= best[key][0]:
                best[key] = (float(X[2]), i)
        for (r, col), (_, i) in best.items():
            out[b, r, col] = 1 + int(segments[i])
    return out

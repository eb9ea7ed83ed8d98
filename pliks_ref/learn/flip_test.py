r"""Flip test-time augmentation: average the network's outputs on an image and on its mirror image.

Flipping a crop of side :math:`S` maps pixel column :math:`u_{px}` to :math:`S - 1 - u_{px}`
(:mod:`pliks_ref.learn.data.flip`), so in the network's normalised coordinates
:math:`u = 2 u_{px} / S - 1` (:func:`pliks_ref.learn.pipeline.to_normalised`)

.. math::
    u' = -u - 2/S, \qquad v' = v, \qquad d' = d,

and vertex :math:`i` of the flipped image is the mirror vertex :math:`m(i)` of the body in the original image
(the model's ``mirror_index``; the flipped image shows the mirrored body, whose vertex :math:`i` sits where the
original body's vertex :math:`m(i)` sits, mirrored). The network's prediction for vertex :math:`j` from the
flipped image is therefore its output at position :math:`m(j)`, mapped back:

.. math::
    \hat u^{flip}_j = -u'_{m(j)} - 2/S, \quad \hat v^{flip}_j = v'_{m(j)}, \quad \hat d^{flip}_j = d'_{m(j)},
    \quad \hat w^{flip}_j = w'_{m(j)},

and the test-time estimate is the mean :math:`\tfrac12(\hat x_j + \hat x^{flip}_j)`. The soft-argmax is the
mean of each marginal heatmap, linear in its probabilities, so averaging ``uvd`` equals soft-arg-maxing the
averaged (mirrored) heatmaps. The weak-perspective camera :math:`(s, t_x, t_y)` maps like a point,
:math:`t_x \to -t_x - 2/S`; the betas are mirror-invariant.

The network predicts a vertex subset (:func:`pliks_ref.learn.models.subset.vertex_subset`) that is not
closed under the mirror map: vertices whose mirror is not in the subset keep their unflipped prediction.
Not in the paper; a standard keypoint-network test-time augmentation, measured in docs/results/training.md.
"""
from __future__ import annotations

import torch

__all__ = ["subset_mirror", "unflip_outputs", "flip_test"]

#: The outputs that :func:`flip_test` averages (the heatmap logits are not returned).
KEYS = ("uvd", "w", "betas", "cam")


def subset_mirror(vertex_ids: torch.Tensor, mirror_index: torch.Tensor) -> torch.Tensor:
    """Position, within the predicted subset, of each subset vertex's mirror vertex.

    Args:
        vertex_ids: ``LongTensor [n]`` the network's vertex ids (distinct).
        mirror_index: ``LongTensor [N]`` the body model's mirror map, ``m(m(i)) = i``.

    Returns:
        ``LongTensor [n]``: ``p`` with ``vertex_ids[p[j]] == mirror_index[vertex_ids[j]]``, or ``-1`` where the
        mirror vertex is not predicted.

    Raises:
        ValueError: non-1-D arguments, ``vertex_ids`` outside ``[0, N)``, or a ``mirror_index`` that is not an
        involution of ``[0, N)``.
    """
    vertex_ids = torch.as_tensor(vertex_ids, dtype=torch.long)
    mirror_index = torch.as_tensor(mirror_index, dtype=torch.long)
    if vertex_ids.dim() != 1 or mirror_index.dim() != 1:
        raise ValueError(f"vertex_ids [n] and mirror_index [N] must be 1-D, got {list(vertex_ids.shape)} and "
                         f"{list(mirror_index.shape)}")
    N = mirror_index.numel()
    if N and (int(mirror_index.min()) < 0 or int(mirror_index.max()) >= N
              or not torch.equal(mirror_index[mirror_index], torch.arange(N, device=mirror_index.device))):
        raise ValueError(f"mirror_index must be an involution of [0, {N}) (m(m(i)) = i, every entry in [0, {N}))")
    if int(vertex_ids.max()) >= mirror_index.numel() or int(vertex_ids.min()) < 0:
        raise ValueError(f"vertex_ids must lie in [0, {mirror_index.numel()}) (the mirror map's N)")
    pos = torch.full((mirror_index.numel(),), -1, dtype=torch.long)
    pos[vertex_ids] = torch.arange(vertex_ids.numel())
    return pos[mirror_index[vertex_ids]]  # [n]


def unflip_outputs(out: dict, mirror_pos: torch.Tensor, size: int) -> dict:
    """The network's outputs on a flipped crop, expressed for the original crop (module docstring).

    Args:
        out: ``uvd [B, n, 3]`` (normalised u, v; depth d), ``w [B, n]``, ``betas [B, b]``, ``cam [B, 3]``.
        mirror_pos: ``[n]`` from :func:`subset_mirror`.
        size: crop side ``S``.

    Returns:
        dict with the :data:`KEYS`; ``uvd`` and ``w`` are NaN at vertices whose mirror is not predicted.
    """
    ok = mirror_pos >= 0  # [n]
    p = mirror_pos.clamp(min=0)
    uvd = out["uvd"][:, p].clone()  # [B, n, 3]
    uvd[..., 0] = -uvd[..., 0] - 2.0 / size
    w = out["w"][:, p].clone()  # [B, n]
    uvd[:, ~ok] = float("nan")
    w[:, ~ok] = float("nan")
    cam = out["cam"].clone()
    cam[:, 1] = -cam[:, 1] - 2.0 / size
    return {"uvd": uvd, "w": w, "betas": out["betas"], "cam": cam}


def flip_test(net, image: torch.Tensor, mirror_pos: torch.Tensor) -> dict:
    """Network outputs averaged over the crop and its horizontal flip (module docstring).

    Args:
        net: a :class:`~pliks_ref.learn.models.PliksNet` (or any ``image -> dict`` with the :data:`KEYS`).
        image: ``[B, 3, S, S]``.
        mirror_pos: ``[n]`` from :func:`subset_mirror` for ``net.vertex_ids``.

    Returns:
        dict with the :data:`KEYS`: the mean of both passes (one pass where a vertex's mirror is not predicted).
    """
    if image.dim() != 4 or image.shape[-1] != image.shape[-2]:
        raise ValueError(f"image must be [B, 3, S, S], got {list(image.shape)}")
    size = image.shape[-1]
    out = net(image)
    back = unflip_outputs(net(image.flip(-1)), mirror_pos.to(image.device), size)
    res = {}
    for k in KEYS:
        a, b = out[k], back[k]
        res[k] = torch.where(torch.isnan(b), a, 0.5 * (a + b))
    return res

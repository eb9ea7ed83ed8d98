r"""Training losses of the paper's appendix (Eq. 1): :math:`L = \omega_1 L_\theta + \omega_2 L_\beta + \omega_3 L_{2d} + \omega_4 L_{3d} + \omega_5 L_M`.

* :math:`L_\theta`: L2 between predicted and ground-truth relative rotation matrices,
  :math:`\frac{1}{24}\sum_k \|\hat R_k - R_k\|_F^2` (rotation matrices rather than axis-angle:
  continuous, no :math:`2\pi` wrap);
* :math:`L_\beta`: L2 between shapes, :math:`\frac{1}{n_\beta}\|\beta - \beta^{gt}\|^2`;
* :math:`L_{2d}`: L1 between the predicted joints' projection (weak perspective for ARE,
  the solver's K for PLIKS) and the ground-truth 2D joints, normalised crop units;
* :math:`L_{3d}`: L1 between root-aligned 3D joints (metres);
* :math:`L_M`: L1 between the network's :math:`X^I_{uvd}` and the ground-truth uvd
  (normalised u, v; root-relative d in metres).

Default weights (1, 0.05, 4, 8, 4) as in the paper. Every term is a batch mean (a scalar).

Our addition, off by default (weight ``heatmap`` = 0): :math:`L_H`, a cross-entropy on Eq. 1's
marginal heatmaps (:func:`heatmap_loss`, the 1D-classification loss of SimCC): it gives every bin of
:math:`P^u, P^v` a gradient, where :math:`L_M` through the soft-argmax gives the logits only the
first moment's. The ``tiny``, ``small_base`` and ``small`` recipes set it to 1 (``docs/results/training.md``).
"""
from __future__ import annotations

import torch

__all__ = ["LOSS_WEIGHTS", "body_losses", "mesh_loss", "heatmap_loss", "weighted_sum"]

LOSS_WEIGHTS = {"pose": 1.0, "betas": 0.05, "j2d": 4.0, "j3d": 8.0, "mesh": 4.0, "heatmap": 0.0}


def body_losses(stage, gt: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    r""":math:`L_\theta, L_\beta, L_{2d}, L_{3d}` of a pipeline stage against the ground truth.

    Args:
        stage: a :class:`~pliks_ref.learn.pipeline.StageOutput` (``R_rel [B,24,3,3]``, ``betas [B,nb]``,
            ``joints [B,24,3]``, ``joints2d [B,24,2]``).
        gt: :func:`~pliks_ref.learn.pipeline.targets` output (same keys).

    Returns:
        dict of scalars ``pose``, ``betas``, ``j2d``, ``j3d``.
    """
    j = stage.joints - stage.joints[:, :1]  # [B, 24, 3] root-aligned
    jg = gt["joints"] - gt["joints"][:, :1]
    return {
        "pose": ((stage.R_rel - gt["R_rel"]) ** 2).sum((-1, -2)).mean(),
        "betas": ((stage.betas - gt["betas"]) ** 2).mean(),
        "j2d": (stage.joints2d - gt["joints2d"]).abs().mean(),
        "j3d": (j - jg).abs().mean(),
    }


def mesh_loss(uvd: torch.Tensor, gt_uvd: torch.Tensor) -> torch.Tensor:
    r""":math:`L_M = \mathrm{mean}\,|X^I_{uvd} - uvd^{gt}|` over ``[B, n, 3]``."""
    if uvd.shape != gt_uvd.shape:
        raise ValueError(f"uvd and gt_uvd must have the same shape [B, n, 3], got {list(uvd.shape)} and "
                         f"{list(gt_uvd.shape)}")
    return (uvd - gt_uvd).abs().mean()


def heatmap_loss(logits: torch.Tensor, coord: torch.Tensor, sigma: float = 1.0) -> torch.Tensor:
    r""":math:`L_H`: cross-entropy of marginal heatmap logits against a Gaussian label (SimCC-style).

    With bin centres :math:`c_j = (2j + 1)/h - 1` (:func:`pliks_ref.learn.models.heads.bin_centres`) and the
    target coordinate :math:`u` in normalised crop units, the label is
    :math:`q_j \propto \exp(-(j - j^*)^2 / 2\sigma^2)`, :math:`j^* = (u + 1) h / 2 - 1/2`, and

    .. math::
        L_H = -\frac{1}{|V|} \sum_{i \in V} \sum_j q_{ij} \log \mathrm{softmax}_j(P_i),

    over the vertices :math:`V` whose target lies inside the crop (:math:`|u| \le 1`).

    Args:
        logits: ``[B, n, h]`` heatmap logits (:math:`P^u` or :math:`P^v`).
        coord: ``[B, n]`` target coordinates, normalised.
        sigma: label width in bins (> 0).

    Returns:
        scalar (0 when no target lies inside the crop).
    """
    if logits.dim() != 3 or coord.shape != logits.shape[:2]:
        raise ValueError(f"logits must be [B, n, h] and coord [B, n]; got {list(logits.shape)} and {list(coord.shape)}")
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0, got {sigma}")
    h = logits.shape[-1]
    j = torch.arange(h, dtype=logits.dtype, device=logits.device)  # [h]
    jstar = (coord.to(logits.dtype) + 1) * (h / 2) - 0.5  # [B, n]
    q = torch.softmax(-0.5 * ((j - jstar[..., None]) / sigma) ** 2, dim=-1)  # [B, n, h] normalised Gaussian
    ce = -(q * torch.log_softmax(logits, dim=-1)).sum(-1)  # [B, n]
    inside = (coord.abs() <= 1).to(logits.dtype)  # [B, n]
    return (ce * inside).sum() / inside.sum().clamp(min=1)


def weighted_sum(terms: dict[str, torch.Tensor], weights: dict[str, float] | None = None) -> torch.Tensor:
    r""":math:`\sum_k \omega_k L_k` over the terms present (appendix Eq. 1).

    Args:
        terms: dict of scalar losses with keys among ``pose, betas, j2d, j3d, mesh``.
        weights: dict name -> weight (default :data:`LOSS_WEIGHTS`).

    Returns:
        scalar.
    """
    weights = LOSS_WEIGHTS if weights is None else weights
    unknown = set(terms) - set(weights)
    if unknown or not terms:
        raise ValueError(f"terms must be a non-empty dict with keys among {sorted(weights)}, got {sorted(terms)}")
    return sum(weights[k] * v for k, v in terms.items())

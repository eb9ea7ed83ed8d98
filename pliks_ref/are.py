r"""ARE, the Approximate Rotation Estimator (paper Sec. 3.2, Eqs. 3-4): per-segment weighted Kabsch.

For each of the 24 segments :math:`s_k` (vertices whose largest blend weight is joint ``k``),
find the world rotation taking the shaped rest-pose segment
:math:`x^k = \bar x_m^k + (\tilde\beta \mathbf B)^k` onto the predicted segment :math:`X^k`:

.. math::
    \tilde R_k = \arg\min_{R \in SO(3)} \sum_{i \in s_k} a_i
        \big\| R (x_i - \bar x^k) - (X_i - \bar X^k) \big\|^2, \qquad
    a_i = w_i\, (\max_j \mathcal W_{ij})^{p}

solved by the SVD of the weighted covariance (Eq. 3). Relative rotations follow from Eq. 4,
:math:`\hat R_k = \tilde R_{p(k)}^{-1} \tilde R_k`.

Choices the paper leaves open (keyword options of :func:`estimate_rotations`):

* ``weighted_centroid``: centre each segment at its *weighted* mean (the true minimiser of the
  weighted objective above) or at its plain mean (the official code). Default True.
* ``blend_power`` :math:`p`: the max blend weight enters once (``1``, the paper's text) or
  squared (``2``, the official code). Default 2.

Measured (open body model, float64, 64 bodies, relative pose ~ N(0, 0.3 rad) per axis, betas
~ N(0, 1), exact posed vertices without pose blend shapes, true betas given; mean / median
geodesic error over the 24 world rotations):

==================  =================  =================
blend_power         weighted centroid  plain centroid
==================  =================  =================
1                   2.76° / 1.21°      2.77° / 1.21°
2 (default)         2.53° / 1.00°      2.54° / 0.99°
4                   2.22° / 0.75°      2.25° / 0.77°
8                   1.92° / 0.51°      2.02° / 0.55°
==================  =================  =================

The centring choice barely matters (weighted has the lower mean everywhere); a larger power
helps because it discounts the vertices near joints, which LBS blends and so are not rigid with
the segment. The trend holds with 10 mm vertex noise (p = 1 / 2 / 4 / 8: 3.41° / 3.25° /
3.07° / 3.00°). With unknown shape (``betas=None``, p = 2) the error is 3.35°. Larger p than
the official 2 is a free improvement to try; it is left as an option, not the default, so the
default blend weighting stays the one the paper's network was trained with
(``tests/test_are.py::test_are_choices_measurement`` checks the ordering of the two choices).

Derived in ``notebooks/02_are_kabsch.ipynb`` (Kabsch, the weighting choices, ARE's accuracy).
"""
from __future__ import annotations

from typing import Sequence

import torch

from .lbs import blend_shapes, kinematic_levels

__all__ = [
    "kabsch",
    "kabsch_naive",
    "estimate_rotations",
    "world_to_relative",
    "relative_to_world",
]

def kabsch(X: torch.Tensor, Y: torch.Tensor, w: torch.Tensor | None = None, weighted_centroid: bool = True,
           return_valid: bool = False):
    r"""Weighted Kabsch: the rotation :math:`R` best taking points ``X`` onto points ``Y``.

    .. math::
        R = \arg\min_{R \in SO(3)} \sum_i w_i \| R (x_i - \bar x) - (y_i - \bar y) \|^2, \quad
        C = \sum_i w_i (y_i - \bar y)(x_i - \bar x)^\top = U \Sigma V^\top, \quad
        R = U\, \mathrm{diag}(1, 1, \det(U V^\top))\, V^\top

    with :math:`\bar x = \sum w_i x_i / \sum w_i` (``weighted_centroid=True``) or the plain mean.
    The determinant fix returns a proper rotation even when the best orthogonal map is a
    reflection. (Paper Eq. 3 forms the same :math:`C` — observed points first — and writes the rotation
    as :math:`VU^\top`: that is the inverse of this :math:`R`, the rotation taking the observation back
    to the template; it is :math:`R` only for :math:`C^\top`.)

    Differentiable (SVD). Sets whose total weight is zero get the identity, with zero (not NaN)
    gradients; pass ``return_valid=True`` to know which.

    Args:
        X: ``[..., N, 3]`` source points.
        Y: ``[..., N, 3]`` target points.
        w: optional ``[..., N]`` non-negative weights (default ones).
        weighted_centroid: centre with the weighted (True) or the plain (False) mean.
        return_valid: also return the ``[...]`` bool mask of sets with positive total weight.

    Returns:
        ``[..., 3, 3]`` rotations (and the mask if asked).
    """
    if X.shape != Y.shape or X.dim() < 2 or X.shape[-1] != 3:
        raise ValueError(f"X and Y must both have shape [..., N, 3], got {list(X.shape)} and {list(Y.shape)}")
    if w is None:
        w = torch.ones(X.shape[:-1], dtype=X.dtype, device=X.device)
    if w.shape != X.shape[:-1]:
        raise ValueError(f"w must have shape {list(X.shape[:-1])} ([..., N]), got {list(w.shape)}")
    wsum = w.sum(-1)  # [...]
    valid = wsum > 0
    if weighted_centroid:
        cw = w / torch.where(valid, wsum, torch.ones_like(wsum))[..., None]  # [..., N]
    else:
        cw = torch.full_like(w, 1.0 / X.shape[-2])
    xm = (cw[..., None] * X).sum(-2, keepdim=True)  # [..., 1, 3]
    ym = (cw[..., None] * Y).sum(-2, keepdim=True)
    # C[..., a, b] = sum_i w_i (y_i - ym)_a (x_i - xm)_b
    C = torch.einsum("...n,...na,...nb->...ab", w, Y - ym, X - xm)  # [..., 3, 3]
    R = _rotation_from_covariance(C, valid)
    return (R, valid) if return_valid else R


def kabsch_naive(X: torch.Tensor, Y: torch.Tensor, w: torch.Tensor | None = None,
                 weighted_centroid: bool = True) -> torch.Tensor:
    """Loop twin of :func:`kabsch`: one set at a time, explicit sums and one SVD per set (identity for an all-zero ``w``)."""
    batch = X.shape[:-2]
    Xf, Yf = X.reshape(-1, *X.shape[-2:]), Y.reshape(-1, *Y.shape[-2:])
    wf = torch.ones(Xf.shape[:-1], dtype=X.dtype) if w is None else w.reshape(-1, X.shape[-2])
    out = []
    for x, y, ww in zip(Xf, Yf, wf):
        n = x.shape[0]
        if ww.sum() == 0:  # no weighted point: kabsch's documented fallback
            out.append(torch.eye(3, dtype=X.dtype))
            continue
        if weighted_centroid:
            xm = sum(ww[i] * x[i] for i in range(n)) / ww.sum()
            ym = sum(ww[i] * y[i] for i in range(n)) / ww.sum()
        else:
            xm, ym = x.mean(0), y.mean(0)
        C = torch.zeros(3, 3, dtype=X.dtype)
        for i in range(n):
            C = C + ww[i] * torch.outer(y[i] - ym, x[i] - xm)
        U, S, Vh = torch.linalg.svd(C)
        D = torch.eye(3, dtype=X.dtype)
        D[2, 2] = torch.sign(torch.det(U @ Vh))
        out.append(U @ D @ Vh)
    return torch.stack(out).reshape(*batch, 3, 3)


def world_to_relative(R_world: torch.Tensor, parents: Sequence[int]) -> torch.Tensor:
    r"""World rotations to relative (parent-frame) rotations, paper Eq. 4.

    .. math::
        \hat R_k = \tilde R_{p(k)}^{\top}\, \tilde R_k, \qquad \hat R_{root} = \tilde R_{root}

    Args:
        R_world: ``[..., J, 3, 3]`` world rotations.
        parents: length-``J`` parents, root ``-1``.

    Returns:
        ``[..., J, 3, 3]`` relative rotations.
    """
    if R_world.shape[-3:] != (len(parents), 3, 3):
        raise ValueError(f"R_world must have shape [..., {len(parents)}, 3, 3], got {list(R_world.shape)}")
    par = torch.as_tensor([max(p, 0) for p in parents], device=R_world.device)
    Rp = R_world[..., par, :, :]  # [..., J, 3, 3]
    is_root = torch.as_tensor([p < 0 for p in parents], device=R_world.device)[:, None, None]
    eye = torch.eye(3, dtype=R_world.dtype, device=R_world.device)
    Rp = torch.where(is_root, eye, Rp)
    return Rp.transpose(-1, -2) @ R_world


def relative_to_world(R_rel: torch.Tensor, parents: Sequence[int]) -> torch.Tensor:
    r"""Relative rotations to world rotations along the kinematic tree (inverse of Eq. 4).

    .. math::
        \tilde R_k = \tilde R_{p(k)}\, \hat R_k, \qquad \tilde R_{root} = \hat R_{root}

    Args:
        R_rel: ``[..., J, 3, 3]`` relative rotations.
        parents: length-``J`` parents, root ``-1``.

    Returns:
        ``[..., J, 3, 3]`` world rotations.
    """
    if R_rel.shape[-3:] != (len(parents), 3, 3):
        raise ValueError(f"R_rel must have shape [..., {len(parents)}, 3, 3], got {list(R_rel.shape)}")
    out = [None] * len(parents)
    for level in kinematic_levels(parents):
        for k in level:
            out[k] = R_rel[..., k, :, :] if parents[k] < 0 else out[parents[k]] @ R_rel[..., k, :, :]
    return torch.stack(out, dim=-3)


def _segment_weights(model, vertex_ids: torch.Tensor | None, w: torch.Tensor | None, B: int, n: int,
                     blend_power: float, dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-vertex Kabsch weights a_i = w_i * max_j W_ij^p and segment ids, for the used vertices."""
    W = model.weights if vertex_ids is None else model.weights[vertex_ids]  # [n, 24]
    seg = model.segments if vertex_ids is None else model.segments[vertex_ids]  # [n]
    a = W.max(-1).values.to(dtype) ** blend_power  # [n]
    a = a.expand(B, n)
    if w is not None:
        a = a * w
    return a, seg


def estimate_rotations(model, verts: torch.Tensor, betas: torch.Tensor | None = None, w: torch.Tensor | None = None,
                       vertex_ids: torch.Tensor | None = None, weighted_centroid: bool = True,
                       blend_power: float = 2.0, return_valid: bool = False):
    r"""ARE: world rotation of every segment from predicted 3D vertices (paper Eq. 3).

    .. math::
        \tilde R_k = \mathrm{Kabsch}\big(x^k \to X^k;\ w^k (\mathcal W^k)^p\big), \quad
        x = \bar x_m + \tilde\beta \mathbf B

    A segment whose weights are all zero (fully occluded, or no vertex of it in
    ``vertex_ids``) takes its parent's world rotation (recursively; the root falls back to the
    identity), so no NaN appears in values or gradients.

    Args:
        model: a :class:`~pliks_ref.body_model.BodyModel` (uses ``v_template``, ``shapedirs``,
            ``weights``, ``segments``, ``parents``).
        verts: ``[B, n, 3]`` predicted vertices (camera or any frame; translation is irrelevant),
            ``n = N`` or ``len(vertex_ids)``.
        betas: ``[B, num_betas]`` shape estimate :math:`\tilde\beta` (default zeros).
        w: ``[B, n]`` non-negative per-vertex confidences (default ones).
        vertex_ids: optional ``[n]`` long indices of the model vertices given in ``verts``.
        weighted_centroid: see the module docstring (default True).
        blend_power: exponent :math:`p` of the max blend weight (default 2).
        return_valid: also return the ``[B, 24]`` bool mask of segments that had weight.

    Returns:
        ``R_world [B, 24, 3, 3]`` (and the mask if asked).
    """
    if not isinstance(verts, torch.Tensor) or verts.dim() != 3 or verts.shape[-1] != 3:
        raise ValueError(f"verts must have shape [B, n, 3], got {getattr(verts, 'shape', type(verts))}")
    if verts.dtype not in (torch.float32, torch.float64):
        raise TypeError(f"verts must be float32 or float64 (the SVD needs it), got {verts.dtype}")
    for name, x in (("betas", betas), ("w", w)):
        if x is not None and not isinstance(x, torch.Tensor):
            raise TypeError(f"{name} must be a torch.Tensor (or None), got {type(x).__name__}")
    B, n = verts.shape[:2]
    dtype, device = verts.dtype, verts.device
    if vertex_ids is not None:
        vertex_ids = torch.as_tensor(vertex_ids, device=device)
        if vertex_ids.dim() != 1 or vertex_ids.dtype not in (torch.int32, torch.int64):
            raise ValueError(f"vertex_ids must be a 1-D integer tensor, got {vertex_ids.dtype} {list(vertex_ids.shape)}")
        if vertex_ids.numel() and (vertex_ids.min() < 0 or vertex_ids.max() >= model.num_verts):
            raise ValueError(f"vertex_ids must be in [0, {model.num_verts})")
    n_exp = model.num_verts if vertex_ids is None else vertex_ids.numel()
    if n != n_exp:
        raise ValueError(f"verts must have shape [B, {n_exp}, 3] (the model's vertices or vertex_ids), got {list(verts.shape)}")
    if not torch.isfinite(verts).all():
        raise ValueError("verts contains NaN or inf")
    if betas is not None and (betas.shape != (B, model.num_betas)):
        raise ValueError(f"betas must have shape [{B}, {model.num_betas}], got {list(betas.shape)}")
    if betas is not None and not torch.isfinite(betas).all():
        raise ValueError("betas contains NaN or inf")
    if w is not None:
        if w.shape != (B, n):
            raise ValueError(f"w must have shape [{B}, {n}], got {list(w.shape)}")
        if not torch.isfinite(w).all() or (w < 0).any():
            raise ValueError("w must be finite and >= 0")
    tmpl = model.v_template.to(dtype)
    sd = model.shapedirs.to(dtype)
    if vertex_ids is not None:
        tmpl, sd = tmpl[vertex_ids], sd[vertex_ids]
    x = tmpl.expand(B, n, 3) if betas is None else tmpl + blend_shapes(betas.to(dtype), sd)  # [B, n, 3]
    a, seg = _segment_weights(model, vertex_ids, w, B, n, blend_power, dtype)
    onehot = (seg[:, None] == torch.arange(24, device=device)).to(dtype)  # [n, 24]
    R, valid = _segment_kabsch(x, verts, a, onehot, weighted_centroid)
    # fall back to the parent's world rotation for empty segments (root: identity)
    out = [None] * 24
    eye = torch.eye(3, dtype=dtype, device=device).expand(B, 3, 3)
    for level in kinematic_levels(model.parents):
        for k in level:
            fallback = eye if model.parents[k] < 0 else out[model.parents[k]]
            out[k] = torch.where(valid[:, k, None, None], R[:, k], fallback)
    R_world = torch.stack(out, dim=1)  # [B, 24, 3, 3]
    return (R_world, valid) if return_valid else R_world


#: Floor of the polar backward's denominators :math:`\sigma_i + \sigma_j`: ``EPS_REL * sigma_1 + EPS_ABS``.
POLAR_EPS_REL, POLAR_EPS_ABS = 1e-4, 1e-6


class _PolarRotation(torch.autograd.Function):
    r"""The proper rotation of a covariance, :math:`R = U\,\mathrm{diag}(1, 1, d)\,V^\top`, with a safe backward.

    Write :math:`V' = V\,\mathrm{diag}(1, 1, d)` and :math:`\sigma = (s_1, s_2, d\,s_3)`, so that
    :math:`C = U \mathrm{diag}(\sigma) V'^\top` and :math:`R = U V'^\top` is the orthogonal factor of the
    polar decomposition :math:`C = R P`. Differentiating :math:`C = RP` with :math:`dR = R\Omega`
    (:math:`\Omega` skew) gives, for a loss with :math:`G = \partial L / \partial R`,

    .. math::
        \frac{\partial L}{\partial C} = U \Big[\frac{H_{ij} - H_{ji}}{\sigma_i + \sigma_j}\Big] V'^\top,
        \qquad H = U^\top G V' .

    Only sums of singular values appear: repeated singular values (collinear or planar-symmetric
    points), which make the generic SVD backward's :math:`1 / (s_i^2 - s_j^2)` infinite, are harmless.
    Where :math:`\sigma_i + \sigma_j \to 0` (the rotation itself is undefined: coincident points, or a
    reflection with :math:`s_2 = s_3`) the denominator is floored at
    ``POLAR_EPS_REL * s_1 + POLAR_EPS_ABS`` (sign kept): a documented clamp that leaves every
    well-posed set's gradient exact (``tests/test_are.py`` gradchecks it).
    """

    @staticmethod
    def forward(ctx, C):
        U, S, Vh = torch.linalg.svd(C)
        d = torch.det(U @ Vh)  # [...]
        D = torch.cat([torch.ones_like(d)[..., None].expand(d.shape + (2,)), d[..., None]], -1)  # [..., 3]
        Vp = Vh.transpose(-1, -2) * D[..., None, :]  # V' = V diag(D), [..., 3, 3]
        ctx.save_for_backward(U, S * D, Vp)
        return U @ Vp.transpose(-1, -2)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, G):
        U, sig, Vp = ctx.saved_tensors
        H = U.transpose(-1, -2) @ G @ Vp  # [..., 3, 3]
        den = sig[..., :, None] + sig[..., None, :]  # [..., 3, 3] sigma_i + sigma_j
        floor = POLAR_EPS_REL * sig[..., :1, None].abs() + POLAR_EPS_ABS  # [..., 1, 1]
        den = torch.where(den >= 0, torch.maximum(den, floor), torch.minimum(den, -floor))
        Z = (H - H.transpose(-1, -2)) / den  # [..., 3, 3] skew
        return U @ Z @ Vp.transpose(-1, -2)


def _rotation_from_covariance(C: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """``[..., 3, 3]`` covariance -> proper rotation U diag(1, 1, det) V^T; identity where not ``valid``.

    Differentiated by :class:`_PolarRotation` (finite for degenerate point sets)."""
    # empty sets: a safe matrix with distinct singular values (its rotation is the identity)
    safe = torch.diag(torch.tensor([3.0, 2.0, 1.0], dtype=C.dtype, device=C.device))
    C = torch.where(valid[..., None, None], C, safe)
    return _PolarRotation.apply(C)


def _segment_kabsch(x: torch.Tensor, X: torch.Tensor, a: torch.Tensor, onehot: torch.Tensor,
                    weighted_centroid: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """All 24 segment Kabsch problems at once: ``x, X [B, n, 3]``, ``a [B, n]``, ``onehot [n, 24]``.

    Each vertex belongs to exactly one segment, so centring every vertex by its own segment's
    mean keeps memory at ``[B, n, 3]`` (no ``[B, 24, n, 3]`` copies).
    """
    m = a if weighted_centroid else torch.ones_like(a)  # [B, n] centring weights
    msum = torch.einsum("bn,nk->bk", m, onehot)  # [B, 24]
    msum = torch.where(msum > 0, msum, torch.ones_like(msum))
    xm = torch.einsum("bn,nk,bnc->bkc", m, onehot, x) / msum[..., None]  # [B, 24, 3] segment means
    Xm = torch.einsum("bn,nk,bnc->bkc", m, onehot, X) / msum[..., None]
    seg = onehot.argmax(-1)  # [n]
    xc, Xc = x - xm[:, seg], X - Xm[:, seg]  # [B, n, 3] centred by own segment
    # C[b, k, a, c] = sum_i onehot[i, k] a[b, i] Xc[b, i, a] xc[b, i, c]
    C = torch.einsum("nk,bn,bna,bnc->bkac", onehot, a, Xc, xc)  # [B, 24, 3, 3]
    valid = torch.einsum("bn,nk->bk", a, onehot) > 0  # [B, 24]
    return _rotation_from_covariance(C, valid), valid

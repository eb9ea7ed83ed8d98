r"""Mesh regressor (paper Eq. 1 + GCN) and parameter regressor heads.

Mesh regressor, with ``F [B, C, h, h]`` (``h = S/4``, rows = v, columns = u) and ``n`` vertices:

.. math::
    P^u = f_u(\mathrm{avg}_v F), \quad P^v = f_v(\mathrm{avg}_u F), \quad
    P^d = f_d(\psi_d(\mathrm{avg}_{u,v} F)), \quad
    w = \sigma(\mathrm{avg}_d f_w(\psi_d(\mathrm{avg}_{u,v} F))),

``f_*``: Conv1d ``C -> n`` over the length-``h`` axis, ``psi_d``: Linear ``C -> h C`` reshaped
``[B, C, h]``. (The paper reuses ``f_d`` for ``w``; we give ``w`` its own ``f_w`` so the weights
are not tied to the depth features.) Then three Kipf GCN layers
:math:`G = \mathrm{relu}(\tilde A X W)` with 64, 32, 3 channels (no ReLU on the last) on
:math:`X = [P^u, P^v, P^d] \in \mathbb{R}^{B \times n \times 3h}` (our addition: a LayerNorm over
the ``3h`` features of each vertex before the first GCN layer, which keeps the GCN input scale
independent of ``C`` and the backbone).

Soft-argmax skip (our choice, default on, after I2L-MeshNet): with bin centres
:math:`c_j = (2j + 1)/h - 1` (bin ``j`` of the stride-4 map covers crop pixels ``[4j, 4j+4)``),

.. math::
    u_{sa} = \sum_j \mathrm{softmax}_j(P^u)\, c_j, \quad v_{sa} \text{ likewise}, \qquad
    X_{uvd} = (u_{sa} + G_u,\; v_{sa} + G_v,\; G_d).

Two optional parts of the head (off by default; ``small`` uses both):

* ``depth_range`` :math:`D` (metres; 0 = off): the same soft-argmax skip for the depth,
  :math:`d_{sa} = D \sum_j \mathrm{softmax}_j(P^d)\, c_j` (bins spanning :math:`[-D, D]`), so
  :math:`X_d = d_{sa} + G_d` and a heatmap loss can supervise :math:`P^d` directly, as :math:`P^u, P^v`
  (without it, Eq. 1's depth sees only the globally pooled features and the trained networks' vertex depths were
  no better than :math:`d = 0`; ``docs/results/training.md``).
* ``layout``: :math:`\psi_d` also sees the spatial layout, the features average-pooled to a
  ``4 x 4`` grid and flattened, through a two-layer MLP whose output is added to
  :math:`\psi_d(\mathrm{avg}_{u,v} F)`. Its last layer starts at zero, so a network trained without it loads
  (:func:`pliks_ref.learn.train.load_init`) and starts from the same output.

Output convention: ``u, v`` normalised crop coordinates in ``[-1, 1]`` (pixel ``= (u + 1) / 2 * S``,
the pixel convention of :func:`pliks_ref.camera.project`), ``d`` = vertex depth minus root-joint
depth in metres, ``w`` in ``(0, 1)``.

Parameter regressor: ``GAP -> FC(C, 256) -> ReLU -> FC(256, 256) -> ReLU -> FC(256, nb + 3)``;
``betas`` (the kid coefficient, last, through a sigmoid: it lives in ``[0, 1]``), and the weak
perspective camera ``cam = (s, t_x, t_y)``, ``s = s_0 \exp(\hat s)``: for root-relative
camera-frame points ``X`` (metres), :math:`u = s X_x + t_x,\; v = s X_y + t_y` (normalised crop
coordinates). ``s_0 = 0.9``: a 1.7 m body spans ``1.53`` of the ``[-1, 1]`` crop (~ 85 %).
"""
from __future__ import annotations

import torch
import torch.nn.functional as Fn
from torch import nn

__all__ = ["GraphConv", "MeshHead", "ParamRegressor", "soft_argmax_1d", "bin_centres"]


def bin_centres(h: int, dtype: torch.dtype = torch.float32, device=None) -> torch.Tensor:
    """Normalised coordinates of the ``h`` feature bins: ``c_j = (2j + 1) / h - 1``; returns ``[h]``."""
    return (2 * torch.arange(h, dtype=dtype, device=device) + 1) / h - 1


def soft_argmax_1d(logits: torch.Tensor) -> torch.Tensor:
    r"""Soft-argmax over the last axis mapped to ``[-1, 1]``: :math:`\sum_j \mathrm{softmax}_j(x)\, c_j`.

    Args:
        logits: ``[..., h]``.

    Returns:
        ``[...]`` expected bin coordinate in ``(-1, 1)``.
    """
    p = torch.softmax(logits, dim=-1)
    return p @ bin_centres(logits.shape[-1], logits.dtype, logits.device)


class GraphConv(nn.Module):
    r"""Kipf graph convolution :math:`\tilde A X W + b` (activation applied by the caller)."""

    def __init__(self, c_in: int, c_out: int):
        """Args: c_in, c_out: feature channels."""
        super().__init__()
        self.lin = nn.Linear(c_in, c_out)
        nn.init.xavier_uniform_(self.lin.weight)
        nn.init.zeros_(self.lin.bias)

    def forward(self, x: torch.Tensor, A: torch.Tensor) -> torch.Tensor:
        """Args: x: ``[B, n, c_in]``; A: sparse (or dense) ``[n, n]``. Returns: ``[B, n, c_out]``."""
        y = self.lin(x)  # [B, n, c_out]  (W first: fewer channels for the sparse product)
        B, n, c = y.shape
        y = y.transpose(0, 1).reshape(n, B * c)  # [n, B*c]
        y = torch.sparse.mm(A, y) if A.is_sparse else A @ y  # [n, B*c]
        return y.reshape(n, B, c).transpose(0, 1)  # [B, n, c]


class MeshHead(nn.Module):
    """Per-vertex ``uvd`` and weights ``w`` from a stride-4 feature map (Eq. 1 + 3-layer GCN)."""

    def __init__(self, in_channels: int, num_verts: int, h: int, kernel: int = 3,
                 gcn_channels: tuple[int, int] = (64, 32), soft_argmax: bool = True,
                 layout: int = 0, depth_range: float = 0.0):
        """Args:
            in_channels: ``C`` of the feature map.
            num_verts: ``n`` output vertices.
            h: side of the feature map (``S / 4``).
            kernel: Conv1d kernel size of ``f_u, f_v, f_d, f_w`` (1 or 3).
            gcn_channels: hidden channels of the first two GCN layers (paper: 64, 32).
            soft_argmax: add the soft-argmax skip to ``u, v`` (see the module doc).
            layout: hidden width of the layout MLP added to ``psi_d`` (0: off; module doc).
            depth_range: ``D`` in metres of the depth soft-argmax skip (0: off; module doc).
        """
        super().__init__()
        if kernel not in (1, 3):
            raise ValueError(f"kernel must be 1 or 3, got {kernel}")
        if not isinstance(h, int) or h < 2:
            raise ValueError(f"h (feature map side) must be an int >= 2, got {h}")
        if not isinstance(layout, int) or layout < 0:
            raise ValueError(f"layout must be an int >= 0 (0 = off), got {layout!r}")
        if not (isinstance(depth_range, (int, float)) and depth_range >= 0):
            raise ValueError(f"depth_range must be a number >= 0 (metres; 0 = off), got {depth_range!r}")
        self.depth_range = float(depth_range)
        C, n = in_channels, num_verts
        self.h, self.C, self.n, self.soft_argmax = h, C, n, bool(soft_argmax)
        pad = kernel // 2
        self.f_u = nn.Conv1d(C, n, kernel, padding=pad)
        self.f_v = nn.Conv1d(C, n, kernel, padding=pad)
        self.psi_d = nn.Linear(C, h * C)
        self.f_d = nn.Conv1d(C, n, kernel, padding=pad)
        self.f_w = nn.Conv1d(C, n, kernel, padding=pad)
        self.norm = nn.LayerNorm(3 * h)
        c1, c2 = gcn_channels
        self.gcn = nn.ModuleList([GraphConv(3 * h, c1), GraphConv(c1, c2), GraphConv(c2, 3)])
        nn.init.zeros_(self.f_w.bias)
        with torch.no_grad():  # start near the soft-argmax / zero depth: small last layer
            self.gcn[2].lin.weight.mul_(0.1)
        self.layout = layout
        if layout:
            self.layout_mlp = nn.Sequential(nn.Linear(16 * C, layout), nn.ReLU(inplace=True), nn.Linear(layout, h * C))
            nn.init.zeros_(self.layout_mlp[2].weight)
            nn.init.zeros_(self.layout_mlp[2].bias)

    def forward(self, F: torch.Tensor, A: torch.Tensor, return_logits: bool = False):
        """Predict per-vertex correspondences.

        Args:
            F: ``[B, C, h, h]`` features (dim 2 = v rows, dim 3 = u columns).
            A: ``[n, n]`` normalised (sparse) adjacency.
            return_logits: also return the marginal heatmap logits ``P^u, P^v, P^d`` (for a heatmap loss,
                :func:`pliks_ref.learn.losses.heatmap_loss`).

        Returns:
            ``uvd [B, n, 3]`` (u, v in normalised crop coords, d root-relative metres), ``w [B, n]``;
            with ``return_logits`` also ``P^u``, ``P^v`` and ``P^d``, each ``[B, n, h]``.
        """
        if F.dim() != 4 or F.shape[1] != self.C or F.shape[2] != self.h or F.shape[3] != self.h:
            raise ValueError(f"F must have shape [B, {self.C}, {self.h}, {self.h}], got {list(F.shape)}")
        B = F.shape[0]
        Pu = self.f_u(F.mean(dim=2))  # avg over rows v -> [B, C, h(u)] -> [B, n, h]
        Pv = self.f_v(F.mean(dim=3))  # avg over columns u -> [B, n, h(v)]
        g = self.psi_d(F.mean(dim=(2, 3)))  # [B, h*C]
        if self.layout:
            g = g + self.layout_mlp(Fn.adaptive_avg_pool2d(F, 4).flatten(1))  # [B, 16 C] -> [B, h*C]
        g = g.reshape(B, self.C, self.h)  # [B, C, h(d)]
        Pd = self.f_d(g)  # [B, n, h]
        if self.f_w.kernel_size[0] == 1:  # mean over d commutes with a 1x1 conv: same value, h x cheaper
            w = torch.sigmoid(self.f_w(g.mean(dim=2, keepdim=True))[..., 0])  # [B, n]
        else:
            w = torch.sigmoid(self.f_w(g).mean(dim=2))  # [B, n]
        x = self.norm(torch.cat([Pu, Pv, Pd], dim=2))  # [B, n, 3h]
        for i, layer in enumerate(self.gcn):
            x = layer(x, A)
            if i < len(self.gcn) - 1:
                x = torch.relu(x)
        if self.soft_argmax:
            uv = torch.stack([soft_argmax_1d(Pu), soft_argmax_1d(Pv)], dim=2)  # [B, n, 2]
            x = torch.cat([uv + x[..., :2], x[..., 2:]], dim=2)  # [B, n, 3]
        if self.depth_range:
            x = torch.cat([x[..., :2], x[..., 2:] + self.depth_range * soft_argmax_1d(Pd)[..., None]], dim=2)
        if return_logits:
            return x, w, Pu, Pv, Pd
        return x, w


class ParamRegressor(nn.Module):
    """Approximate shape ``betas`` and weak-perspective camera ``cam = (s, tx, ty)`` from pooled features."""

    def __init__(self, in_channels: int, num_betas: int = 11, kid: bool = True, s0: float = 0.9,
                 hidden: int = 256):
        """Args:
            in_channels: ``C`` of the feature map.
            num_betas: shape coefficients (11 = 10 PCA + kid).
            kid: the last coefficient is the kid blend weight (sigmoid, in ``[0, 1]``).
            s0: camera scale at zero output (see the module doc).
            hidden: FC width (256).
        """
        super().__init__()
        if not isinstance(num_betas, int) or num_betas < 1:
            raise ValueError(f"num_betas must be a positive int, got {num_betas}")
        if not s0 > 0:
            raise ValueError(f"s0 must be > 0, got {s0}")
        self.num_betas, self.kid, self.s0 = num_betas, bool(kid), float(s0)
        self.mlp = nn.Sequential(nn.Linear(in_channels, hidden), nn.ReLU(inplace=True),
                                 nn.Linear(hidden, hidden), nn.ReLU(inplace=True),
                                 nn.Linear(hidden, num_betas + 3))
        nn.init.zeros_(self.mlp[-1].bias)
        with torch.no_grad():
            self.mlp[-1].weight.mul_(0.01)  # start at the mean shape and s = s0
            # kid coefficient starts at sigmoid(0) = 0.5, the mean of synth's uniform [0, 1] draw

    def forward(self, F: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Args: F: ``[B, C, h, w]``. Returns: ``betas [B, num_betas]``, ``cam [B, 3]`` = (s, tx, ty)."""
        y = self.mlp(F.mean(dim=(2, 3)))  # [B, nb + 3]
        betas = y[:, :self.num_betas]
        if self.kid:
            betas = torch.cat([betas[:, :-1], torch.sigmoid(betas[:, -1:])], dim=1)
        cam = torch.cat([self.s0 * torch.exp(y[:, self.num_betas:self.num_betas + 1]),
                         y[:, self.num_betas + 1:]], dim=1)  # [B, 3]
        return betas, cam

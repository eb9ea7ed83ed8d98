r"""Global context for a convolutional backbone: self-attention over every cell of its coarsest feature map.

A 3x3 convolution stack sees a window; whether a hand is the *left* hand in a side view depends on where the body
faces, which the head and torso show, often outside that window (issue 11's left/right confusion: the backbone's own
features at a confused limb's pixels call it the mirror limb, twelfth session in docs/results/training.md). One
pre-norm multi-head self-attention layer (Vaswani et al. 2017, as in ViT) lets every cell read every other:

.. math::
    T = \mathrm{LN}(X) + P(g), \qquad [Q, K, V] = T W_{qkv}, \qquad
    A_h = \mathrm{softmax}\!\Big(\frac{Q_h K_h^\top}{\sqrt{d}}\Big) V_h, \qquad
    Y = X + [A_1, \dots, A_H] W_o

with ``X [B, HW, C]`` the map's cells as tokens, ``g [HW, 2]`` their normalised centres in ``[-1, 1]`` and ``P`` a
linear position code ``2 -> C`` (so it works at any map size), ``d = C / H``. ``W_o`` starts at zero, so the block is
the identity at initialisation: a network trained without it loads into one with it and starts from the same output
(:func:`pliks_ref.learn.train.load_init`). Not part of the PLIKS paper.
"""
from __future__ import annotations

import torch
import torch.nn.functional as Fn
from torch import nn

__all__ = ["GlobalContext", "cell_grid"]


def cell_grid(h: int, w: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """Normalised cell centres ``[h * w, 2]`` (x, y in ``(-1, 1)``, row-major: index ``i * w + j``)."""
    ys = (torch.arange(h, device=device, dtype=dtype) + 0.5) / h * 2 - 1
    xs = (torch.arange(w, device=device, dtype=dtype) + 0.5) / w * 2 - 1
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")  # [h, w] each
    return torch.stack([gx, gy], dim=-1).reshape(h * w, 2)  # [h*w, 2]


class GlobalContext(nn.Module):
    """Zero-initialised residual multi-head self-attention over the cells of a ``[B, C, H, W]`` map (module docstring).

    Attributes:
        heads: ``H``; ``C`` must be divisible by it.
    """

    def __init__(self, channels: int, heads: int = 4):
        """Args: channels: ``C``; heads: ``H`` (``C % H == 0``)."""
        super().__init__()
        if not (isinstance(channels, int) and channels >= 1 and isinstance(heads, int) and heads >= 1
                and channels % heads == 0):
            raise ValueError(f"GlobalContext: channels ({channels!r}) must be a positive int divisible by heads "
                             f"({heads!r})")
        self.heads = heads
        self.norm = nn.LayerNorm(channels)
        self.pos = nn.Linear(2, channels)
        self.qkv = nn.Linear(channels, 3 * channels)
        self.proj = nn.Linear(channels, channels)
        nn.init.zeros_(self.proj.weight)
        nn.init.zeros_(self.proj.bias)

    def _tokens(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``x [B, C, H, W]`` -> tokens ``X [B, HW, C]`` and per-head ``Q, K, V [B, heads, HW, C / heads]``."""
        if x.dim() != 4 or x.shape[1] != self.norm.normalized_shape[0]:
            raise ValueError(f"GlobalContext: x must have shape [B, {self.norm.normalized_shape[0]}, H, W], "
                             f"got {list(x.shape)}")
        B, C, H, W = x.shape
        X = x.flatten(2).transpose(1, 2)  # [B, HW, C]
        g = cell_grid(H, W, device=x.device, dtype=X.dtype)  # [HW, 2]
        T = self.norm(X) + self.pos(g)  # [B, HW, C]
        q, k, v = self.qkv(T).reshape(B, H * W, 3, self.heads, C // self.heads).permute(2, 0, 3, 1, 4)
        return X, q, k, v  # q, k, v: [B, heads, HW, d]

    def _out(self, X: torch.Tensor, a: torch.Tensor, shape) -> torch.Tensor:
        """Residual ``X + A W_o`` back to ``[B, C, H, W]`` from the heads' outputs ``a [B, heads, HW, d]``."""
        B, C, H, W = shape
        Y = X + self.proj(a.transpose(1, 2).reshape(B, H * W, C))  # [B, HW, C]
        return Y.transpose(1, 2).reshape(B, C, H, W)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Args: x: ``[B, C, H, W]``. Returns: ``[B, C, H, W]``, ``x`` plus its attention read-out.

        Runs in float32 (float64 stays float64) even under a bf16 autocast: the layer is ~0.1 % of the backbone's
        FLOPs, and CPU bf16 matrix products of these shapes measured 10x slower than float32 (batch 32, 96 channels,
        8x8 cells: 160 ms against 16 ms forward + backward, 1 thread).
        """
        with torch.autocast(x.device.type, enabled=False):
            xf = x.float() if x.dtype in (torch.bfloat16, torch.float16) else x
            X, q, k, v = self._tokens(xf)
            y = self._out(X, Fn.scaled_dot_product_attention(q, k, v), xf.shape)
        return y.to(x.dtype)

    def forward_naive(self, x: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` with the softmax written out, at the input's dtype (slow, for the tests)."""
        X, q, k, v = self._tokens(x)
        d = q.shape[-1]
        att = torch.softmax(q @ k.transpose(-1, -2) / d ** 0.5, dim=-1)  # [B, heads, HW, HW]
        return self._out(X, att @ v, x.shape)

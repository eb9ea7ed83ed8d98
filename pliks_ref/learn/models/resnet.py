r"""A reduced ResNet encoder (BasicBlocks, no torchvision) producing one stride-4 feature map.

Layout: stem (3x3 stride-2 conv, 3x3 stride-2 conv; stride 4), then four stages of
``depths[i]`` BasicBlocks with widths ``widths[i]`` at strides 4, 8, 16, 32 (the ResNet-18
layout is ``depths=(2, 2, 2, 2)``). The PLIKS heads need a stride-4 map like HRNet's, so the
four stage outputs are *fused* (our choice, FPN-style without the top-down chain):

.. math::
    F = \sum_{i=1}^{4} \mathrm{up}_{2^{i-1}}\big(\mathrm{BN}(W_i^{1\times1} * F_i)\big),
    \qquad F \in \mathbb{R}^{B \times C \times S/4 \times S/4},

with ``up`` bilinear upsampling to stride 4 and a final ReLU; ``C = fuse_width``.
"""
from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as Fn
from torch import nn

__all__ = ["BasicBlock", "ResNetEncoder", "conv_bn", "init_weights"]


def conv_bn(c_in: int, c_out: int, k: int = 3, stride: int = 1, relu: bool = True) -> nn.Sequential:
    """Conv2d (no bias) + BatchNorm2d (+ ReLU).

    Args:
        c_in, c_out: channels.
        k: kernel size (padding ``k // 2``).
        stride: conv stride.
        relu: append a ReLU.

    Returns:
        ``nn.Sequential`` mapping ``[B, c_in, H, W] -> [B, c_out, H/stride, W/stride]``.
    """
    layers: list[nn.Module] = [nn.Conv2d(c_in, c_out, k, stride, k // 2, bias=False), nn.BatchNorm2d(c_out)]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class BasicBlock(nn.Module):
    r"""ResNet BasicBlock: :math:`y = \mathrm{relu}(\mathrm{BN}(W_2 * \mathrm{relu}(\mathrm{BN}(W_1 * x))) + s(x))`.

    ``s`` is the identity, or a 1x1 strided conv + BN when the shape changes.
    """

    def __init__(self, c_in: int, c_out: int, stride: int = 1):
        """Args: c_in, c_out: channels; stride: stride of the first 3x3 conv."""
        super().__init__()
        self.conv1 = conv_bn(c_in, c_out, 3, stride)
        self.conv2 = conv_bn(c_out, c_out, 3, 1, relu=False)
        self.short = (conv_bn(c_in, c_out, 1, stride, relu=False)
                      if stride != 1 or c_in != c_out else nn.Identity())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, c_in, H, W] -> [B, c_out, H/stride, W/stride]``."""
        return torch.relu(self.conv2(self.conv1(x)) + self.short(x))


def init_weights(module: nn.Module) -> None:
    """Kaiming-normal (fan_out, ReLU) conv weights, BN weight 1 / bias 0, zero-init each block's last BN.

    Args:
        module: any module; modified in place.
    """
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.Conv1d)):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, (nn.BatchNorm2d, nn.BatchNorm1d)):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
    for m in module.modules():
        if isinstance(m, BasicBlock):
            nn.init.zeros_(m.conv2[1].weight)  # residual branch starts at zero: block = identity (+ shortcut)


def _check_sizes(name: str, v: Sequence[int], n: int | None = None) -> tuple[int, ...]:
    """Validate a tuple of positive ints (optionally of length n)."""
    v = tuple(v)
    if (n is not None and len(v) != n) or not v or not all(isinstance(x, int) and x > 0 for x in v):
        raise ValueError(f"{name} must be {n if n else 'a'} positive int(s), got {v}")
    return v


class ResNetEncoder(nn.Module):
    r"""Reduced ResNet (BasicBlocks) with a multi-scale fusion to a stride-4 map.

    ``forward(image [B, 3, S, S]) -> F [B, fuse_width, S/4, S/4]``; ``S`` must be divisible by 32.

    Attributes:
        out_channels: ``C`` of the output map (``fuse_width``).
        stride: 4.
    """

    def __init__(self, widths: Sequence[int] = (32, 64, 128, 256), depths: Sequence[int] = (2, 2, 2, 2),
                 stem_width: int | None = None, fuse_width: int | None = None):
        """Args:
            widths: channels of the 4 stages (strides 4, 8, 16, 32).
            depths: BasicBlocks per stage (ResNet-18: ``(2, 2, 2, 2)``).
            stem_width: channels of the stem (default ``widths[0]``).
            fuse_width: channels of the fused stride-4 output (default ``widths[1]``).
        """
        super().__init__()
        widths = _check_sizes("widths", widths, 4)
        depths = _check_sizes("depths", depths, 4)
        stem_width = widths[0] if stem_width is None else stem_width
        fuse_width = widths[1] if fuse_width is None else fuse_width
        _check_sizes("stem_width", (stem_width,))
        _check_sizes("fuse_width", (fuse_width,))
        self.widths, self.depths = widths, depths
        self.stem = nn.Sequential(conv_bn(3, stem_width, 3, 2), conv_bn(stem_width, stem_width, 3, 2))
        stages, c = [], stem_width
        for i, (w, d) in enumerate(zip(widths, depths)):
            blocks = [BasicBlock(c, w, stride=1 if i == 0 else 2)] + [BasicBlock(w, w) for _ in range(d - 1)]
            stages.append(nn.Sequential(*blocks))
            c = w
        self.stages = nn.ModuleList(stages)
        self.lateral = nn.ModuleList(conv_bn(w, fuse_width, 1, relu=False) for w in widths)
        self.out_channels = fuse_width
        self.stride = 4
        self.min_divisor = 32
        init_weights(self)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """Encode an image.

        Args:
            image: ``[B, 3, S, S]`` normalised image, ``S % 32 == 0``.

        Returns:
            ``[B, out_channels, S/4, S/4]`` fused feature map.
        """
        x = self.stem(image)  # [B, stem, S/4, S/4]
        h = x.shape[-2:]
        out = None
        for stage, lat in zip(self.stages, self.lateral):
            x = stage(x)
            y = lat(x)
            if y.shape[-2:] != h:
                y = Fn.interpolate(y, size=h, mode="bilinear", align_corners=False)  # [B, C, S/4, S/4]
            out = y if out is None else out + y
        return torch.relu(out)

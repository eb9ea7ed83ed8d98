r"""A reduced HRNet encoder (HRNet-W32's design at small width, 2-3 stages, BasicBlocks).

Layout (``width = w``, ``num_branches = 3``):

* stem: two 3x3 stride-2 convs (stride 4), ``stem_width`` channels; stage 1: ``stage1_blocks``
  BasicBlocks to ``w`` channels (HRNet uses Bottlenecks here; BasicBlocks are cheaper).
* stage k (k = 2..num_branches): a transition adds a branch at half the resolution (3x3 stride-2
  conv from the lowest branch), then ``modules[k]`` HR modules: ``blocks`` BasicBlocks on every
  branch followed by multi-resolution fusion

  .. math::
      y_i = \mathrm{relu}\Big(\sum_j f_{ij}(x_j)\Big), \quad
      f_{ij} = \begin{cases} \mathrm{id} & j = i \\
      \mathrm{up}_{2^{j-i}} \circ \mathrm{BN} \circ W^{1\times1} & j > i \text{ (nearest, as HRNet)} \\
      (\text{3x3 stride-2 conv + BN})^{i-j} & j < i \end{cases}

* head (HRNet "V2"): every branch bilinearly upsampled to stride 4 and concatenated:
  ``C = w (1 + 2 + 4) = 7 w`` for 3 branches (HRNet-W32 with 4 branches: 480).

``forward(image [B, 3, S, S]) -> F [B, C, S/4, S/4]``, ``S`` divisible by ``4 * 2**(num_branches-1)``.
"""
from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as Fn
from torch import nn

from .resnet import BasicBlock, conv_bn, init_weights

__all__ = ["HRModule", "HRNetEncoder"]


class HRModule(nn.Module):
    """One HRNet module: per-branch BasicBlocks, then all-to-all multi-resolution fusion."""

    def __init__(self, widths: Sequence[int], blocks: int = 1):
        """Args: widths: channels per branch (branch i at stride ``4 * 2**i``); blocks: BasicBlocks per branch."""
        super().__init__()
        self.branches = nn.ModuleList(nn.Sequential(*[BasicBlock(w, w) for _ in range(blocks)]) for w in widths)
        nb = len(widths)
        fuse = []
        for i in range(nb):
            row = []
            for j in range(nb):
                if j == i:
                    row.append(nn.Identity())
                elif j > i:
                    row.append(conv_bn(widths[j], widths[i], 1, relu=False))  # then upsampled in forward
                else:
                    steps = [conv_bn(widths[j], widths[j], 3, 2) for _ in range(i - j - 1)]
                    steps.append(conv_bn(widths[j], widths[i], 3, 2, relu=False))
                    row.append(nn.Sequential(*steps))
            fuse.append(nn.ModuleList(row))
        self.fuse = nn.ModuleList(fuse)

    def forward(self, xs: list[torch.Tensor]) -> list[torch.Tensor]:
        """Args: xs: list of ``[B, widths[i], H/2^i, W/2^i]``. Returns: the fused list, same shapes."""
        xs = [b(x) for b, x in zip(self.branches, xs)]
        out = []
        for i, row in enumerate(self.fuse):
            acc = xs[i]
            for j, f in enumerate(row):
                if j == i:
                    continue
                y = f(xs[j])
                if j > i:
                    y = Fn.interpolate(y, size=xs[i].shape[-2:], mode="nearest")  # as HRNet's fuse layers
                acc = acc + y
            out.append(torch.relu(acc))
        return out


class HRNetEncoder(nn.Module):
    """Reduced HRNet with the concatenated stride-4 ("V2") representation.

    Attributes:
        out_channels: ``C = sum(branch widths)``.
        widths: branch widths ``(w, 2w, 4w, ...)``.
        stride: 4.
        min_divisor: the input size must be divisible by this (``4 * 2**(num_branches - 1)``).
    """

    def __init__(self, width: int = 16, num_branches: int = 3, modules: Sequence[int] = (1, 1),
                 blocks: int = 2, stage1_blocks: int = 1, stem_width: int = 32, head_upsample: str = "bilinear"):
        """Args:
            width: channels of the stride-4 branch (HRNet-W32: 32); branch i has ``width * 2**i``.
            num_branches: 2 or 3 (stages = num_branches).
            modules: HR modules in stages 2..num_branches (length ``num_branches - 1``).
            blocks: BasicBlocks per branch inside each HR module (HRNet: 4).
            stage1_blocks: BasicBlocks of stage 1.
            stem_width: channels of the stride-4 stem.
            head_upsample: ``"bilinear"`` (HRNet V2) or ``"nearest"`` (cheaper backward) for the final concat.
        """
        super().__init__()
        if num_branches not in (2, 3, 4):
            raise ValueError(f"num_branches must be 2, 3 or 4, got {num_branches}")
        modules = tuple(modules)
        if len(modules) != num_branches - 1 or not all(isinstance(m, int) and m >= 1 for m in modules):
            raise ValueError(f"modules must be {num_branches - 1} int(s) >= 1 (one per stage 2..{num_branches}), "
                             f"got {modules}")
        for name, v in (("width", width), ("blocks", blocks), ("stage1_blocks", stage1_blocks),
                        ("stem_width", stem_width)):
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v}")
        if head_upsample not in ("bilinear", "nearest"):
            raise ValueError(f"head_upsample must be 'bilinear' or 'nearest', got {head_upsample!r}")
        self.head_upsample = head_upsample
        self.widths = tuple(width * 2 ** i for i in range(num_branches))
        self.stem = nn.Sequential(conv_bn(3, stem_width, 3, 2), conv_bn(stem_width, stem_width, 3, 2))
        self.stage1 = nn.Sequential(BasicBlock(stem_width, width),
                                    *[BasicBlock(width, width) for _ in range(stage1_blocks - 1)])
        self.transitions = nn.ModuleList()
        self.stages = nn.ModuleList()
        for k in range(1, num_branches):
            self.transitions.append(conv_bn(self.widths[k - 1], self.widths[k], 3, 2))
            self.stages.append(nn.Sequential(*[HRModule(self.widths[:k + 1], blocks) for _ in range(modules[k - 1])]))
        self.out_channels = sum(self.widths)
        self.stride = 4
        self.min_divisor = 4 * 2 ** (num_branches - 1)
        init_weights(self)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """Encode an image.

        Args:
            image: ``[B, 3, S, S]`` normalised image, ``S % min_divisor == 0``.

        Returns:
            ``[B, out_channels, S/4, S/4]``: all branches upsampled to stride 4, concatenated.
        """
        xs = [self.stage1(self.stem(image))]  # [[B, w, S/4, S/4]]
        for trans, stage in zip(self.transitions, self.stages):
            xs = xs + [trans(xs[-1])]
            for m in stage:
                xs = m(xs)
        h = xs[0].shape[-2:]
        ups = [xs[0]] + [Fn.interpolate(x, size=h, mode=self.head_upsample,
                                        **({} if self.head_upsample == "nearest" else {"align_corners": False}))
                         for x in xs[1:]]
        return torch.cat(ups, dim=1)  # [B, sum(widths), S/4, S/4]

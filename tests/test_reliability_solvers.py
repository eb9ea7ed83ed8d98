"""Solver edge cases of multi-view and temporal PLIKS: autograd on every input, float32, input checks, messages."""
import math

import numpy as np
import pytest
import torch

from pliks_ref import multiview as mv
from pliks_ref import pliks
from pliks_ref import temporal as tp
from pliks_ref.experiments.multiview import ring_rig
from pliks_ref.rotations import random_rotations
from pliks_ref.synth import make_scenes

f64 = torch.float64


def _mv_scene(model, B, C, seed=0):
    s = make_scenes(model, B, seed=seed)
    g = torch.Generator().manual_seed(seed + 3)
    K, R, t = ring_rig(s.joints[:, 0], C, torch.rand(B, generator=g, dtype=f64) * 3 + 3,
                       torch.rand(B, generator=g, dtype=f64) * 6.3)
    uv, _ = mv.project_views(s.verts, K, R, t)
    uv = uv + 0.5 * torch.randn(uv.shape, generator=g, dtype=f64)  # inexact: the prior's gradient is not zero
    R0 = random_rotations((B, 24), math.radians(8.0), generator=g) @ s.R_world
    return s, K, R, t, uv, R0


# ---------------------------------------------------------------- multi-view, default (fused) path: gradients
@pytest.mark.parametrize("arg", ["beta_prior", "w_beta", "w_pose"])
def test_multiview_default_path_keeps_option_gradients(toy64, arg):
    s, K, R, t, uv, R0 = _mv_scene(toy64, 1, 2, seed=1)
    ids = torch.arange(0, toy64.num_verts, 6)
    base = dict(beta_prior=s.betas * 0.5, w_beta=torch.tensor([0.3], dtype=f64), w_pose=torch.tensor([0.2], dtype=f64))
    x = base[arg].clone().requires_grad_(True)

    def f(v):
        out = mv.solve(toy64, uv[:, :, ids], K, R, t, R0, vertex_ids=ids, iters=1, **dict(base, **{arg: v}))
        return out.betas[:, :3], out.transl

    assert f(x)[0].requires_grad
    assert torch.autograd.gradcheck(f, (x,), eps=1e-6, atol=1e-6, rtol=1e-4)

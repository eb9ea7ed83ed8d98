import os

os.environ.setdefault("PLIKS_COMPILE", "foreground")  # the fused kernels compile on first use (fast.warmup)

import numpy as np
import pytest
import torch

from pliks_ref import BodyModel, DEFAULT_MODEL_PATH
from pliks_ref.toy_model import toy_model_arrays


@pytest.fixture(scope="session")
def toy_arrays():
    """Toy SMPL-format arrays, rounded to float32 (as SMPL/smplx store them), weights renormalised in float64."""
    d = {k: (v.astype(np.float32).astype(np.float64) if v.dtype.kind == "f" else v)
         for k, v in toy_model_arrays().items()}
    d["weights"] = d["weights"] / d["weights"].sum(1, keepdims=True)
    return d


@pytest.fixture(scope="session")
def toy64(toy_arrays):
    return BodyModel(toy_arrays, dtype=torch.float64)


@pytest.fixture(scope="session")
def open_model64():
    if not DEFAULT_MODEL_PATH.exists():
        pytest.skip("embedded open model not built")
    return BodyModel.load(dtype=torch.float64)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A fresh dataset cache (``PLIKS_CACHE``) for one test module; the old value is restored after it."""
    root = tmp_path_factory.mktemp("cache")
    old = os.environ.get("PLIKS_CACHE")
    os.environ["PLIKS_CACHE"] = str(root)
    yield root
    if old is None:
        os.environ.pop("PLIKS_CACHE")
    else:
        os.environ["PLIKS_CACHE"] = old


@pytest.fixture
def tiny_step():
    """``(model, net, batch)`` for one training step's losses: the body model with the kid blend, the ``tiny`` config's
    network (eval mode, seed 0) and a batch of 2 random 64 px images with sampled poses 5 m from a 100 px-focal
    camera (``batch["K"]`` its ``[2, 3, 3]`` intrinsics)."""
    from dataclasses import asdict

    from pliks_ref.learn import train as train_mod
    from pliks_ref.learn.train import CONFIGS
    from pliks_ref.poses import sample_poses

    torch.manual_seed(0)
    model = BodyModel.load(num_betas=11, kid=True)
    net = train_mod.build(asdict(CONFIGS["tiny"]), model).eval()
    B = 2
    K = torch.tensor([[100.0, 0, 32], [0, 100, 32], [0, 0, 1]]).expand(B, 3, 3).clone()
    batch = dict(image=torch.rand(B, 3, 64, 64), pose=sample_poses(B, seed=1), betas=torch.zeros(B, 11),
                 transl=torch.tensor([[0.0, 0.0, 5.0]] * B), K=K)
    return model, net, batch

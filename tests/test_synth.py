import math

import pytest
import torch

from pliks_ref.camera import project
from pliks_ref.synth import PRESETS, face_camera, make_scenes


@pytest.mark.parametrize("preset", list(PRESETS))
def test_scenes_are_consistent(toy64, preset):
    s = make_scenes(toy64, 6, seed=1, preset=preset)
    W, H = s.image_size
    assert (W, H) == PRESETS[preset]["image_size"] and len(s) == 6
    torch.testing.assert_close(project(s.verts, s.K), s.uv_full)
    torch.testing.assert_close(project(s.verts, s.K_crop), s.uv)
    assert (s.uv_full[..., 0] >= 0).all() and (s.uv_full[..., 0] <= W).all()
    assert (s.uv_full[..., 1] >= 0).all() and (s.uv_full[..., 1] <= H).all()
    assert (s.uv >= 0).all() and (s.uv <= s.crop_size).all()  # body inside its (1.2x) box
    lo, hi = PRESETS[preset]["depth"]
    root = s.joints[:, 0, 2]
    assert ((root >= lo - 1e-9) & (root <= hi + 1e-9)).all()
    fov = 2 * torch.atan(W / 2 / s.K[:, 0, 0])
    a, b = PRESETS[preset]["fov_deg"]
    assert ((fov >= math.radians(a) - 1e-9) & (fov <= math.radians(b) + 1e-9)).all()
    # ground truth rotations/translations reproduce the mesh through the model
    out = toy64(s.betas, s.pose, s.transl, pose_blendshapes=False)
    torch.testing.assert_close(out.verts, s.verts)
    torch.testing.assert_close(out.T[..., :3, :3], s.R_world)


def test_seeded_and_upright_facing_camera(toy64):
    a, b = make_scenes(toy64, 4, seed=7), make_scenes(toy64, 4, seed=7)
    assert torch.equal(a.verts, b.verts) and not torch.equal(a.verts, make_scenes(toy64, 4, seed=8).verts)
    s = make_scenes(toy64, 8, seed=2, poses="named", beta_std=0.0)
    head, pelvis = s.joints[:, 15], s.joints[:, 0]
    assert (head[:, 1] < pelvis[:, 1]).all(), "image y points down: the head must be above (smaller y)"
    p = torch.zeros(1, 24, 3, dtype=torch.float64)
    R = face_camera(p)
    assert torch.allclose(R[0, 0].abs(), torch.tensor([math.pi, 0, 0], dtype=torch.float64))


def test_bad_arguments(toy64):
    with pytest.raises(ValueError, match="preset"):
        make_scenes(toy64, 2, preset="fisheye")
    with pytest.raises(ValueError, match=r"\[2, 24, 3\]"):
        make_scenes(toy64, 2, poses=torch.zeros(3, 24, 3))
    with pytest.raises(RuntimeError, match="could not place"):
        make_scenes(toy64, 2, preset="narrow", depth=(0.3, 0.4))


def test_caller_model_dtype_untouched(toy_arrays):
    from pliks_ref import BodyModel
    m = BodyModel(toy_arrays)
    s = make_scenes(m, 2)
    assert m.dtype == torch.float32 and s.uv.dtype == torch.float32

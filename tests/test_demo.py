import math

import pytest
import torch

from pliks_ref import demo
from pliks_ref.demo import network as demo_network


def test_demo_writes_figures_and_pliks_converges(tmp_path):
    paths, table = demo.run(out_dir=str(tmp_path), network=False, figures_dir=tmp_path / "figures")
    assert [p.name for p in paths] == ["demo_body_model.png", "demo_pliks.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)
    assert all((tmp_path / "figures" / p.name).read_bytes() == p.read_bytes() for p in paths)  # make demo's copies
    are, p1, p2, p3 = (table[k] for k in ("ARE (7 m, GT betas)", "PLIKS, 1 pass", "PLIKS, 2 passes", "PLIKS, 3 passes"))
    assert 5 < are["mpjpe"] < 100 and math.isnan(are["mrpe"])
    assert p1["mpjpe"] < are["mpjpe"] / 3
    assert p2["mpjpe"] < 0.5 and p3["mpjpe"] < 0.01 and p3["mrpe"] < 0.01
    trimesh = pytest.importorskip("trimesh")  # the demo's GLB of scene 0's fit opens, upright, with the whole mesh
    mesh = trimesh.load(tmp_path / "demo_pliks.glb", force="mesh", process=False)
    assert len(mesh.vertices) == 6890 and len(mesh.faces) == 13776
    from pliks_ref import BodyModel
    from pliks_ref.synth import make_scenes
    s = make_scenes(BodyModel.load(dtype=torch.float64), 4, seed=0, preset="agora")
    v = s.verts[0].numpy() * [1, -1, -1]  # the camera frame turned to y up, as the GLB is written
    assert abs(mesh.bounds - [v.min(0), v.max(0)]).max() < 1e-3  # metres: the fitted body is the scene's


def test_sample_images_ground_truth():
    """The shipped sample images carry a ground truth the body model reproduces."""
    import torch

    from pliks_ref import BodyModel

    b = demo_network.load_samples()
    assert b["image"].shape == (6, 3, 128, 128) and 0 <= b["image"].min() and b["image"].max() <= 1
    m = BodyModel.load(num_betas=11, kid=True)
    out = m(betas=b["betas"], pose=b["pose"], transl=b["transl"], pose_blendshapes=False)
    torch.testing.assert_close(out.joints, b["joints"], atol=1e-4, rtol=0)


@pytest.mark.skipif(not demo_network.CHECKPOINT_PATH.exists(), reason="no shipped checkpoint")
def test_image_to_mesh_demo(tmp_path):
    path, errors = demo_network.run(out_dir=tmp_path)
    assert path.name == "demo_image_to_mesh.png" and path.stat().st_size > 20_000
    for mode in ("are", "known"):
        assert all(math.isfinite(v) and v > 0 for v in errors[mode].values())
    # the perspective solve places the body (ARE's weak-perspective root is metres off), and with the shipped
    # inference choice (joint-consistency rows) it improves on ARE root-relative too (6 images: 118 vs 136 mm)
    assert errors["known"]["root_mm"] < 0.5 * errors["are"]["root_mm"]
    assert errors["known"]["mpjpe"] < 0.95 * errors["are"]["mpjpe"]

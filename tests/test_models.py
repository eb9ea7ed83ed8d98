"""Tests for pliks_ref.learn.models: backbones, vertex subset graph, heads, PliksNet."""

import pytest
import torch

from pliks_ref import BodyModel
from pliks_ref.learn.models import (NETWORKS, HRNetEncoder, PliksNet, ResNetEncoder, bf16_native, build_network,
                                    checkpoint_mb, gcn_adjacency, num_components, num_parameters, soft_argmax_1d,
                                    subset_adjacency, vertex_subset)
from pliks_ref.learn.models.heads import MeshHead, ParamRegressor

torch.set_num_threads(1)

TINY = {"hrnet": dict(width=8, stem_width=8, modules=(1, 1), blocks=1),
        "resnet": dict(widths=(8, 16, 32, 64), depths=(1, 1, 1, 1), fuse_width=16)}


@pytest.fixture(scope="module")
def body():
    return BodyModel.load(num_betas=11, kid=True)


@pytest.fixture(scope="module")
def graph(body):
    ids = vertex_subset(body, 10)
    return ids, subset_adjacency(body, ids)


def make_net(graph, backbone, S, **kw):
    torch.manual_seed(0)
    ids, A = graph
    return PliksNet(backbone, image_size=S, vertex_ids=ids, adjacency=A, **TINY[backbone], **kw)


# ----------------------------------------------------------------------------- subset / graph
def test_subset_size_and_determinism(body):
    ids = vertex_subset(body, 40)
    counts = torch.bincount(body.segments, minlength=24)
    assert ids.numel() == int(torch.clamp(counts, max=40).sum())
    assert 900 <= ids.numel() <= 960
    assert torch.equal(ids, vertex_subset(body, 40))
    assert torch.equal(ids, ids.sort().values) and ids.unique().numel() == ids.numel()
    seg_counts = torch.bincount(body.segments[ids], minlength=24)
    assert torch.equal(seg_counts, torch.clamp(counts, max=40))
    with pytest.raises(ValueError, match="per_segment"):
        vertex_subset(body, 0)


def test_subset_adjacency_properties(body):
    ids = vertex_subset(body, 40)
    A = subset_adjacency(body, ids)
    D = A.to_dense()
    n = ids.numel()
    assert D.shape == (n, n)
    assert torch.allclose(D, D.T)
    assert num_components(A) == 1
    nbrs = (D > 0).sum(1) - 1  # without the self loop
    assert nbrs.min() >= 2
    assert (torch.diagonal(D) > 0).all()
    rows = D.sum(1)  # Kipf normalisation: row sums near 1
    assert rows.min() > 0.5 and rows.max() < 2.0
    # D^-1/2 (A+I) D^-1/2: entry ij = 1 / sqrt(deg_i deg_j)
    deg = (D > 0).sum(1).float()
    i, j = A.indices()
    assert torch.allclose(A.values(), 1 / torch.sqrt(deg[i] * deg[j]), atol=1e-6)
    with pytest.raises(ValueError, match="vertex_ids"):
        subset_adjacency(body, torch.tensor([0, 0, 1]))


def test_full_mesh_adjacency(body):
    A = gcn_adjacency(body.faces, body.num_verts)
    assert A.shape == (body.num_verts, body.num_verts)
    assert num_components(A) == 1
    i, j = A.indices()
    assert A._nnz() == body.num_verts + 2 * (3 * body.faces.shape[0] // 2)  # closed manifold: E = 3F/2
    with pytest.raises(ValueError, match="faces"):
        gcn_adjacency(torch.zeros(4, 2, dtype=torch.long))


# ----------------------------------------------------------------------------- backbones
@pytest.mark.parametrize("cls,kw,C", [(HRNetEncoder, dict(width=8, stem_width=8), 56),
                                      (ResNetEncoder, dict(widths=(8, 16, 32, 64), fuse_width=24), 24)])
def test_backbone_shapes(cls, kw, C):
    torch.manual_seed(0)
    enc = cls(**kw)
    assert enc.out_channels == C
    for S in (64, 96):
        assert enc(torch.rand(2, 3, S, S)).shape == (2, C, S // 4, S // 4)


def test_backbone_bad_args():
    with pytest.raises(ValueError, match="widths"):
        ResNetEncoder(widths=(8, 16, 32))
    with pytest.raises(ValueError, match="modules"):
        HRNetEncoder(num_branches=3, modules=(1,))
    with pytest.raises(ValueError, match="head_upsample"):
        HRNetEncoder(head_upsample="cubic")


# ----------------------------------------------------------------------------- heads
def test_soft_argmax_range_and_peak():
    x = torch.full((2, 5, 16), -30.0)
    x[..., 0] = 30.0
    assert torch.allclose(soft_argmax_1d(x), torch.tensor(-1 + 1 / 16))
    y = soft_argmax_1d(torch.randn(4, 7, 16) * 50)
    assert (y.abs() < 1).all()


def test_param_regressor_ranges():
    torch.manual_seed(0)
    reg = ParamRegressor(32, num_betas=11, kid=True)
    betas, cam = reg(torch.randn(5, 32, 4, 4) * 100)
    assert betas.shape == (5, 11) and cam.shape == (5, 3)
    assert ((betas[:, -1] >= 0) & (betas[:, -1] <= 1)).all()
    assert (cam[:, 0] > 0).all()
    with torch.no_grad():
        b0, c0 = reg(torch.zeros(1, 32, 4, 4))
    assert abs(float(c0[0, 0]) - 0.9) < 0.02 and abs(float(b0[0, -1]) - 0.5) < 0.02  # near s0, kid 0.5


def test_mesh_head_bad_shape(graph):
    ids, A = graph
    head = MeshHead(16, ids.numel(), 8)
    with pytest.raises(ValueError, match="F must have shape"):
        head(torch.rand(1, 16, 8, 9), A)
    with pytest.raises(ValueError, match="kernel"):
        MeshHead(16, 10, 8, kernel=5)


# ----------------------------------------------------------------------------- network
@pytest.mark.parametrize("backbone", ["hrnet", "resnet"])
@pytest.mark.parametrize("S", [64, 128])
@pytest.mark.parametrize("B", [1, 3])
def test_network_shapes_and_ranges(graph, backbone, S, B):
    net = make_net(graph, backbone, S).eval()
    n = graph[0].numel()
    with torch.no_grad():
        out = net(torch.rand(B, 3, S, S))
    assert out["uvd"].shape == (B, n, 3) and out["w"].shape == (B, n)
    assert out["betas"].shape == (B, 11) and out["cam"].shape == (B, 3)
    assert ((out["w"] > 0) & (out["w"] < 1)).all()
    assert all(torch.isfinite(v).all() for v in out.values())


def test_uv_soft_argmax_part_in_range(graph):
    net = make_net(graph, "hrnet", 64).eval()
    net.mesh_head.soft_argmax = True
    with torch.no_grad():
        F = net.backbone(torch.rand(2, 3, 64, 64))
        Pu = net.mesh_head.f_u(F.mean(2))
        Pv = net.mesh_head.f_v(F.mean(3))
    for P in (Pu, Pv):
        sa = soft_argmax_1d(P)
        assert (sa.abs() < 1).all()
    # at init the GCN correction is small: uv close to the soft-argmax, |d| small
    with torch.no_grad():
        out = net(torch.rand(2, 3, 64, 64))
    assert out["uvd"][..., :2].abs().max() < 1.5
    net.mesh_head.soft_argmax = False
    with torch.no_grad():
        out2 = net(torch.rand(2, 3, 64, 64))
    assert out2["uvd"][..., :2].abs().max() < 1.0


def test_gradients_reach_backbone(graph):
    for backbone in ("hrnet", "resnet"):
        net = make_net(graph, backbone, 64)
        out = net(torch.rand(2, 3, 64, 64))
        (out["uvd"].abs().mean() + out["w"].mean() + out["betas"].pow(2).mean() + out["cam"].mean()).backward()
        stem_grad = net.backbone.stem[0][0].weight.grad
        assert stem_grad is not None and stem_grad.abs().sum() > 0
        for name, p in net.named_parameters():
            assert p.grad is not None, name


def test_eval_determinism_and_state_dict_roundtrip(graph, tmp_path):
    net = make_net(graph, "hrnet", 64)
    x = torch.rand(2, 3, 64, 64, generator=torch.Generator().manual_seed(1))
    net.train()
    net(x)  # update BN running stats so the round trip is non-trivial
    net.eval()
    with torch.no_grad():
        a, b = net(x), net(x)
    assert all(torch.equal(a[k], b[k]) for k in a)
    path = tmp_path / "net.pt"
    torch.save(net.state_dict(), path)
    sd = torch.load(path, weights_only=True)
    torch.manual_seed(123)
    ids, A = graph
    net2 = PliksNet("hrnet", image_size=64, vertex_ids=torch.zeros_like(ids), adjacency=A, **TINY["hrnet"])
    net2.load_state_dict(sd)
    net2.eval()
    assert torch.equal(net2.vertex_ids, ids)
    with torch.no_grad():
        c = net2(x)
    assert all(torch.allclose(a[k], c[k], atol=1e-6) for k in a)
    assert checkpoint_mb(net) > 0


def test_network_bad_args(graph):
    ids, A = graph
    net = make_net(graph, "resnet", 64)
    with pytest.raises(ValueError, match=r"image must have shape \[B, 3, 64, 64\]"):
        net(torch.rand(1, 3, 128, 128))
    with pytest.raises(ValueError, match="image must have shape"):
        net(torch.rand(3, 64, 64))
    with pytest.raises(ValueError, match="float"):
        net(torch.zeros(1, 3, 64, 64, dtype=torch.uint8))
    with pytest.raises(ValueError, match="multiple of 32"):
        PliksNet("resnet", image_size=80, vertex_ids=ids, adjacency=A)
    with pytest.raises(ValueError, match="multiple of 16"):
        PliksNet("hrnet", image_size=72, vertex_ids=ids, adjacency=A)
    with pytest.raises(ValueError, match="backbone"):
        PliksNet("vgg", image_size=64, vertex_ids=ids, adjacency=A)
    with pytest.raises(ValueError, match="adjacency"):
        PliksNet("hrnet", image_size=64, vertex_ids=ids, adjacency=torch.eye(5))


def test_build_network(body):
    net = build_network(body, backbone="hrnet", image_size=64, per_segment=5, **TINY["hrnet"])
    assert net.num_betas == 11 and net.num_verts == vertex_subset(body, 5).numel()
    with torch.no_grad():
        out = net.eval()(torch.rand(1, 3, 64, 64))
    assert out["uvd"].shape == (1, net.num_verts, 3)


def test_the_recipes_networks(body):
    """NETWORKS: the sizes its docstring states, a forward pass, and the architectures the training recipes build."""
    from pliks_ref.learn.recipes import CONFIGS

    sizes = {}
    for name in ("small", "tiny"):
        net = build_network(body, **NETWORKS[name])
        sizes[name] = (round(num_parameters(net) / 1e6, 2), round(checkpoint_mb(net), 1))
        S = NETWORKS[name]["image_size"]
        with torch.no_grad():
            out = net.eval()(torch.rand(1, 3, S, S))
        assert out["uvd"].shape == (1, net.num_verts, 3)
    assert sizes == {"small": (4.43, 18.0), "tiny": (0.40, 1.8)}
    for recipe, name in (("tiny", "tiny"), ("small_base", "small"), ("small", "small")):
        cfg, net = CONFIGS[recipe], dict(NETWORKS[name])
        assert {k: net.pop(k) for k in ("backbone", "image_size", "per_segment")} == \
            {"backbone": cfg.backbone, "image_size": cfg.image_size, "per_segment": cfg.per_segment}, recipe
        assert cfg.backbone_kw == net, recipe


def test_full_mesh_variant(body):
    torch.manual_seed(0)
    net = build_network(body, backbone="hrnet", image_size=64, per_segment=0, **TINY["hrnet"])
    assert net.num_verts == body.num_verts
    out = net(torch.rand(1, 3, 64, 64))
    assert out["uvd"].shape == (1, body.num_verts, 3)
    out["uvd"].abs().mean().backward()
    assert net.backbone.stem[0][0].weight.grad.abs().sum() > 0


def test_overfits_a_fixed_batch(graph):
    """A few Adam steps on one batch must reduce the uvd L1 loss clearly (the heads are trainable)."""
    net = make_net(graph, "hrnet", 64)
    g = torch.Generator().manual_seed(0)
    x = torch.rand(4, 3, 64, 64, generator=g)
    n = graph[0].numel()
    target = torch.cat([torch.rand(4, n, 2, generator=g) * 1.6 - 0.8, 0.1 * torch.randn(4, n, 1, generator=g)], 2)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        loss = (net(x)["uvd"] - target).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.4 * losses[0], losses[::10]


def test_a_network_with_the_layout_mlp_starts_from_a_checkpoint_without_it(body, tmp_path):
    """``load_init``: a ``layout`` network loads a checkpoint without the MLP (its zero last layer keeps the output);
    any other missing or extra tensor is refused."""
    from dataclasses import asdict, replace

    from pliks_ref.learn import train as train_mod
    from pliks_ref.learn.recipes import CONFIGS

    base = CONFIGS["tiny"]
    torch.manual_seed(0)
    net = train_mod.build(asdict(base), body).eval()
    torch.save({"network": net.state_dict()}, tmp_path / "model.pt")
    lnet = train_mod.build(asdict(replace(base, backbone_kw=dict(base.backbone_kw, layout=32))), body).eval()
    assert sorted(train_mod.load_init(lnet, tmp_path / "model.pt")) == sorted(
        f"mesh_head.layout_mlp.{i}.{k}" for i in (0, 2) for k in ("weight", "bias"))
    x = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        a, b = net(x), lnet(x)
    assert all(torch.equal(a[k], b[k]) for k in ("uvd", "w", "betas", "cam"))
    wide = train_mod.build(asdict(replace(base, backbone_kw=dict(base.backbone_kw, width=16))), body)
    with pytest.raises(RuntimeError, match="size mismatch"):
        train_mod.load_init(wide, tmp_path / "model.pt")
    torch.save({"network": lnet.state_dict()}, tmp_path / "layout.pt")
    with pytest.raises(ValueError, match=r"does not fit this network: missing \[\], unexpected \['mesh_head.layout"):
        train_mod.load_init(net, tmp_path / "layout.pt")


def test_bf16_only_where_the_hardware_has_it(graph, monkeypatch):
    from pliks_ref.learn.models import network as network_mod

    monkeypatch.delenv("PLIKS_REF_BF16", raising=False)
    assert bf16_native("cpu") == network_mod._cpu_bf16_units()
    assert bf16_native("mps") is False
    net = make_net(graph, "hrnet", 64, bf16=True).eval()
    x = torch.rand(2, 3, 64, 64, generator=torch.Generator().manual_seed(3))
    monkeypatch.setenv("PLIKS_REF_BF16", "0")  # forced off: the float32 network exactly
    assert not net.uses_bf16("cpu")
    with torch.no_grad():
        ref = net(x)
        net.bf16 = False
        assert torch.equal(net(x)["uvd"], ref["uvd"])
        net.bf16 = True
    monkeypatch.setenv("PLIKS_REF_BF16", "1")  # forced on (emulated where the CPU lacks bf16): close to float32
    assert net.uses_bf16("cpu") and not make_net(graph, "hrnet", 64).uses_bf16("cpu")
    fp32_net = make_net(graph, "hrnet", 64)
    assert not fp32_net.prepare_backbone("cpu") and net.prepare_backbone("cpu")  # channels_last weights in bf16 only
    conv = next(m for m in net.backbone.modules() if isinstance(m, torch.nn.Conv2d))
    conv32 = next(m for m in fp32_net.backbone.modules() if isinstance(m, torch.nn.Conv2d))
    assert conv.weight.is_contiguous(memory_format=torch.channels_last) and conv32.weight.is_contiguous()
    assert not conv32.weight.is_contiguous(memory_format=torch.channels_last)  # a 3x3 stem: the layouts differ
    with torch.no_grad():
        out = net(x)
    assert out["uvd"].dtype == torch.float32
    assert not torch.equal(out["uvd"], ref["uvd"]) and (out["uvd"] - ref["uvd"]).abs().max() < 0.05 * 64
    monkeypatch.setenv("PLIKS_REF_BF16", "maybe")
    with pytest.raises(ValueError, match="PLIKS_REF_BF16"):
        bf16_native("cpu")

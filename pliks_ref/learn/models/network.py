r"""``PliksNet``: encoder + mesh regressor + parameter regressor (paper Sec. 3.2, Fig. 2).

.. code-block:: python

    from pliks_ref import BodyModel
    from pliks_ref.learn.models import build_network
    model = BodyModel.load(num_betas=11, kid=True)
    net = build_network(model, backbone="hrnet", image_size=128, per_segment=40)
    out = net(torch.rand(2, 3, 128, 128))   # uvd [2, n, 3], w [2, n], betas [2, 11], cam [2, 3]

The image (float in ``[0, 1]``) is normalised inside with the ImageNet mean/std.
"""
from __future__ import annotations

import functools
import os

import torch
from torch import nn

from .heads import MeshHead, ParamRegressor
from .hrnet import HRNetEncoder
from .resnet import ResNetEncoder
from .subset import subset_adjacency, vertex_subset

__all__ = ["PliksNet", "build_network", "NETWORKS", "num_parameters", "checkpoint_mb", "bf16_native"]


@functools.lru_cache(maxsize=None)
def _cpu_bf16_units() -> bool:
    """AVX-512 BF16 or AMX tiles on this CPU (PyTorch's own CPU-feature probes; False where they are missing)."""
    probes = (getattr(torch.cpu, "_is_avx512_bf16_supported", None), getattr(torch.cpu, "_is_amx_tile_supported", None))
    return any(bool(p()) for p in probes if p is not None)


def bf16_native(device_type: str) -> bool:
    """Whether ``device_type`` runs a bfloat16 autocast on native bf16 units, so ``PliksNet(bf16=True)`` pays.

    CPU: AVX-512 BF16 or AMX (Intel Sapphire Rapids and later, AMD Zen 4 and later). Without them PyTorch emulates
    bf16, and ``small``'s training step measured 5.9x slower than in float32 (AMD EPYC Zen 3, AVX2 only; batch 32,
    2 threads: 3.4 s against 0.58 s), so there the flag is ignored and the backbone runs in float32. CUDA:
    ``torch.cuda.is_bf16_supported()``. Other devices: False. The environment variable ``PLIKS_REF_BF16`` set to
    ``1`` or ``0`` forces the answer (``auto`` or unset: detect).

    Args:
        device_type: ``"cpu"``, ``"cuda"``, ... (``tensor.device.type``).
    """
    force = os.environ.get("PLIKS_REF_BF16", "auto").strip().lower()
    if force not in ("auto", "", "0", "1"):
        raise ValueError(f"PLIKS_REF_BF16 must be 0, 1 or auto, got {force!r}")
    if force in ("0", "1"):
        return force == "1"
    if device_type == "cpu":
        return _cpu_bf16_units()
    if device_type == "cuda":
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    return False


IMAGE_MEAN = (0.485, 0.456, 0.406)
IMAGE_STD = (0.229, 0.224, 0.225)

#: The network architectures of the training recipes (``build_network(model, **NETWORKS["small"])``): ``small`` is
#: the shipped checkpoint's network (:data:`pliks_ref.learn.recipes.CONFIGS` ``["small_base"]`` and ``["small"]``
#: train it), ``tiny`` notebook 06's. Sizes (:func:`num_parameters`, :func:`checkpoint_mb`): small 4.43 M parameters
#: (0.70 M in the backbone), 18.0 MB; tiny 0.40 M, 1.8 MB. One ARE-phase epoch of ``small`` on 20,000 crops takes
#: ~250 s of training on 2 CPU cores (whole steps: data, network, ARE, losses).
NETWORKS: dict[str, dict] = {
    "small": dict(backbone="hrnet", image_size=128, per_segment=40, width=24, stem_width=16, modules=(1, 1),
                  blocks=2, kernel=1, bf16=True, depth_range=1.0, layout=256),
    "tiny": dict(backbone="hrnet", image_size=64, per_segment=40, width=8, stem_width=16, modules=(1, 1),
                 blocks=1, kernel=1, bf16=True),
}


class PliksNet(nn.Module):
    """Image -> per-vertex ``uvd``, weights ``w``, approximate ``betas`` and weak-perspective ``cam``.

    Buffers: ``vertex_ids [n]`` (long), ``adj_indices [2, E]`` / ``adj_values [E]`` (the sparse
    normalised adjacency, stored dense so ``torch.load(weights_only=True)`` round-trips),
    ``mean``/``std [1, 3, 1, 1]``.
    """

    def __init__(self, backbone: str = "hrnet", image_size: int = 128, num_betas: int = 11,
                 vertex_ids: torch.Tensor | None = None, adjacency: torch.Tensor | None = None,
                 width: int | None = None, kid: bool = True, kernel: int = 1, soft_argmax: bool = True,
                 bf16: bool = False, layout: int = 0, depth_range: float = 0.0, **backbone_kwargs):
        """Args:
            backbone: ``"hrnet"`` or ``"resnet"``.
            image_size: ``S`` (square crops); divisible by the backbone's ``min_divisor``
                (32 for the ResNet, 16 for a 3-branch HRNet).
            num_betas: shape coefficients (11: 10 PCA + kid).
            vertex_ids: ``LongTensor [n]`` predicted vertices.
            adjacency: ``[n, n]`` (sparse COO or dense) normalised adjacency between them.
            width: HRNet ``width`` / ResNet first stage width (widths doubled per stage); None: default.
            kid: the last beta is the kid coefficient (sigmoid).
            kernel: Conv1d kernel of the mesh head (1 or 3; 1 is ~25 % faster per training step).
            soft_argmax: soft-argmax skip for ``u, v`` (see :mod:`pliks_ref.learn.models.heads`).
            bf16: run the backbone under bfloat16 autocast with channels_last inputs (the heads and
                the sparse GCN stay float32; autocast through them fails in backward) where the device has
                native bf16 units (:func:`bf16_native`; float32 elsewhere). A run-time switch: the weights
                stay float32, so a checkpoint loads either way.
            layout, depth_range: the mesh head's optional parts (:class:`~pliks_ref.learn.models.heads.MeshHead`;
                0 = off).
            **backbone_kwargs: passed to :class:`HRNetEncoder` / :class:`ResNetEncoder`.
        """
        super().__init__()
        if backbone not in ("hrnet", "resnet"):
            raise ValueError(f"backbone must be 'hrnet' or 'resnet', got {backbone!r}")
        if vertex_ids is None or adjacency is None:
            raise ValueError("vertex_ids [n] and adjacency [n, n] are required (see build_network)")
        vertex_ids = torch.as_tensor(vertex_ids)
        if vertex_ids.dim() != 1 or vertex_ids.dtype != torch.long or vertex_ids.numel() < 2:
            raise ValueError(f"vertex_ids must be a LongTensor [n], n >= 2, got {vertex_ids.dtype} "
                             f"{list(vertex_ids.shape)}")
        n = vertex_ids.numel()
        if adjacency.dim() != 2 or tuple(adjacency.shape) != (n, n):
            raise ValueError(f"adjacency must have shape [{n}, {n}] (n = len(vertex_ids)), got {list(adjacency.shape)}")
        if backbone == "hrnet":
            self.backbone = HRNetEncoder(**({} if width is None else {"width": width}), **backbone_kwargs)
        else:
            if width is not None:
                backbone_kwargs.setdefault("widths", tuple(width * 2 ** i for i in range(4)))
            self.backbone = ResNetEncoder(**backbone_kwargs)
        div = self.backbone.min_divisor
        if not isinstance(image_size, int) or image_size < div or image_size % div:
            raise ValueError(f"image_size must be a positive multiple of {div} for backbone={backbone!r}, "
                             f"got {image_size}")
        self.backbone_name, self.image_size, self.num_betas = backbone, image_size, num_betas
        self.bf16 = bool(bf16)
        h = image_size // 4
        C = self.backbone.out_channels
        self.mesh_head = MeshHead(C, n, h, kernel=kernel, soft_argmax=soft_argmax, layout=layout,
                                  depth_range=depth_range)
        self.param_head = ParamRegressor(C, num_betas=num_betas, kid=kid)
        A = (adjacency if adjacency.is_sparse else adjacency.to_sparse()).coalesce()
        self.register_buffer("vertex_ids", vertex_ids.clone())
        self.register_buffer("adj_indices", A.indices().clone())
        self.register_buffer("adj_values", A.values().float().clone())
        self.register_buffer("mean", torch.tensor(IMAGE_MEAN).reshape(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(IMAGE_STD).reshape(1, 3, 1, 1))
        self._adj_cache: tuple | None = None

    @property
    def num_verts(self) -> int:
        """``n``, the number of predicted vertices."""
        return int(self.vertex_ids.numel())

    def adjacency(self) -> torch.Tensor:
        """The sparse normalised adjacency ``[n, n]`` (rebuilt from the buffers, cached)."""
        key = (self.adj_values.data_ptr(), self.adj_values.device, self.adj_values.dtype, self.adj_values._version)
        if self._adj_cache is None or self._adj_cache[0] != key:
            n = self.num_verts
            A = torch.sparse_coo_tensor(self.adj_indices, self.adj_values, (n, n), is_coalesced=True,
                                        check_invariants=False)
            self._adj_cache = (key, A)
        return self._adj_cache[1]

    def uses_bf16(self, device_type: str) -> bool:
        """Whether the backbone runs under a bf16 autocast on ``device_type``: ``bf16`` and :func:`bf16_native`."""
        return self.bf16 and bf16_native(device_type)

    def prepare_backbone(self, device_type: str) -> bool:
        """Store the backbone's weights channels_last where it runs in bf16 on ``device_type`` (its inputs already are).

        Called once before training or timing; a no-op in float32. Returns :meth:`uses_bf16`.
        """
        bf16 = self.uses_bf16(device_type)
        if bf16:
            self.backbone.to(memory_format=torch.channels_last)
        return bf16

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        """Run the network.

        Args:
            image: ``[B, 3, S, S]`` float in ``[0, 1]``, ``S = image_size``.

        Returns:
            dict with ``uvd [B, n, 3]`` (u, v normalised crop coords in [-1, 1], d root-relative
            depth in metres), ``w [B, n]`` in (0, 1), ``betas [B, num_betas]``, ``cam [B, 3]``
            (s, tx, ty; see :class:`~pliks_ref.learn.models.heads.ParamRegressor`), and the marginal
            heatmap logits ``logits_u``, ``logits_v``, ``logits_d [B, n, S/4]`` (Eq. 1's :math:`P^u, P^v, P^d`).
        """
        S = self.image_size
        if not isinstance(image, torch.Tensor) or image.dim() != 4 or tuple(image.shape[1:]) != (3, S, S):
            got = list(image.shape) if isinstance(image, torch.Tensor) else type(image).__name__
            raise ValueError(f"image must have shape [B, 3, {S}, {S}], got {got}")
        if not image.is_floating_point():
            raise ValueError(f"image must be a float tensor in [0, 1], got dtype {image.dtype}")
        x = (image - self.mean) / self.std
        if self.uses_bf16(x.device.type):  # the backbone in bfloat16 (AMX / AVX-512 bf16 on CPU); heads float32
            with torch.autocast(x.device.type, dtype=torch.bfloat16):
                F = self.backbone(x.contiguous(memory_format=torch.channels_last))
            F = F.float().contiguous()  # [B, C, S/4, S/4]
        else:
            F = self.backbone(x)  # [B, C, S/4, S/4]
        uvd, w, Pu, Pv, Pd = self.mesh_head(F, self.adjacency(), return_logits=True)
        betas, cam = self.param_head(F)
        return {"uvd": uvd, "w": w, "betas": betas, "cam": cam, "logits_u": Pu, "logits_v": Pv, "logits_d": Pd}


def build_network(model, backbone: str = "hrnet", image_size: int = 128, per_segment: int = 40,
                  **kw) -> PliksNet:
    """Vertex subset + subset adjacency + :class:`PliksNet` for a body model.

    Args:
        model: :class:`~pliks_ref.body_model.BodyModel` (``num_betas`` and ``kid`` are taken from it).
        backbone: ``"hrnet"`` or ``"resnet"``.
        image_size: crop side ``S``.
        per_segment: vertices per segment (:func:`~pliks_ref.learn.models.subset.vertex_subset`);
            ``None`` or ``0`` predicts the full mesh with the mesh-edge adjacency (slow).
        **kw: forwarded to :class:`PliksNet` (``width``, backbone kwargs, ...).

    Returns:
        the network (train mode, float32, CPU).
    """
    if per_segment:
        ids = vertex_subset(model, per_segment)
        A = subset_adjacency(model, ids)
    else:
        from .subset import gcn_adjacency
        ids = torch.arange(model.num_verts)
        A = gcn_adjacency(model.faces, model.num_verts)
    kw.setdefault("num_betas", model.num_betas)
    kw.setdefault("kid", model.kid)
    return PliksNet(backbone=backbone, image_size=image_size, vertex_ids=ids, adjacency=A, **kw)


def num_parameters(net: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in net.parameters() if p.requires_grad)


def checkpoint_mb(net: nn.Module) -> float:
    """Size in MB (1e6 bytes) of ``torch.save(net.state_dict())``, measured in memory."""
    import io
    buf = io.BytesIO()
    torch.save(net.state_dict(), buf)
    return buf.tell() / 1e6

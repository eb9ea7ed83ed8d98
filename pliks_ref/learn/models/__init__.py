"""Networks for end-to-end PLIKS training: backbones, vertex subset graph, heads, ``PliksNet``."""
from .heads import GraphConv, MeshHead, ParamRegressor, soft_argmax_1d
from .hrnet import HRNetEncoder
from .network import NETWORKS, PliksNet, bf16_native, build_network, checkpoint_mb, num_parameters
from .resnet import ResNetEncoder
from .subset import gcn_adjacency, num_components, subset_adjacency, vertex_subset

__all__ = ["GraphConv", "MeshHead", "ParamRegressor", "soft_argmax_1d", "HRNetEncoder", "ResNetEncoder", "PliksNet",
           "bf16_native", "build_network", "NETWORKS", "checkpoint_mb", "num_parameters", "gcn_adjacency",
           "num_components", "subset_adjacency", "vertex_subset"]

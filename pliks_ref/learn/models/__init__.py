"""Networks for end-to-end PLIKS training: backbones, vertex subset graph, heads, ``PliksNet``."""
from .context import GlobalContext, cell_grid
from .heads import GraphConv, MeshHead, ParamRegressor, soft_argmax_1d
from .hrnet import HRNetEncoder
from .network import CONFIGS, PliksNet, bf16_native, build_network, checkpoint_mb, num_parameters
from .resnet import ResNetEncoder
from .subset import gcn_adjacency, num_components, subset_adjacency, vertex_subset

__all__ = ["GlobalContext", "cell_grid", "GraphConv", "MeshHead", "ParamRegressor", "soft_argmax_1d", "HRNetEncoder",
           "ResNetEncoder", "PliksNet", "bf16_native", "build_network", "CONFIGS", "checkpoint_mb", "num_parameters",
           "gcn_adjacency", "num_components", "subset_adjacency", "vertex_subset"]

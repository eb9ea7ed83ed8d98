"""pliks_ref: an open, runnable reference implementation of PLIKS (Shetty et al., CVPR 2023).

PLIKS reconstructs a 3D body mesh from one image: a network predicts pixel-aligned vertices
(u, v, d) and confidences w; ARE gives each of the 24 body segments an initial world rotation
(weighted Kabsch); PLIKS linearises the remaining rotation per joint and solves the perspective
projection of a simplified SMPL as a linear least-squares system.
"""
from .body_model import BodyModel, BodyOutput, DEFAULT_MODEL_PATH
from .skeleton import JOINT_NAMES, PARENTS

__version__ = "0.1.0"
__all__ = ["BodyModel", "BodyOutput", "DEFAULT_MODEL_PATH", "JOINT_NAMES", "PARENTS", "__version__"]

"""pliks_ref: an open, runnable reference implementation of PLIKS (Shetty et al., CVPR 2023).

PLIKS reconstructs a 3D body mesh from one image: a network predicts pixel-aligned vertices
(u, v, d) and confidences w; ARE gives each of the 24 body segments an initial world rotation
(weighted Kabsch, :func:`estimate_rotations`); PLIKS linearises the remaining rotation per joint
and solves the perspective projection of a simplified SMPL as a linear least-squares system
(:func:`solve`).

The package, room by room (the README's layout block):

* the body and the camera: ``rotations``, ``lbs`` (SMPL forward model), ``body_model``, ``smpl_io``,
  ``skeleton``, ``poses``, ``camera``, ``synth`` (test scenes), ``metrics``, ``viz``;
* the method as the paper writes it: ``are``, ``pliks`` (+ ``pliks_naive``), what every solver shares ``system``
  (the unknowns, the result, :class:`SolveOptions`, the regulariser rows) and ``checks`` (input checks, rank
  diagnosis); ``fast/`` the structured solver that never builds A (``pliks.solve``'s default);
* ``learn/``: data, network, pipeline, losses, training and evaluation (notebook 06);
* ``experiments/``: the paper's experiments and the iterative-fit baseline; ``demo/``: ``make demo``.
"""
from .are import estimate_rotations, kabsch, relative_to_world, world_to_relative
from .body_model import DEFAULT_MODEL_PATH, BodyModel, BodyOutput
from .pliks import PliksResult, build_system, solve
from .skeleton import JOINT_NAMES, PARENTS
from .system import SolveOptions

__version__ = "0.1.0"
__all__ = ["BodyModel", "BodyOutput", "DEFAULT_MODEL_PATH", "JOINT_NAMES", "PARENTS", "estimate_rotations", "kabsch",
           "world_to_relative", "relative_to_world", "solve", "build_system", "PliksResult", "SolveOptions",
           "__version__"]

"""The structured PLIKS solver: the normal equations from per-vertex moments, never building ``A`` (the default).

One entry point, :func:`solve_structured`: what :func:`pliks_ref.pliks.solve` runs for ``method="structured"``
(inputs validated there; same arguments, the options as one :class:`~pliks_ref.system.SolveOptions`).
:func:`normal_equations`, :func:`solve_normal_equations` and :func:`image_residual` give one pass's
:math:`A^\\top A, A^\\top b`, its solution and a solution's residual, for comparison with
:func:`pliks_ref.pliks.build_system`.

The room, in reading order:

* :mod:`.solver` – the algebra (module docstring: moments, assembly, refinement) and the Gauss-Newton passes;
* :mod:`.plan` – which vertices touch which joints, built once per model and cached;
* :mod:`.torch_moments` – the moments in pure torch (differentiable; CPU and CUDA);
* :mod:`.numba_kernels`, :mod:`.cholesky` – the same sums and the factorisations fused in numba (CPU, no autograd);
* :mod:`.reproj` (+ :mod:`.gn_kernels`) – the reprojection objective's start, rows and chord step on this path;
* :mod:`.posing` (+ :mod:`.skin_kernels`) – the skinned model of a solution, and the fit's report, fused;
* :mod:`.implicit` – the differentiable fast path: the fused solve, refined in torch, implicit gradients;
* :mod:`.split` – a fused batch on a thread pool, one part per core;
* :mod:`.warmup` – a cold numba cache compiled in a child process while solves take the pure-torch path;
* :mod:`.views` (+ its numba kernel :mod:`.views_kernels`) – multi-view PLIKS (:mod:`pliks_ref.multiview`): the C
  views' single-view moments rotated into one world system and summed (torch), or every vertex's rows of all views as
  three world-frame rows (numba); :func:`solve_views_structured`;
* :mod:`.chain` (+ :mod:`.chain_kernels`) – the temporal solver's block elimination in time, twisted over two
  threads, in numba (:func:`chain_frames`).

Shared with the dense solver, and imported from there only: :mod:`pliks_ref.system` (the unknowns, the result, the
options :class:`~pliks_ref.system.SolveOptions`, the regulariser rows) and :mod:`pliks_ref.checks`.
"""
from .chain import chain_frames
from .posing import pose_report, relative_pose
from .solver import image_residual, normal_equations, solve_normal_equations, solve_structured, use_fused
from .views import rotate_unknowns, solve_views_structured, views_normal_equations

__all__ = ["solve_structured", "normal_equations", "solve_normal_equations", "image_residual",
           "solve_views_structured", "views_normal_equations", "rotate_unknowns", "chain_frames", "pose_report",
           "relative_pose", "use_fused"]

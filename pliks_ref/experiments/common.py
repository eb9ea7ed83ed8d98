r"""Shared pieces of the paper experiments: the Table 2 ARE protocol, error metrics, tables, output files.

The **ARE-at-7 m protocol** (paper Sec. 4.1): the network's outputs are pixel-aligned vertices
:math:`(u_i, v_i, d_i)` in the crop (:math:`d_i` root-relative depth), which Eq. 2 lifts to 3D with a
*fixed* intrinsic matrix :math:`K_f` (focal length 1000 px with the principal point at the centre of a
224 px crop, i.e. "f = 1 m" in Sec. 4.1: :func:`pliks_ref.camera.fixed_intrinsics`) and a root depth :math:`c_d`. With the
ground truth for ``(u, v, d)`` and the root depth fixed to :math:`c_d = 7` m for every image,

.. math::
    X_i = K_f^{-1} [u_i, v_i, 1]^\top (d_i + 7\,\mathrm{m})

is the body seen under a weak-perspective camera at the wrong depth and the wrong focal length: the
image-plane extent is scaled by :math:`7 f_{K_f} / (Z_{root} f_{\hat K})` while the depths are not, so
the segments ARE sees are stretched anisotropically. ARE (:func:`~pliks_ref.are.estimate_rotations`)
then gives the world rotations PLIKS starts from. :func:`are_init`'s ``K_lift`` chooses the lift's
intrinsics (:func:`pliks_ref.camera.fixed_intrinsics`, or the true crop :math:`\hat K`: the ``K̂`` variants of
:mod:`.table2` and the other experiments).
"""
from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import torch

from ..are import estimate_rotations, world_to_relative
from ..body_model import BodyModel
from ..camera import backproject, project
from ..metrics import mpjpe, mrpe, pve
from ..pliks import solve

__all__ = ["SOLVER", "pliks_solve", "load_model", "lift_uvd", "gt_uvd", "are_init", "are_errors", "errors",
           "uniform_noise", "Timer",
           "markdown_table", "machine_note", "write_outputs"]

_MODELS: dict = {}

#: the PLIKS least-squares method every experiment uses: the dense normal equations with Cholesky
#: (:func:`pliks_ref.pliks.solve_least_squares`), the reference path; pinned so that the numbers
#: do not move when the package's default method changes.
SOLVER = "cholesky"


#: Eq. 2's fixed focal length (pixels) and the crop size it refers to (paper Sec. 3.1: 224 px input crops)


def pliks_solve(*args, **kwargs):
    """:func:`pliks_ref.pliks.solve` with ``method=SOLVER`` and ``preset="dlt"`` (the algebraic rows, the paper's
    experiments) unless given."""
    kwargs.setdefault("method", SOLVER)
    if "options" not in kwargs:
        kwargs.setdefault("preset", "dlt")
    return solve(*args, **kwargs)


def load_model(num_betas: int = 10) -> BodyModel:
    """The embedded open model in float64 (cached; ``num_betas=11`` adds the kid direction)."""
    if num_betas not in _MODELS:
        _MODELS[num_betas] = BodyModel.load(num_betas=num_betas, dtype=torch.float64)
    return _MODELS[num_betas]


def lift_uvd(uv: torch.Tensor, d: torch.Tensor, K_crop: torch.Tensor, depth=7.0) -> torch.Tensor:
    r"""Crop pixels ``uv`` with root-relative depths ``d``, lifted at root depth ``depth`` (Eq. 2).

    Args:
        uv: ``[B, N, 2]`` crop pixels.
        d: ``[B, N]`` root-relative depths :math:`Z_i - Z_{root}` (metres).
        K_crop: ``[B, 3, 3]`` crop intrinsics :math:`\hat K` (the true ones, or an assumed focal's).
        depth: the assumed root depth :math:`c_d`: a float (7 m: the paper) or ``[B]`` (the truth).

    Returns:
        ``[B, N, 3]`` lifted points.
    """
    return backproject(torch.cat([uv, d[..., None]], -1), K_crop, depth)


def gt_uvd(verts: torch.Tensor, root: torch.Tensor, K_crop: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """GT network targets of camera-frame ``verts [B, N, 3]``.

    Returns crop pixels ``[B, N, 2]`` and root-relative depths ``[B, N]``.
    """
    return project(verts, K_crop), verts[..., 2] - root[:, None, 2]


def are_init(model, verts, root, K_crop, betas, depth=7.0, blend_power: float = 2.0, K_lift=None) -> torch.Tensor:
    r"""ARE's world rotations ``[B, 24, 3, 3]`` from ``verts``'s ``(u, v, d)`` lifted at ``depth`` with ``betas``.

    ``K_lift`` (default ``K_crop``) is the intrinsics used to lift: :func:`pliks_ref.camera.fixed_intrinsics` (Table 2's
    paper protocol), an assumed focal's (the focal-length experiment) or, by default, the true crop
    :math:`\hat K` that made the pixels (``K_crop``). ``betas=None`` is the template shape (ARE without
    ground-truth shape, as in the paper's PLIKS rows).
    """
    uv, d = gt_uvd(verts, root, K_crop)
    X = lift_uvd(uv, d, K_crop if K_lift is None else K_lift, depth)
    return estimate_rotations(model, X, betas, blend_power=blend_power)


def errors(model, verts, joints, gt_verts, gt_joints) -> dict[str, float]:
    """Mean MPJPE (24 joints, root-aligned), PVE (root-aligned) and MRPE (absolute root), all mm."""
    return {"mpjpe": mpjpe(joints, gt_joints).mean().item(),
            "pve": pve(verts, gt_verts, joints[:, 0], gt_joints[:, 0]).mean().item(),
            "mrpe": mrpe(joints[:, 0], gt_joints[:, 0])["mrpe"].mean().item()}


def are_errors(model, R_world, betas, gt_verts, gt_joints) -> dict[str, float]:
    """Errors of the body posed with ARE's rotations and ``betas`` (root-aligned; MRPE is not defined)."""
    out = model(betas=betas, pose=world_to_relative(R_world, model.parents), pose_blendshapes=False)
    e = errors(model, out.verts, out.joints, gt_verts, gt_joints)
    e["mrpe"] = float("nan")
    return e


def uniform_noise(shape, amplitude_m: float, seed: int, dtype=torch.float64) -> torch.Tensor:
    """Seeded i.i.d. noise, uniform in ``[-a, a]`` per coordinate (the appendix's "±a mm")."""
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(shape, generator=g, dtype=dtype) * 2 - 1) * amplitude_m


class Timer:
    """``with Timer() as t: ...; t.s`` = wall seconds."""

    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.s = time.perf_counter() - self.t0


def _fmt(v) -> str:
    if isinstance(v, float):
        if v != v:
            return "–"
        if v == 0:
            return "0"
        if abs(v) >= 100:
            return f"{v:.0f}"
        if abs(v) >= 0.1:
            return f"{v:.3g}" if abs(v) < 10 else f"{v:.1f}"
        return f"{v:.2g}"
    return str(v)


def markdown_table(rows: list[dict], columns: list[str] | None = None) -> str:
    """Rows of dicts as a GitHub markdown table (floats: 3 significant digits, NaN as –)."""
    columns = columns or list(rows[0])
    lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    lines += ["| " + " | ".join(_fmt(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


def machine_note() -> str:
    """CPU count, torch threads and the 1-minute load average (timings are wall clock)."""
    try:
        load = f"{os.getloadavg()[0]:.2f}"
    except OSError:
        load = "?"
    return (f"{platform.machine()}, {os.cpu_count()} CPU cores, torch {torch.__version__} "
            f"({torch.get_num_threads()} threads), load average {load}")


def write_outputs(name: str, result: dict, out_dir: str | os.PathLike, fig=None) -> Path:
    """Write ``NAME.json`` (the result dict), ``NAME.md`` (its ``markdown``) and ``NAME.png`` (``fig``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps({k: v for k, v in result.items() if k != "markdown"}, indent=1,
                                                 default=float))
    (out / f"{name}.md").write_text(result["markdown"] + "\n")
    if fig is not None:
        fig.savefig(out / f"{name}.png", dpi=90, bbox_inches="tight")
    return out

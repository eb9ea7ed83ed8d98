r"""``pliks-ref fit INPUT --out DIR``: your own 2D points and camera in, a body (parameters, meshes, overlay) out.

The input is one ``.npz`` or ``.json`` file (:data:`~pliks_ref.fit.inputs.SCHEMA`; the README's "Use it on your own
data" shows one). What it holds decides the job:

* ``uv [n, 2]``: **one body** in one image; ``uv [B, n, 2]``: **a batch** of bodies, each in its own image;
* ``sequence: true``, ``uv [T, n, 2]``: **a video** of one person, :func:`pliks_ref.temporal.solve` (one shared shape,
  smooth in time);
* ``R_cam, t_cam``, ``uv [C, n, 2]`` (or ``[B, C, n, 2]``): **a calibrated rig**, :func:`pliks_ref.multiview.solve`.

The points are model vertices (``vertex_ids``) or named keypoints (``keypoints``: COCO-17, the 24 SMPL joints,
:mod:`pliks_ref.keypoints`). The start: ``depth`` (root-relative, the network's d) lifts the points for ARE; else
``R_init``; else (a frame or a batch) the facing start and the heading search of
:func:`pliks_ref.keypoints.search_headings`. The camera: ``K``, or ``image_size`` with ``fov_deg``, or ``image_size``
(or the ``image``) alone, then the paper's :math:`f = \sqrt{W^2 + H^2}` (said in the output).

Every field is checked before any solving (:func:`~pliks_ref.fit.inputs.read_input`,
:class:`~pliks_ref.fit.inputs.FitInputError` naming the field). Written into DIR (:mod:`pliks_ref.fit.outputs`):
``params.npz`` / ``params.json`` (:func:`pliks_ref.export.save_params`), meshes (GLB and OBJ by default), a sequence's
``motion.bvh`` and ``motion.glb``, and ``overlay.png``; the reprojection error is printed per body.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import torch

from ..are import estimate_rotations
from ..body_model import BodyModel
from ..camera import backproject
from ..keypoints import keypoint_ids, keypoint_model, search_headings, solve_keypoints
from ..pliks import solve
from ..system import PliksResult
from .inputs import SCHEMA, FitInput, FitInputError, read_input

__all__ = ["SCHEMA", "FitInputError", "FitSummary", "fit_input", "run"]

#: a sequence's solver options: the reprojection objective, smoothness and shape prior in raw units, 8 passes
#: (measured on the shipped example sequence, docs/results/fit.md)
SEQUENCE_OPTIONS = {"objective": "reprojection", "lambda_pose": 1e3, "lambda_transl": 1e4, "w_beta": 1e2, "iters": 8}
#: batches are solved in chunks of this many bodies (one progress step each)
CHUNK = 64


@dataclass
class FitSummary:
    """What :func:`run` did: the job, the camera, per body the RMS reprojection error in px, the files, the time."""

    mode: str
    camera: str
    reprojection_px: list
    files: list
    seconds: float


def _facing(B: int, dtype) -> torch.Tensor:
    """Every segment facing the camera, upright: ``diag(1, -1, -1)`` ``[B, 24, 3, 3]``."""
    return torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=dtype)).expand(B, 24, 3, 3).contiguous()


def _are(model, uv, depth, K, w, ids, root_depth) -> torch.Tensor:
    """ARE's world rotations ``[B, 24, 3, 3]``: the pixels lifted with their root-relative depth (Eq. 2), then each
    segment's weighted Kabsch (:func:`pliks_ref.are.estimate_rotations`)."""
    X = backproject(torch.cat([uv, depth[..., None]], -1), K, root_depth)
    return estimate_rotations(model, X, None, w, vertex_ids=ids)


def fit_input(model, inp: FitInput, *, iters: int | None = None, headings: int = 8, progress=None, **option_kw):
    """Solve a checked input (module docstring); returns ``(fit, points [B, n, 3])``, the fit's posed input points.

    ``iters``: passes (default: :data:`~pliks_ref.keypoints.KEYPOINT_PRESET`'s for keypoints, 6 for the heading
    search (the choice after 2), 3 otherwise);
    ``option_kw``: solver options overriding the defaults; ``progress``: a tqdm-like wrapper for the batch's chunks.
    """
    from .. import multiview, temporal

    uv, K, w, ids = inp.uv, inp.K, inp.w, inp.vertex_ids
    B = uv.shape[0]
    if inp.mode == "rig":
        if inp.depth is not None:
            C = uv.shape[1]
            Rv = _are(model, uv.flatten(0, 1), inp.depth.flatten(0, 1), K.flatten(0, 1),
                      None if w is None else w.flatten(0, 1), ids, inp.root_depth).unflatten(0, (B, C))
            R0 = multiview.are_init(Rv, inp.R_cam, None if w is None else w.sum(-1))
        else:
            R0 = inp.R_init
        fit = multiview.solve(model, uv, K, inp.R_cam, inp.t_cam, R0, w, vertex_ids=ids,
                              **({"iters": iters or 3} | option_kw))
        idx = slice(None) if ids is None else ids
        return fit, fit.verts[:, idx]
    if inp.mode == "sequence":
        R0 = _are(model, uv, inp.depth, K, w, ids, inp.root_depth) if inp.depth is not None else inp.R_init
        opts = SEQUENCE_OPTIONS | ({} if iters is None else {"iters": iters}) | option_kw
        fit = temporal.solve(model, uv, K, R0, w, vertex_ids=ids, **opts)
        return fit, fit.verts[:, slice(None) if ids is None else ids]
    fits = []
    chunks = list(range(0, B, CHUNK))
    for s in (progress(chunks, desc="fitting") if progress is not None and len(chunks) > 1 else chunks):
        sl = slice(s, s + CHUNK)
        u, k, ww = uv[sl], K[sl], None if w is None else w[sl]
        R0 = None if inp.R_init is None else inp.R_init[sl]
        if inp.keypoints is not None:
            f = solve_keypoints(model, u, k, keypoints=inp.keypoints, w=ww, R_init=R0, headings=headings,
                                **({} if iters is None else {"iters": iters}) | option_kw)
        elif inp.depth is not None or R0 is not None:
            R0 = _are(model, u, inp.depth[sl], k, ww, ids, inp.root_depth) if inp.depth is not None else R0
            f = solve(model, u, k, R0, ww, vertex_ids=ids, **({"iters": iters or 3} | option_kw))
        else:
            f = search_headings(model, u, k, _facing(u.shape[0], u.dtype), w=ww, vertex_ids=ids, headings=headings,
                                select_iters=min(2, iters or 6), iters=iters or 6, **option_kw)
        fits.append(f)
    fit = fits[0] if len(fits) == 1 else PliksResult.cat(fits)
    if inp.keypoints is not None:  # the fit's keypoints: its joints and face vertices, posed on the keypoint model
        full = keypoint_model(model)(betas=fit.betas, pose=fit.pose, transl=fit.transl, pose_blendshapes=False)
        return fit, full.verts[:, keypoint_ids(model, inp.keypoints)]
    return fit, fit.verts[:, ids] if ids is not None else fit.verts


def run(input_path: str | Path, out_dir: str | Path, *, model_path: str | None = None, iters: int | None = None,
        headings: int = 8, mesh_formats=("glb", "obj"), frames: bool = False, overlay: bool = True,
        quiet: bool = False, **option_kw) -> FitSummary:
    """Read, check, solve and write (module docstring); prints the camera and the reprojection error unless quiet.

    Args:
        input_path: the ``.npz`` / ``.json`` input; out_dir: the output folder (created).
        model_path: an SMPL-format model file (default the embedded open model).
        iters, headings, option_kw: as :func:`fit_input`; mesh_formats: of ``glb``, ``obj``, ``ply``;
        frames: also one mesh per frame of a sequence; overlay: write ``overlay.png``; quiet: print nothing.
    """
    from tqdm.auto import tqdm

    from .outputs import write_outputs

    t0 = time.perf_counter()
    bad = sorted(set(mesh_formats) - {"glb", "obj", "ply"})
    if bad:
        raise FitInputError(f"mesh formats must be among glb, obj, ply; got {bad}")
    model = BodyModel.load(model_path, dtype=torch.float64)
    inp = read_input(input_path, model.num_verts)
    say = (lambda *a: None) if quiet else print  # noqa: E731
    n = inp.uv.shape[-2]
    what = f"keypoints {inp.keypoints}" if inp.keypoints is not None else f"{n} vertices"
    unit = {"rig": "rig(s)", "sequence": "frame(s)"}.get(inp.mode, "body(ies)")
    say(f"{inp.mode}: {inp.uv.shape[0]} {unit}, {what}; {inp.camera_note}")
    progress = None if quiet else (lambda it, desc: tqdm(it, desc=desc, leave=False))
    if inp.mode == "sequence":
        say(f"solving {inp.uv.shape[0]} frames together (temporal PLIKS, one shared shape); meshes per frame with "
            f"--frames")
    try:
        fit, points = fit_input(model, inp, iters=iters, headings=headings, progress=progress, **option_kw)
    except ValueError as e:  # the solver's own checks (e.g. a body solved behind the camera)
        raise FitInputError(f"the solve failed: {e}") from None
    files = write_outputs(Path(out_dir), model, inp, fit, points, mesh_formats=tuple(mesh_formats), frames=frames,
                          overlay=overlay, progress=progress)
    res = fit.residuals[:, -1].detach().double()
    each = f"; per body {[round(float(r), 3) for r in res[:8]]}{' ...' if len(res) > 8 else ''}" if len(res) > 1 else ""
    say(f"reprojection error (RMS over the points, px): median {float(res.median()):.3f}, max {float(res.max()):.3f}"
        + each)
    say(f"wrote {len(files)} files to {out_dir}")
    return FitSummary(mode=inp.mode, camera=inp.camera_note, reprojection_px=res.tolist(),
                      files=[str(f) for f in files], seconds=time.perf_counter() - t0)


r"""Keypoints as PLIKS input: named 2D keypoints (COCO-17, the 24 SMPL joints) as rows of the same DLT system.

A joint is a fixed linear combination of the vertices, :math:`j_c = \mathcal J_c (\bar x + \mathbf B \beta)` (the
regressor's row :math:`c`), and the posed joint is its own segment's rigid transform of it,
:math:`J_c = R_c j_c + t_c` (LBS poses a joint with its parent chain only, so the blended and the one-hot linear
model agree there and no pose corrective moves it). A joint therefore enters PLIKS as one more *virtual vertex*:
template :math:`\mathcal J_c \bar x`, shape directions :math:`\mathcal J_c \mathbf B`, skinning weight one-hot on
:math:`c`, no pose blend shapes. :func:`keypoint_model` appends the 24 joints as vertices ``N .. N+23`` of a copy of
the model, so every solver (dense, structured, reprojection, temporal, multi-view) takes keypoints through
``vertex_ids`` unchanged (:func:`keypoint_ids`).

COCO-17 (:data:`COCO17_NAMES`, :func:`coco17_definition`): the 12 body points are SMPL joints (shoulders, elbows,
wrists, hips, knees, ankles: ``left_shoulder`` = joint 16 ``left_shoulder``, ..., ``left_hip`` = joint 1
``left_hip``); the 5 face points (nose, eyes, ears) are mesh vertices chosen on the rest template by a geometric
rule (:func:`face_vertices`), since the embedded open model shares no vertex numbering with SMPL. Two
approximations a user of detector keypoints should know: COCO's annotated hips sit lower and wider than SMPL's hip
joints, and COCO's ankles are the malleoli, near SMPL's ankle joints.

With keypoints only, the system has fewer image rows than unknowns (2 x 17 < 154): the pose rows
(``w_pose``: each pass's correction pulled to 0, so joints no keypoint sees keep their start), the shape prior
(``w_beta``) and the joint-consistency rows make it well posed. :func:`facing_start` gives a start that needs no
depth: every segment at one rotation, upright in the image plane, facing the camera or away by the left/right
order of the shoulders and hips, and :data:`KEYPOINT_PRESET` the weights and passes measured for it
(docs/results/keypoints.md).
"""
from __future__ import annotations

import copy
import math
import weakref
from dataclasses import replace

import torch

from .checks import BehindCameraError
from .pliks import solve
from .rotations import axis_angle_to_matrix
from .skeleton import JOINT_NAMES, MIRROR_JOINTS
from .system import PliksResult

__all__ = ["COCO17_NAMES", "COCO17_JOINTS", "KEYPOINT_PRESET", "keypoint_model", "face_vertices",
           "coco17_definition", "keypoint_ids", "project_keypoints", "facing_start", "heading_starts",
           "search_headings", "solve_keypoints", "strip_keypoints"]

#: COCO-17's keypoints in COCO's order.
COCO17_NAMES: tuple[str, ...] = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
    "right_ankle")

#: The SMPL joint (by name) of each COCO-17 body keypoint; the face keypoints are vertices (:func:`face_vertices`).
COCO17_JOINTS: dict[str, str] = {n: n for n in COCO17_NAMES[5:]}

#: The solve options measured for keypoint input (docs/results/keypoints.md), image units: the pose rows as damping,
#: the shape prior and the joint-range pose prior (:mod:`pliks_ref.pose_prior`); the default objective's passes.
KEYPOINT_PRESET: dict = {"iters": 5, "w_pose": 1.0, "w_beta": 1.0, "w_prior": 1.0}

_AUGMENTED: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def keypoint_model(model):
    r"""A copy of ``model`` with its 24 joints appended as vertices ``N .. N+23`` (module docstring).

    .. math::
        \bar x_{N+c} = \mathcal J_c \bar x, \quad \mathbf B_{N+c} = \mathcal J_c \mathbf B, \quad
        \mathcal W_{N+c} = e_c, \quad \mathbf P_{N+c} = 0

    The regressor gets 24 zero columns, so the joints (and every fit's ``joints``) are unchanged; the posed vertex
    ``N + c`` equals the posed joint ``c`` exactly, with or without pose blend shapes. Cached per model (an edited
    model's buffers are not tracked: build a new model instead of editing one in place).

    Args:
        model: :class:`~pliks_ref.body_model.BodyModel` with ``N`` vertices (any dtype, device, kid or not).

    Returns:
        a :class:`~pliks_ref.body_model.BodyModel` with ``N + 24`` vertices (the same faces).
    """
    if getattr(model, "keypoint_base", None) is not None:
        return model
    if model in _AUGMENTED:
        return _AUGMENTED[model]
    N = model.num_verts
    Jr = model.J_regressor  # [24, N]
    aug = copy.deepcopy(model)
    aug.v_template = torch.cat([model.v_template, Jr @ model.v_template])
    aug.shapedirs = torch.cat([model.shapedirs, torch.einsum("jn,ncl->jcl", Jr, model.shapedirs)])
    aug.posedirs = torch.cat([model.posedirs, model.posedirs.new_zeros(24, *model.posedirs.shape[1:])])
    aug.J_regressor = torch.cat([Jr, Jr.new_zeros(24, 24)], 1)
    aug.weights = torch.cat([model.weights, torch.eye(24, dtype=model.weights.dtype, device=model.device)])
    aug.segments = torch.cat([model.segments, torch.arange(24, device=model.device)])
    if hasattr(model, "kid_shapedir"):
        aug.kid_shapedir = torch.cat([model.kid_shapedir, Jr @ model.kid_shapedir])
    if hasattr(model, "mirror_index"):
        aug.mirror_index = torch.cat([model.mirror_index, N + torch.tensor(MIRROR_JOINTS, device=model.device)])
    aug.source = f"{model.source} + 24 joint vertices"
    aug.keypoint_base = N
    _AUGMENTED[model] = aug
    return aug


def face_vertices(model) -> dict[str, int]:
    r"""The vertices standing for COCO's nose, eyes and ears, chosen on the rest template's head segment.

    On the head segment (segment 15) of :math:`\bar x` (Y up, +Z forward, +X the body's left): the nose is the
    most forward vertex within 5 mm of the midline; an eye is the most forward vertex within 1 cm of
    :math:`(\pm 3.2\ \text{cm},\ y_{nose} + 3.5\ \text{cm})` in :math:`(x, y)`; an ear is the outermost vertex within
    2 cm of the head joint's height and 3 cm of its depth. In metres of the template, so a model of another scale
    gets the nearest such points.

    Args:
        model: :class:`~pliks_ref.body_model.BodyModel` (its first ``N`` vertices are searched).

    Returns:
        ``{"nose": i, "left_eye": i, "right_eye": i, "left_ear": i, "right_ear": i}`` vertex indices.
    """
    N = getattr(model, "keypoint_base", None) or model.num_verts
    v = model.v_template[:N].detach().double().cpu()
    head = (model.segments[:N].cpu() == JOINT_NAMES.index("head")).nonzero()[:, 0]
    vh = v[head]
    j = (model.J_regressor[:, :N].detach().double().cpu() @ v)[JOINT_NAMES.index("head")]

    def best(mask: torch.Tensor, score: torch.Tensor, what: str) -> int:
        if not bool(mask.any()):
            raise ValueError(f"face_vertices: no head vertex fits the {what} rule on this model; give the face "
                             f"keypoints' vertex ids yourself (coco17_definition(model, face=...))")
        return int(head[torch.argmax(torch.where(mask, score, torch.full_like(score, -math.inf)))])

    out = {"nose": best(vh[:, 0].abs() < 0.005, vh[:, 2], "nose")}
    y_n = float(v[out["nose"], 1])
    for side, s in (("left", 1.0), ("right", -1.0)):
        near = ((vh[:, 0] - s * 0.032).abs() < 0.01) & ((vh[:, 1] - (y_n + 0.035)).abs() < 0.01)
        out[f"{side}_eye"] = best(near, vh[:, 2], f"{side} eye")
        band = ((vh[:, 1] - j[1]).abs() < 0.02) & ((vh[:, 2] - j[2]).abs() < 0.03)
        out[f"{side}_ear"] = best(band, s * vh[:, 0], f"{side} ear")
    return out


def coco17_definition(model, face: dict[str, int] | None = None) -> list[tuple[str, str, int]]:
    """What each COCO-17 keypoint is on ``model``: ``[(name, "vertex" | "joint", index)]`` in COCO's order.

    Args:
        model: :class:`~pliks_ref.body_model.BodyModel`.
        face: optional vertex ids of the five face keypoints (default :func:`face_vertices`; for an official SMPL
            file the commonly used ids are nose 332, left eye 2800, right eye 6260, left ear 583, right ear 4071).
    """
    face = face_vertices(model) if face is None else face
    missing = [n for n in COCO17_NAMES[:5] if n not in face]
    if missing:
        raise ValueError(f"face must give the vertex ids of {list(COCO17_NAMES[:5])}; missing {missing}")
    return [(n, "vertex", int(face[n])) if n in face and n not in COCO17_JOINTS
            else (n, "joint", JOINT_NAMES.index(COCO17_JOINTS[n])) for n in COCO17_NAMES]


def keypoint_ids(model, keypoints: str | list = "coco17", face: dict[str, int] | None = None) -> torch.Tensor:
    """The ``vertex_ids`` of named keypoints in :func:`keypoint_model` ``(model)``: a joint ``c`` is ``N + c``.

    Args:
        model: the base model (``N`` vertices) or its keypoint model.
        keypoints: ``"coco17"``, ``"smpl24"`` (the 24 joints in SMPL's order), or a list of names, each a COCO-17
            name or an SMPL joint name (:data:`~pliks_ref.skeleton.JOINT_NAMES`).
        face: vertex ids of the COCO face keypoints (see :func:`coco17_definition`).

    Returns:
        ``[K]`` long tensor of vertex ids into the keypoint model.
    """
    N = getattr(model, "keypoint_base", None) or model.num_verts
    if keypoints == "smpl24":
        return torch.arange(N, N + 24)
    names = list(COCO17_NAMES) if keypoints == "coco17" else keypoints
    if isinstance(names, str) or not all(isinstance(n, str) for n in names) or not names:
        raise ValueError(f"keypoints must be 'coco17', 'smpl24' or a non-empty list of names, got {keypoints!r}")
    coco = {n: (kind, i) for n, kind, i in coco17_definition(model, face)} if any(
        n in COCO17_NAMES[:5] for n in names) else {}
    out = []
    for n in names:
        if n in JOINT_NAMES:
            out.append(N + JOINT_NAMES.index(n))
        elif n in coco:
            out.append(coco[n][1])
        else:
            raise ValueError(f"keypoints: unknown name {n!r}; use COCO-17's {list(COCO17_NAMES)} or SMPL's "
                             f"{list(JOINT_NAMES)}")
    return torch.tensor(out)


def project_keypoints(model, verts: torch.Tensor, joints: torch.Tensor, K: torch.Tensor,
                      ids: torch.Tensor) -> torch.Tensor:
    r"""Pixels of keypoints ``ids`` (of :func:`keypoint_model`) of posed bodies: :math:`u = \pi(K X)`.

    Args:
        model: the base model (``N`` vertices); verts: ``[B, N, 3]`` and joints ``[B, 24, 3]`` posed, camera frame;
        K: ``[B, 3, 3]``; ids: ``[K]`` from :func:`keypoint_ids`.

    Returns:
        ``[B, K, 2]``.
    """
    X = torch.cat([verts[:, : (getattr(model, "keypoint_base", None) or model.num_verts)], joints], 1)[:, ids]
    p = X @ K.transpose(-1, -2)
    return p[..., :2] / p[..., 2:]


def facing_start(uv: torch.Tensor, names: list[str] | tuple[str, ...] = COCO17_NAMES,
                 w: torch.Tensor | None = None) -> torch.Tensor:
    r"""World rotations to start PLIKS from 2D keypoints alone: one rotation for all 24 segments, the rest pose.

    The body stands upright in the image plane, rolled so that its up direction is the image direction from the
    hips' midpoint to the shoulders' midpoint, facing the camera when its left shoulder and hip lie right of its
    right ones in the image (:math:`R = R_z(\phi)\,\mathrm{diag}(1, -1, -1)`: the model's Y up to the image's up,
    +Z to the camera), else facing away (:math:`R_z(\phi)\,\mathrm{diag}(-1, -1, 1)`).

    Args:
        uv: ``[B, K, 2]`` keypoint pixels in the order of ``names``.
        names: their names; needs ``left_/right_shoulder`` and ``left_/right_hip`` (COCO-17 or SMPL names).
        w: ``[B, K]`` confidences; a point with ``w = 0`` is not used (a missing side falls back to the other pair).

    Returns:
        ``[B, 24, 3, 3]`` world rotations (``R_init`` of :func:`pliks_ref.pliks.solve`).
    """
    need = ("left_shoulder", "right_shoulder", "left_hip", "right_hip")
    missing = [n for n in need if n not in names]
    if missing:
        raise ValueError(f"facing_start needs the keypoints {list(need)}; names lacks {missing}")
    dt = uv.dtype if uv.dtype.is_floating_point else torch.float64
    uv = uv.to(dt)
    ww = torch.ones(uv.shape[:2], dtype=dt, device=uv.device) if w is None else (w.to(dt) > 0).to(dt)
    p = {n: uv[:, names.index(n)] for n in need}
    q = {n: ww[:, names.index(n)] for n in need}
    sh = (p["left_shoulder"] * q["left_shoulder"][:, None] + p["right_shoulder"] * q["right_shoulder"][:, None]) / (
        q["left_shoulder"] + q["right_shoulder"]).clamp_min(1e-12)[:, None]
    hp = (p["left_hip"] * q["left_hip"][:, None] + p["right_hip"] * q["right_hip"][:, None]) / (
        q["left_hip"] + q["right_hip"]).clamp_min(1e-12)[:, None]
    up = sh - hp  # image direction of the body's up; upright = (0, -1)
    phi = torch.atan2(up[:, 0], -up[:, 1])  # roll about the camera's z (x right, y down)
    across = (q["left_shoulder"] * q["right_shoulder"] * (p["left_shoulder"][:, 0] - p["right_shoulder"][:, 0])
              + q["left_hip"] * q["right_hip"] * (p["left_hip"][:, 0] - p["right_hip"][:, 0]))
    c, s = torch.cos(phi), torch.sin(phi)
    Rz = torch.zeros(uv.shape[0], 3, 3, dtype=dt, device=uv.device)
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    facing = torch.tensor([1.0, -1.0, -1.0], dtype=dt, device=uv.device)
    away = torch.tensor([-1.0, -1.0, 1.0], dtype=dt, device=uv.device)
    D = torch.where((across >= 0)[:, None], facing, away)
    R = Rz * D[:, None, :]  # Rz @ diag(D)
    return R[:, None].expand(-1, 24, 3, 3).contiguous()


def strip_keypoints(model, result):
    """A fit on :func:`keypoint_model` with its ``verts`` cut back to the base model's ``N`` (other fields as is)."""
    N = getattr(model, "keypoint_base", None) or model.num_verts
    result.verts = result.verts[:, :N]
    return result


def heading_starts(R_init: torch.Tensor, headings: int) -> torch.Tensor:
    r"""``headings`` starts per body: the body of ``R_init`` turned about its own up axis (the root's Y).

    .. math::
        R_{bkj} = R_{b0}\, R_y(2\pi k / H)\, R_{b0}^\top R_{bj}, \quad k = 0 .. H-1

    Args:
        R_init: ``[B, 24, 3, 3]`` world rotations (or ``[B, 3, 3]``: one for every segment, the rest pose);
            headings: H >= 1.

    Returns:
        ``[B H, 24, 3, 3]``, body-major (rows ``b H .. b H + H - 1`` are body ``b``'s).
    """
    R = R_init[:, None].expand(-1, 24, 3, 3) if R_init.dim() == 3 else R_init
    B, dt = R.shape[0], R.dtype
    h = torch.arange(headings, dtype=dt, device=R.device) * (2 * math.pi / headings)
    z = torch.zeros_like(h)
    Ry = axis_angle_to_matrix(torch.stack([z, h, z], -1))  # [H, 3, 3]
    R0 = R[:, None, :1]  # [B, 1, 1, 3, 3]
    turn = R0 @ Ry[None, :, None] @ R0.transpose(-1, -2)  # [B, H, 1, 3, 3]
    return (turn @ R[:, None]).reshape(B * headings, 24, 3, 3)


def search_headings(model, uv: torch.Tensor, K: torch.Tensor, R_start: torch.Tensor, *, w: torch.Tensor | None = None,
                    vertex_ids: torch.Tensor | None = None, headings: int = 8, select_iters: int = 1, iters: int = 5,
                    return_start: bool = False, **option_kw):
    r"""``iters`` passes of :func:`pliks_ref.pliks.solve` from the best of ``headings`` turns of a start.

    1. :func:`heading_starts`: ``R_start`` turned to H headings about the body's up axis (H = 1: as given);
    2. ``select_iters`` passes from every heading; each body keeps the one with the smallest reprojection residual
       (a start whose body swings behind the camera drops out);
    3. the remaining ``iters - select_iters`` passes from there (should those take a body behind the camera, it
       starts again from its next-best heading).

    Args:
        model: the model the points belong to (:func:`keypoint_model` for keypoints); uv: ``[B, n, 2]``;
        K: ``[B, 3, 3]``; R_start: ``[B, 24, 3, 3]`` (or ``[B, 3, 3]``: every segment, the rest pose);
        w: ``[B, n]`` or None; vertex_ids: ``[n]`` or None; headings: H >= 1; select_iters: in ``[1, iters]``;
        return_start: also return the chosen start ``[B, 24, 3, 3]``; **option_kw: ``solve``'s options.

    Returns:
        :class:`~pliks_ref.system.PliksResult` (``residuals`` of the passes after the choice, the choice's own when
        none is left); with ``return_start``, ``(result, start)``.
    """
    if isinstance(headings, bool) or not isinstance(headings, int) or headings < 1:
        raise ValueError(f"headings must be an int >= 1, got {headings!r}")
    if isinstance(iters, bool) or not isinstance(iters, int) or not 1 <= select_iters <= iters:
        raise ValueError(f"select_iters must be in [1, iters={iters}], got {select_iters}")
    B, H = uv.shape[0], headings
    starts = heading_starts(R_start, H).to(uv.dtype)  # [B H, 24, 3, 3]
    rep = (lambda x: None if x is None else x.repeat_interleave(H, 0))  # noqa: E731
    rows = _solve_rows(model, rep(uv), rep(K), starts, rep(w), None, vertex_ids, select_iters,
                       option_kw | {"check_front": False})  # a start that swings behind the camera loses the choice
    res = torch.full((B * H,), torch.inf, dtype=uv.dtype, device=uv.device)
    for r, f in rows.items():
        if f is not None and torch.isfinite(f.residuals[0, -1]):
            res[r] = f.residuals[0, -1]
    order = res.reshape(B, H).argsort(1)  # each body's headings, best first
    best = [b * H + int(order[b, 0]) for b in range(B)]
    if any(rows[r] is None for r in best):
        bad = [b for b, r in enumerate(best) if rows[r] is None]
        raise BehindCameraError(bad, f"bodies {bad}: every one of the {H} starting headings ends with vertices behind "
                                     f"the camera; check uv and K")
    rank, final, pending = [0] * B, {}, list(range(B))
    while pending and iters > select_iters:  # the remaining passes; a heading that fails gives way to the next
        sel = torch.tensor(pending, device=uv.device)
        first = PliksResult.cat([rows[b * H + int(order[b, rank[b]])] for b in pending])
        outs = _solve_rows(model, uv[sel], K[sel], first.R_world, None if w is None else w[sel], first.betas,
                           vertex_ids, iters - select_iters, option_kw)
        retry = []
        for i, b in enumerate(pending):
            nxt = b * H + int(order[b, min(rank[b] + 1, H - 1)])
            if outs[i] is not None:
                final[b] = outs[i]
            elif rank[b] + 1 < H and rows[nxt] is not None:
                rank[b] += 1
                retry.append(b)
            else:  # no heading survives the remaining passes: the best selection fit, its residual carried on
                f = rows[best[b]]
                rank[b] = 0
                final[b] = replace(f, residuals=f.residuals[:, -1:].expand(1, iters - select_iters))
        pending = retry
    fit = PliksResult.cat([final[b] for b in range(B)] if iters > select_iters else [rows[r] for r in best])
    start = starts[torch.tensor([b * H + int(order[b, rank[b]]) for b in range(B)], device=uv.device)]
    return (fit, start) if return_start else fit


def _solve_rows(model, uv, K, R, w, betas, vertex_ids, iters, options: dict) -> dict:
    """``{row: one-body PliksResult, or None where the row's body went behind the camera}`` of a batch solve; the
    failing rows are dropped and the rest solved again (the solver names the rows it could not carry)."""
    alive = list(range(uv.shape[0]))
    out = {}
    while alive:
        sel = torch.tensor(alive, device=uv.device)
        cut = (lambda x: None if x is None else x[sel])  # noqa: E731
        try:
            fit = solve(model, uv[sel], K[sel], R[sel], cut(w), cut(betas), vertex_ids=vertex_ids, iters=iters,
                        **options)
        except BehindCameraError as e:
            for i in sorted(e.batch, reverse=True):
                out[alive.pop(i)] = None
            continue
        for i, r in enumerate(alive):
            out[r] = fit.take(slice(i, i + 1))
        break
    return out


def solve_keypoints(model, uv: torch.Tensor, K: torch.Tensor, *, keypoints: str | list = "coco17",
                    w: torch.Tensor | None = None, R_init: torch.Tensor | None = None, headings: int = 8,
                    select_iters: int = 1, face: dict[str, int] | None = None, return_start: bool = False,
                    **option_kw):
    r"""PLIKS from 2D keypoints alone: :func:`facing_start` (or ``R_init``), then :func:`search_headings`.

    The start needs no depth; 8 headings for ``select_iters`` pass(es), the best kept, then the remaining passes, on
    :func:`keypoint_model`, with the options of :data:`KEYPOINT_PRESET` unless overridden (any
    :class:`~pliks_ref.system.SolveOptions` field, ``iters`` included).

    Args:
        model: the base :class:`~pliks_ref.body_model.BodyModel` (``N`` vertices).
        uv: ``[B, K, 2]`` keypoint pixels in the image of ``K``; K: ``[B, 3, 3]`` (or one ``[3, 3]``).
        keypoints: their names, as :func:`keypoint_ids` (``"coco17"``, ``"smpl24"`` or a list).
        w: ``[B, K]`` confidences (0 = not detected).
        R_init: ``[B, 24, 3, 3]`` start rotations (default :func:`facing_start`; needs both shoulders and hips).
        headings, select_iters, return_start: as :func:`search_headings`.
        face: the face keypoints' vertex ids (:func:`coco17_definition`).
        **option_kw: :class:`~pliks_ref.system.SolveOptions` fields.

    Returns:
        :class:`~pliks_ref.system.PliksResult` with ``verts [B, N, 3]`` of the base model; with ``return_start``,
        ``(result, start)``.
    """
    opts = {**KEYPOINT_PRESET, **option_kw}
    iters = opts.pop("iters")
    ids = keypoint_ids(model, keypoints, face)
    if not isinstance(uv, torch.Tensor) or uv.dim() != 3 or uv.shape[1:] != (len(ids), 2):
        raise ValueError(f"uv must have shape [B, {len(ids)}, 2] (B bodies, the {len(ids)} keypoints), got "
                         f"{list(getattr(uv, 'shape', [])) or type(uv).__name__}")
    if isinstance(K, torch.Tensor) and K.shape == (3, 3):
        K = K.expand(uv.shape[0], 3, 3)
    names = (list(COCO17_NAMES) if keypoints == "coco17" else list(JOINT_NAMES) if keypoints == "smpl24"
             else list(keypoints))
    R0 = facing_start(uv, names, w) if R_init is None else R_init
    out = search_headings(keypoint_model(model), uv, K, R0, w=w, vertex_ids=ids, headings=headings,
                          select_iters=select_iters, iters=iters, return_start=return_start, **opts)
    fit = strip_keypoints(model, out[0] if return_start else out)
    return (fit, out[1]) if return_start else fit

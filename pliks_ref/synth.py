r"""Seeded synthetic test scenes: bodies under full-image perspective cameras, with crops.

A scene places a posed, shaped body in front of a pinhole camera (OpenCV frame: x right, y down,
z forward), somewhere in the image (off-centre by default), at a given depth, and keeps
everything an experiment needs as ground truth: the parameters, the mesh and joints in the
camera frame, the per-joint world rotations, the full-image intrinsics ``K``, the person's
bounding box and the crop intrinsics :math:`\hat K` (paper Sec. 3.2), and the exact 2D vertex
projections in both the full image and the crop.

Presets (``make_scenes(..., preset=...)``):

* ``"narrow"`` — 3DPW-like: 1920x1080 portrait/landscape video frames, horizontal FOV ≈ 50°,
  subject near the centre, depth 2–6 m;
* ``"wide"`` — MPI-INF-3DHP-like: horizontal FOV 66–90°, 2048x2048, depth 2.5–6 m;
* ``"agora"`` — AGORA-like: 1280x720 frames, FOV 60–90°, people off-centre, depth 2–8 m.

The body's model frame (Y up, +Z forward) is turned to face the camera by :math:`R_x(\pi)`
(model up → image up, model forward → towards the camera), then by the sampled root rotation.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, fields

import torch

from .camera import crop_intrinsics, intrinsics_from_fov, project
from .poses import named_poses, sample_poses
from .rotations import axis_angle_to_matrix, matrix_to_axis_angle

__all__ = ["Scenes", "Sequence", "PRESETS", "make_scenes", "make_sequence", "face_camera", "synthetic_pose_correctives"]

PRESETS = {
    "narrow": dict(image_size=(1920, 1080), fov_deg=(48.0, 52.0), depth=(2.0, 6.0), centre_spread=0.15),
    "wide": dict(image_size=(2048, 2048), fov_deg=(66.0, 90.0), depth=(2.5, 6.0), centre_spread=0.5),
    "agora": dict(image_size=(1280, 720), fov_deg=(60.0, 90.0), depth=(2.0, 8.0), centre_spread=0.8),
}


@dataclass
class Scenes:
    """A batch of synthetic scenes (all tensors share dtype; B scenes).

    Attributes:
        betas: ``[B, nb]``; pose: ``[B, 24, 3]`` relative axis-angle (root = camera-frame orientation);
        transl: ``[B, 3]``; verts: ``[B, N, 3]`` and joints ``[B, 24, 3]`` in the camera frame (metres);
        R_world: ``[B, 24, 3, 3]`` per-joint world (camera-frame) rotations; t_joint: ``[B, 24, 3]``
        per-joint translations of the skinning transforms;
        K: ``[B, 3, 3]`` full-image intrinsics; image_size: (W, H);
        bbox_center: ``[B, 2]``, bbox_size: ``[B]`` (square box, pixels, full image);
        K_crop: ``[B, 3, 3]`` crop intrinsics for ``crop_size``; uv: ``[B, N, 2]`` projections in the
        crop; uv_full: ``[B, N, 2]`` in the full image; crop_size: int.
    """

    betas: torch.Tensor
    pose: torch.Tensor
    transl: torch.Tensor
    verts: torch.Tensor
    joints: torch.Tensor
    R_world: torch.Tensor
    t_joint: torch.Tensor
    K: torch.Tensor
    bbox_center: torch.Tensor
    bbox_size: torch.Tensor
    K_crop: torch.Tensor
    uv: torch.Tensor
    uv_full: torch.Tensor
    image_size: tuple[int, int]
    crop_size: int

    def __len__(self) -> int:
        return self.betas.shape[0]

    def to(self, device) -> "Scenes":
        """The same scenes with every tensor on ``device`` (a new :class:`Scenes`; this one is unchanged)."""
        vals = {f.name: getattr(self, f.name) for f in fields(self)}
        return Scenes(**{k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in vals.items()})

    def subset(self, idx) -> "Scenes":
        """Scenes ``idx`` (a slice or index tensor) as a new :class:`Scenes`."""
        vals = {f.name: getattr(self, f.name) for f in fields(self)}
        return Scenes(**{k: (v[idx] if isinstance(v, torch.Tensor) else v) for k, v in vals.items()})


def face_camera(pose: torch.Tensor) -> torch.Tensor:
    r"""Turn model-frame poses to face an OpenCV camera: root :math:`\leftarrow R_x(\pi)\,R_{root}`.

    Args:
        pose: ``[B, 24, 3]`` axis-angle poses (model frame, Y up).

    Returns:
        ``[B, 24, 3]`` with the root rotation composed with :math:`R_x(\pi)` (y down, facing -z).
    """
    flip = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))
    out = pose.clone().double()
    out[:, 0] = matrix_to_axis_angle(flip @ axis_angle_to_matrix(out[:, 0]))
    return out.to(pose.dtype)


def make_scenes(model, n: int, seed: int = 0, preset: str = "agora", poses: torch.Tensor | str = "sampler",
                spread: float = 0.5, betas: torch.Tensor | None = None, beta_std: float = 1.0,
                crop_size: int = 224, bbox_scale: float = 1.2, image_size: tuple[int, int] | None = None,
                fov_deg: tuple[float, float] | None = None, depth: tuple[float, float] | None = None,
                centre_spread: float | None = None, pose_blendshapes: bool = False,
                max_heading: float = math.pi) -> Scenes:
    r"""Generate ``n`` seeded scenes of ``model`` (see the module docstring for the presets).

    Each scene: betas :math:`\sim \mathcal{N}(0, \sigma^2 I)` (or given), a pose (the joint-limited
    sampler with an upright random heading, the named poses cycled, or a given ``[n, 24, 3]``
    tensor), a camera with a random FOV from the preset range, the pelvis at a random depth and
    image position (a fraction ``centre_spread`` of the half-image from the centre, re-drawn
    until the whole body is inside the image), then a square box ``bbox_scale`` times the
    tight box of the projected vertices and its crop intrinsics for a ``crop_size`` crop.

    Args:
        model: a :class:`~pliks_ref.BodyModel` (any dtype; scenes are computed in float64 and
            returned in the model's dtype).
        n: number of scenes.
        seed: RNG seed (same seed, same scenes).
        preset: ``"narrow"``, ``"wide"`` or ``"agora"``; explicit keyword values override it.
        poses: ``"sampler"``, ``"named"`` or a ``[n, 24, 3]`` tensor of model-frame poses.
        spread: sampler spread (see :func:`pliks_ref.poses.sample_poses`).
        max_heading: the sampler's heading half-range, radians (π: every direction; see
            :func:`pliks_ref.poses.sample_poses`).
        betas: optional ``[n, nb]`` shapes; else drawn with std ``beta_std`` (kid direction, if the
            model has one, drawn uniform in [0, 1] only when ``beta_std > 0`` and ``model.kid``).
        pose_blendshapes: pose the ground truth with pose correctives (False: the simplified model
            PLIKS inverts exactly).

    Returns:
        :class:`Scenes`.
    """
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {list(PRESETS)}, got {preset!r}")
    cfg = dict(PRESETS[preset])
    for key, val in (("image_size", image_size), ("fov_deg", fov_deg), ("depth", depth),
                     ("centre_spread", centre_spread)):
        if val is not None:
            cfg[key] = val
    W, H = cfg["image_size"]
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    nb = model.num_betas
    if betas is None:
        betas = torch.randn(n, nb, generator=g, dtype=f64) * beta_std
        if model.kid:
            betas[:, -1] = torch.rand(n, generator=g, dtype=f64) if beta_std > 0 else 0.0
    betas = betas.to(f64)
    if isinstance(poses, str):
        if poses == "sampler":
            pose = sample_poses(n, seed=seed + 1, spread=spread, root="upright", dtype=f64, max_heading=max_heading)
        elif poses == "named":
            allp = named_poses(dtype=f64)
            pose = allp[torch.arange(n) % allp.shape[0]]
            heading = (torch.rand(n, generator=g, dtype=f64) * 2 - 1) * math.pi
            Ry = axis_angle_to_matrix(torch.stack([torch.zeros_like(heading), heading, torch.zeros_like(heading)], -1))
            pose[:, 0] = matrix_to_axis_angle(Ry @ axis_angle_to_matrix(pose[:, 0]))
        else:
            raise ValueError(f"poses must be 'sampler', 'named' or a [n, 24, 3] tensor, got {poses!r}")
    else:
        if poses.shape != (n, 24, 3):
            raise ValueError(f"poses must have shape [{n}, 24, 3], got {list(poses.shape)}")
        pose = poses.to(f64)
    pose = face_camera(pose)
    fov = torch.empty(n, dtype=f64).uniform_(math.radians(cfg["fov_deg"][0]), math.radians(cfg["fov_deg"][1]),
                                             generator=g)
    K = torch.stack([intrinsics_from_fov(W, H, float(a)) for a in fov])  # [n, 3, 3]

    m64 = copy.deepcopy(model).double() if model.dtype != f64 else model  # never convert the caller's model
    rest = m64(betas=betas.to(m64.dtype), pose=pose.to(m64.dtype))
    transl = torch.zeros(n, 3, dtype=f64)
    todo = torch.ones(n, dtype=torch.bool)
    for _ in range(50):  # re-draw positions until the body is inside the image
        k = int(todo.sum())
        if k == 0:
            break
        z = torch.empty(k, dtype=f64).uniform_(*cfg["depth"], generator=g)
        uv = (torch.rand(k, 2, generator=g, dtype=f64) * 2 - 1) * cfg["centre_spread"] * 0.5 \
            * torch.tensor([W, H], dtype=f64) + torch.tensor([W / 2, H / 2], dtype=f64)
        Kk = K[todo]
        ray = torch.linalg.solve(Kk, torch.cat([uv, torch.ones(k, 1, dtype=f64)], -1)[..., None])[..., 0]  # [k, 3]
        root = ray / ray[:, 2:3] * z[:, None]
        transl[todo] = root - rest.joints[todo, 0]
        v = rest.verts[todo] + transl[todo, None]
        p = project(v, Kk)
        ok = (v[..., 2] > 0.1).all(-1) & (p[..., 0] >= 0).all(-1) & (p[..., 0] <= W).all(-1) \
            & (p[..., 1] >= 0).all(-1) & (p[..., 1] <= H).all(-1)
        idx = todo.nonzero()[:, 0]
        todo[idx[ok]] = False
    if todo.any():
        raise RuntimeError(f"could not place {int(todo.sum())} bodies inside the {W}x{H} image; "
                           f"widen 'depth' or reduce 'centre_spread'")
    out = m64(betas=betas.to(m64.dtype), pose=pose.to(m64.dtype), transl=transl, pose_blendshapes=pose_blendshapes)
    uv_full = project(out.verts, K)
    lo, hi = uv_full.amin(1), uv_full.amax(1)
    center = (lo + hi) / 2
    size = (hi - lo).amax(-1) * bbox_scale
    K_crop = crop_intrinsics(K, center, size, crop_size)
    uv = project(out.verts, K_crop)
    dt = model.dtype
    return Scenes(betas=betas.to(dt), pose=pose.to(dt), transl=transl.to(dt), verts=out.verts.to(dt),
                  joints=out.joints.to(dt), R_world=out.T[..., :3, :3].to(dt), t_joint=out.T[..., :3, 3].to(dt),
                  K=K.to(dt), bbox_center=center.to(dt), bbox_size=size.to(dt), K_crop=K_crop.to(dt), uv=uv.to(dt),
                  uv_full=uv_full.to(dt), image_size=(W, H), crop_size=crop_size)


def synthetic_pose_correctives(model, mean_mm: float = 4.0, seed: int = 0, n_calib: int = 256) -> torch.Tensor:
    r"""A *synthetic* pose-corrective field ``posedirs [N, 3, 207]`` of SMPL-like size, for a model that has none.

    The open model ships ``posedirs = 0``, so the pose blend shapes :math:`B_P(\theta) = \mathcal P\,
    \mathrm{vec}(R_{1..23} - I)` that the paper's linear model (Eq. 6) leaves out are invisible. This field
    stands in for SMPL's (which cannot be shipped): feature :math:`p = 9(j - 1) + m` of joint :math:`j`
    moves vertex :math:`i` along its rest normal :math:`n_i`,

    .. math::
        \mathcal P_{i,:,p} = s\, c_{jm}\, g_{ij}\, n_i, \qquad g_{ij} = 4\mathcal W_{ij}(1 - \mathcal W_{ij}) + 0.3\,\mathcal W_{ij},
        \qquad c_{jm} \sim \mathcal N(0, 1),

    largest on the blended vertices around joint :math:`j` (where SMPL's correctives are), and the scale
    :math:`s` is set so that over ``n_calib`` poses of :func:`pliks_ref.poses.sample_poses` (spread 0.5,
    the scenes' default) the mean corrective displacement is ``mean_mm``. It is not SMPL's field: only its
    support and size are SMPL-like. Use it as ``model.posedirs.copy_(field)`` on a copy of the model.

    Args:
        model: body model (its weights, template and faces are used).
        mean_mm: mean displacement :math:`\|B_P\|` over vertices and calibration poses (mm), > 0.
        seed: seed of the coefficients :math:`c` and the calibration poses.
        n_calib: calibration poses.

    Returns:
        ``[N, 3, 207]`` in the model's dtype and device.
    """
    from .lbs import pose_features
    from .mesh import vertex_normals

    if not mean_mm > 0:
        raise ValueError(f"mean_mm must be > 0 (millimetres), got {mean_mm}")
    W, v, f = model.weights.double().cpu(), model.v_template.double().cpu(), model.faces.cpu()
    n = torch.from_numpy(vertex_normals(v.numpy(), f.numpy()))  # [N, 3] area-weighted unit normals
    g = 4 * W[:, 1:] * (1 - W[:, 1:]) + 0.3 * W[:, 1:]  # [N, 23] support around each non-root joint
    gen = torch.Generator().manual_seed(seed)
    c = torch.randn(23, 9, generator=gen, dtype=torch.float64)  # [23, 9]
    field = torch.einsum("nj,jm,nk->nkjm", g, c, n).reshape(len(v), 3, 207)  # [N, 3, 207]
    pose = sample_poses(n_calib, seed=seed, spread=0.5, dtype=torch.float64)  # [n_calib, 24, 3]
    feat = pose_features(axis_angle_to_matrix(pose))  # [n_calib, 207]
    mean = torch.einsum("bp,nkp->bnk", feat, field).norm(dim=-1).mean()  # metres at s = 1
    return (field * (mean_mm / 1000 / mean)).to(model.posedirs.dtype).to(model.posedirs.device)


@dataclass
class Sequence:
    """A synthetic video of one person (``T`` frames, one shape), seen by one camera (fixed or moving).

    Attributes:
        betas: ``[nb]``; pose: ``[T, 24, 3]`` relative axis-angle (root in the frame's camera frame);
        transl: ``[T, 3]``; verts: ``[T, N, 3]`` and joints ``[T, 24, 3]`` in each frame's camera frame;
        R_world: ``[T, 24, 3, 3]`` per-joint camera-frame rotations; K: ``[T, 3, 3]`` full-image
        intrinsics; uv: ``[T, N, 2]`` exact projections (full image, pixels); R_cam ``[T, 3, 3]``,
        t_cam ``[T, 3]``: frame f's camera from frame 0's (:math:`X_f = R_{cam,f} X_0 + t_{cam,f}`);
        image_size: (W, H); fps.
    """

    betas: torch.Tensor
    pose: torch.Tensor
    transl: torch.Tensor
    verts: torch.Tensor
    joints: torch.Tensor
    R_world: torch.Tensor
    K: torch.Tensor
    uv: torch.Tensor
    R_cam: torch.Tensor
    t_cam: torch.Tensor
    image_size: tuple[int, int]
    fps: float

    def __len__(self) -> int:
        return self.pose.shape[0]


def make_sequence(model, T: int = 60, seed: int = 0, preset: str = "agora", key_every: int = 30,
                  spread: float = 0.3, turn: float = 0.5, walk=(0.4, 0.0, 0.3), moving_camera: bool = False,
                  fps: float = 30.0) -> Sequence:
    r"""A seeded smooth motion between sampled key poses, as a video at ``fps`` (the temporal solver's test sequences).

    Key poses every ``key_every`` frames (:func:`make_scenes`'s sampler with ``spread``; the first key's
    camera and placement), joint axis-angles interpolated between consecutive keys with the smoothstep
    :math:`a(s) = 3s^2 - 2s^3` (zero velocity at each key; the joint limits are boxes, so every frame stays
    within them); the body turns by up to ``turn`` rad about the vertical between keys and walks by ``walk``
    (metres, camera frame) over the sequence. ``moving_camera``: the camera orbits the first pelvis position
    by 0.4 rad over the sequence (a smooth pan), so the camera-frame motion differs from the world one.

    Args:
        model: body model; T: frames (>= 2); seed; preset: :data:`PRESETS` name; key_every: frames between keys;
        spread: the pose sampler's spread; turn: heading change between keys (rad, uniform in [-turn, turn]);
        walk: total root displacement ``(x, y, z)``; moving_camera: orbit the camera; fps: frame rate.

    Returns:
        :class:`Sequence` in the model's dtype.
    """
    if not isinstance(T, int) or T < 2:
        raise ValueError(f"T must be an int >= 2 (frames), got {T!r}")
    if not isinstance(key_every, int) or key_every < 1:
        raise ValueError(f"key_every must be a positive int (frames), got {key_every!r}")
    f64 = torch.float64
    n_keys = (T - 1 + key_every - 1) // key_every + 1
    keys = make_scenes(model, n_keys, seed=seed, preset=preset, spread=spread)
    g = torch.Generator().manual_seed(seed + 1)
    kp = keys.pose.to(f64).clone()  # [n_keys, 24, 3]
    yaw = torch.cat([torch.zeros(1, dtype=f64), (torch.rand(n_keys - 1, generator=g, dtype=f64) * 2 - 1) * turn])
    Ry = axis_angle_to_matrix(torch.stack([torch.zeros_like(yaw), yaw.cumsum(0), torch.zeros_like(yaw)], -1))
    kp[:, 0] = matrix_to_axis_angle(Ry @ axis_angle_to_matrix(kp[:1, 0]))  # key 0's root, turned about camera y
    f = torch.arange(T, dtype=f64)
    k0 = (f // key_every).long().clamp(max=n_keys - 2)
    s = (f - k0 * key_every) / key_every
    a = (3 * s ** 2 - 2 * s ** 3)[:, None, None]  # [T, 1, 1]
    pose = (1 - a) * kp[k0] + a * kp[k0 + 1]  # [T, 24, 3]
    u = f / max(T - 1, 1)
    transl = keys.transl[0].to(f64) + (3 * u ** 2 - 2 * u ** 3)[:, None] * torch.as_tensor(walk, dtype=f64)
    m64 = copy.deepcopy(model).double() if model.dtype != f64 else model
    betas = keys.betas[0].to(f64)
    out = m64(betas=betas.expand(T, -1), pose=pose, transl=transl)
    R_cam = torch.eye(3, dtype=f64).expand(T, 3, 3).clone()
    t_cam = torch.zeros(T, 3, dtype=f64)
    verts, joints, R = out.verts, out.joints, out.T[..., :3, :3]
    if moving_camera:  # X_f = R_f (X_0 - c) + c: an orbit about the first pelvis position c
        c = joints[0, 0]
        R_cam = axis_angle_to_matrix(torch.stack([torch.zeros_like(u), 0.4 * u, torch.zeros_like(u)], -1))
        t_cam = c - (R_cam @ c[:, None])[..., 0]
        verts = verts @ R_cam.transpose(1, 2) + t_cam[:, None]
        joints = joints @ R_cam.transpose(1, 2) + t_cam[:, None]
        R = R_cam[:, None] @ R
        pose = pose.clone()
        pose[:, 0] = matrix_to_axis_angle(R[:, 0])
        transl = joints[:, 0] - m64(betas=betas[None]).joints[0, 0]  # the root joint sits at transl + j_0 (rest)
    K = keys.K[0].to(f64).expand(T, 3, 3).clone()
    dt = model.dtype
    return Sequence(betas=betas.to(dt), pose=pose.to(dt), transl=transl.to(dt), verts=verts.to(dt),
                    joints=joints.to(dt), R_world=R.to(dt), K=K.to(dt), uv=project(verts, K).to(dt),
                    R_cam=R_cam.to(dt), t_cam=t_cam.to(dt), image_size=keys.image_size, fps=fps)

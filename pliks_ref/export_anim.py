r"""Skeletal motion of a fit for animation tools: BVH files and skinned, animated glTF 2.0 binaries (GLB).

.. code-block:: python

    from pliks_ref.export_anim import save_bvh, save_animated_glb
    seq = temporal.solve(model, uv, K, R0)              # a TemporalResult: T frames, one shape
    save_bvh("fit.bvh", model, seq, fps=30)             # pose, betas, transl taken from the result
    save_animated_glb("fit.glb", model, seq, fps=30)

The skeleton is the fitted shape's rest skeleton, ``model(betas).joints_rest``, in the model frame (Y up, the body
facing +Z: the T-pose stands upright in Y-up tools); every joint frame is aligned with it at rest, so joint
``k``'s channel rotation is exactly SMPL's relative rotation :math:`R_k = \exp([\omega_k]_\times)`. The output
``frame`` (:func:`pliks_ref.export.frame_matrix`, :math:`F`) enters through the root alone: root rotation
:math:`F R_0` and root position :math:`F (J_0 + \mathrm{transl})` (the posed pelvis), so every posed joint is
:math:`F\,` ``model(betas, pose, transl).joints``. Units are metres.

The glTF mesh is the shaped rest mesh ``v_shaped`` skinned by the model's blend weights cut to the 4 largest
per vertex (renormalised), without pose blend shapes: vertices with at most 4 influences follow the simplified
SMPL exactly, the joints follow it for every vertex.
"""
from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np
import torch

from .export import frame_matrix
from .mesh import as_numpy, vertex_normals
from .rotations import axis_angle_to_matrix, matrix_to_quaternion

__all__ = ["EULER_ORDERS", "matrix_to_euler", "save_bvh", "save_animated_glb"]

#: The Tait-Bryan orders :func:`matrix_to_euler` and :func:`save_bvh` accept.
EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_LEAF_STUB = 0.5  # End Site offset: this fraction of the leaf joint's own offset, along it


def matrix_to_euler(R, order: str = "ZXY") -> np.ndarray:
    r"""Rotation matrices to Euler angles of a Tait-Bryan ``order`` (radians), exact up to rounding.

    ``order = "ijk"`` means :math:`R = R_i(a)\, R_j(b)\, R_k(c)` (BVH's convention: the channels compose in
    the order written). With :math:`s = +1` for a cyclic order (XYZ, YZX, ZXY) and :math:`-1` otherwise:

    .. math::
        b = \operatorname{atan2}(s R_{ik}, \sqrt{R_{ii}^2 + R_{ij}^2}), \quad
        a = \operatorname{atan2}(-s R_{jk}, R_{kk}), \quad c = \operatorname{atan2}(-s R_{ij}, R_{ii})

    and at gimbal lock (:math:`\cos b = 0`) :math:`c = 0`, :math:`a = \operatorname{atan2}(s R_{kj}, R_{jj})`.

    Args:
        R: ``[..., 3, 3]`` rotation matrices (torch or numpy).
        order: one of :data:`EULER_ORDERS`.

    Returns:
        ``[..., 3]`` float64 angles ``(a, b, c)``, in the order of ``order``'s letters.
    """
    if order not in EULER_ORDERS:
        raise ValueError(f"order must be one of {list(EULER_ORDERS)}, got {order!r}")
    R = as_numpy(R)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R must have shape [..., 3, 3], got {list(R.shape)}")
    i, j, k = ("XYZ".index(c) for c in order)
    s = 1.0 if (j - i) % 3 == 1 else -1.0
    cb = np.hypot(R[..., i, i], R[..., i, j])
    b = np.arctan2(s * R[..., i, k], cb)
    lock = cb < 1e-12
    a = np.where(lock, np.arctan2(s * R[..., k, j], R[..., j, j]), np.arctan2(-s * R[..., j, k], R[..., k, k]))
    c = np.where(lock, 0.0, np.arctan2(-s * R[..., i, j], R[..., i, i]))
    return np.stack([a, b, c], axis=-1)


def _motion(model, pose, betas, transl, frame: str) -> dict:
    """Validated motion: ``R [T, 24, 3, 3]`` (root with F), ``root [T, 3]``, rest ``joints_rest [24, 3]``, ...

    ``pose`` may be a result (``PliksResult`` / ``TemporalResult``): its ``pose``, ``betas`` (or the shared
    ``beta``) and ``transl`` are used where ``betas`` / ``transl`` are None.
    """
    if hasattr(pose, "pose") and hasattr(pose, "transl"):
        res, pose = pose, pose.pose
        if betas is None:
            betas = res.beta if getattr(res, "beta", None) is not None else res.betas
        if transl is None:
            transl = res.transl
    P = as_numpy(pose)
    if P.ndim != 3 or P.shape[1:] != (24, 3) or P.shape[0] < 1:
        raise ValueError(f"pose must have shape [T, 24, 3] with T >= 1, got {list(P.shape)}")
    T, nb = P.shape[0], model.num_betas
    if betas is None:
        raise ValueError(f"betas must have shape [{nb}] or [T, {nb}], got None")
    b = as_numpy(betas)
    if b.ndim == 2 and b.shape == (T, nb):
        if np.abs(b - b[:1]).max() > 1e-9:
            raise ValueError("betas [T, nb] must have identical rows (one skeleton for the sequence); "
                             "pass one shape betas [nb], e.g. their mean")
        b = b[0]
    if b.shape != (nb,):
        raise ValueError(f"betas must have shape [{nb}] or [{T}, {nb}], got {list(b.shape)}")
    tr = as_numpy(transl) if transl is not None else None
    if tr is None or tr.shape != (T, 3):
        raise ValueError(f"transl must have shape [{T}, 3], got {None if tr is None else list(tr.shape)}")
    for name, a in (("pose", P), ("betas", b), ("transl", tr)):
        if not np.isfinite(a).all():
            raise ValueError(f"{name} contains NaN or inf")
    F = frame_matrix(frame)
    rest = model(betas=torch.as_tensor(b[None], dtype=model.dtype, device=model.device))
    J = as_numpy(rest.joints_rest[0])
    R = axis_angle_to_matrix(torch.as_tensor(P)).numpy()  # [T, 24, 3, 3] float64
    R[:, 0] = F @ R[:, 0]
    par = np.asarray(model.parents)
    offsets = J - np.where(par[:, None] >= 0, J[np.maximum(par, 0)], 0.0)  # [24, 3], the root's own J_0
    return {"R": R, "root": (J[0] + tr) @ F.T, "joints_rest": J, "offsets": offsets, "betas": b,
            "v_shaped": as_numpy(rest.v_shaped[0]), "parents": list(model.parents), "names": list(model.joint_names)}


def _children(parents: list[int]) -> list[list[int]]:
    return [[c for c, p in enumerate(parents) if p == k] for k in range(len(parents))]


def save_bvh(path: str | os.PathLike, model, pose, betas=None, transl=None, *, fps: float = 30.0,
             frame: str = "y_up", order: str = "ZXY", decimals: int = 9) -> Path:
    r"""Write a motion as BVH: the 24-joint hierarchy of the fitted shape, then one line of channels per frame.

    HIERARCHY: ``ROOT pelvis`` with ``OFFSET 0 0 0`` and 6 channels (``Xposition Yposition Zposition`` then the
    rotations), each other joint ``JOINT <name>`` with ``OFFSET`` :math:`J_k - J_{p(k)}` (rest joints of
    ``model(betas)``) and 3 rotation channels in ``order``; the leaf joints (feet, head, hands) end in an
    ``End Site`` half their own offset further on. MOTION: the root position :math:`F(J_0 + \mathrm{transl}_t)`
    (the posed pelvis; with a zero root OFFSET both common readings of the root channels agree) and per joint
    the Euler angles in degrees of :math:`R_k` (:math:`F R_0` for the root; :func:`matrix_to_euler`).
    Forward kinematics of the file reproduces :math:`F\,` ``model(betas, pose, transl).joints`` exactly up to
    ``decimals``.

    Args:
        path: output ``.bvh`` file.
        model: the :class:`~pliks_ref.BodyModel`.
        pose: ``[T, 24, 3]`` relative axis-angle poses, or a ``PliksResult`` / ``TemporalResult`` (then
            ``betas`` and ``transl`` default to its own; a ``TemporalResult``'s shared ``beta``).
        betas: ``[nb]`` or ``[T, nb]`` with identical rows.
        transl: ``[T, 3]`` global translations.
        fps: frames per second (``Frame Time`` = 1 / fps).
        frame: ``"y_up"`` (default, upright in Y-up tools) or ``"camera"``.
        order: the rotation channel order, one of :data:`EULER_ORDERS`.
        decimals: digits after the point for every number.

    Returns:
        The written path.
    """
    if not (isinstance(fps, (int, float)) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    m = _motion(model, pose, betas, transl, frame)
    euler = np.degrees(matrix_to_euler(m["R"], order))  # [T, 24, 3]
    kids, names, off = _children(m["parents"]), m["names"], m["offsets"]
    num = lambda x: f"{x:.{decimals}f}"  # noqa: E731
    rot = " ".join(f"{c}rotation" for c in order)
    lines, dfs = ["HIERARCHY"], []

    def write(k: int, depth: int) -> None:
        ind = "\t" * depth
        dfs.append(k)
        if k == 0:
            lines.extend([f"ROOT {names[0]}", "{", "\tOFFSET 0 0 0",
                          f"\tCHANNELS 6 Xposition Yposition Zposition {rot}"])
        else:
            lines.extend([f"{ind}JOINT {names[k]}", f"{ind}{{", f"{ind}\tOFFSET {' '.join(map(num, off[k]))}",
                          f"{ind}\tCHANNELS 3 {rot}"])
        for c in kids[k]:
            write(c, depth + 1)
        if not kids[k]:
            lines.extend([f"{ind}\tEnd Site", f"{ind}\t{{",
                          f"{ind}\t\tOFFSET {' '.join(map(num, _LEAF_STUB * off[k]))}", f"{ind}\t}}"])
        lines.append(f"{ind}}}")

    write(0, 0)
    T = euler.shape[0]
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / fps:.{max(decimals, 6)}f}"]
    for t in range(T):
        lines.append(" ".join(map(num, np.concatenate([m["root"][t], euler[t, dfs].reshape(-1)]))))
    path = Path(path)
    path.write_text("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------------------------------- glTF
_FLOAT, _UINT, _USHORT = 5126, 5125, 5123
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


class _Bin:
    """The binary chunk under construction: one bufferView per accessor, every view 4-byte aligned."""

    def __init__(self):
        self.data, self.views, self.accessors = bytearray(), [], []

    def add(self, arr: np.ndarray, kind: str, *, target: int | None = None, minmax: bool = False) -> int:
        arr = np.ascontiguousarray(arr)
        ctype = {np.dtype(np.float32): _FLOAT, np.dtype(np.uint32): _UINT, np.dtype(np.uint16): _USHORT}[arr.dtype]
        self.data += b"\0" * (-len(self.data) % 4)
        view = {"buffer": 0, "byteOffset": len(self.data), "byteLength": arr.nbytes}
        if target is not None:
            view["target"] = target
        self.data += arr.tobytes()
        self.views.append(view)
        count = arr.shape[0]
        acc = {"bufferView": len(self.views) - 1, "componentType": ctype, "count": count, "type": kind}
        if minmax:
            flat = arr.reshape(count, -1)
            acc["min"], acc["max"] = flat.min(0).tolist(), flat.max(0).tolist()
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _glb(gltf: dict, data: bytes) -> bytes:
    """A GLB container: 12-byte header, JSON chunk (space-padded), BIN chunk (zero-padded), 4-byte aligned."""
    js = json.dumps(gltf, separators=(",", ":")).encode("utf-8")
    js += b" " * (-len(js) % 4)
    data = bytes(data) + b"\0" * (-len(data) % 4)
    total = 12 + 8 + len(js) + 8 + len(data)
    return (struct.pack("<III", 0x46546C67, 2, total) + struct.pack("<II", len(js), 0x4E4F534A) + js
            + struct.pack("<II", len(data), 0x004E4942) + data)


def _quaternions_xyzw(R: np.ndarray) -> np.ndarray:
    """``[T, 24, 4]`` unit quaternions (x, y, z, w) of ``R [T, 24, 3, 3]``, sign-continuous along T."""
    q = matrix_to_quaternion(torch.as_tensor(R)).numpy()[..., [1, 2, 3, 0]]
    for t in range(1, q.shape[0]):  # the nearer of q and -q to the previous frame: LINEAR slerps the short way
        q[t] *= np.where((q[t] * q[t - 1]).sum(-1, keepdims=True) < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def save_animated_glb(path: str | os.PathLike, model, pose, betas=None, transl=None, *, fps: float = 30.0,
                      frame: str = "y_up") -> Path:
    r"""Write a motion as a skinned, animated glTF 2.0 binary (one mesh, one skin, one animation).

    Nodes ``0..23``: the joints, named as ``model.joint_names``, each with its rest ``translation`` to its parent
    (the root: :math:`J_0`) and its children; node 24: the mesh (``v_shaped``, its vertex normals, ``JOINTS_0`` /
    ``WEIGHTS_0`` from the top-4 blend weights) with skin 0, whose ``inverseBindMatrices`` are
    :math:`\mathrm{translate}(-J_k)`. The animation has LINEAR samplers at times :math:`k / \mathrm{fps}`: a
    ``rotation`` channel (unit quaternions, x y z w) per joint, :math:`R_k` (the root :math:`F R_0`), and a
    ``translation`` channel on the root, :math:`F (J_0 + \mathrm{transl})`. Sampled at frame ``k``, the joint
    nodes' world positions are :math:`F\,` ``model(betas, pose, transl).joints[k]`` (float32 storage).

    Args:
        path: output ``.glb`` file.
        model: the :class:`~pliks_ref.BodyModel`.
        pose: ``[T, 24, 3]`` relative axis-angle poses, or a ``PliksResult`` / ``TemporalResult`` (as in
            :func:`save_bvh`).
        betas: ``[nb]`` or ``[T, nb]`` with identical rows.
        transl: ``[T, 3]`` global translations.
        fps: frames per second.
        frame: ``"y_up"`` (default; glTF is Y up) or ``"camera"``.

    Returns:
        The written path.
    """
    if not (isinstance(fps, (int, float)) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    m = _motion(model, pose, betas, transl, frame)
    T, J, kids = m["R"].shape[0], m["joints_rest"], _children(m["parents"])
    faces = model.faces.cpu().numpy()
    w = as_numpy(model.weights)
    top = np.argsort(-w, axis=1, kind="stable")[:, :4]
    w4 = np.take_along_axis(w, top, axis=1)
    w4 = w4 / w4.sum(1, keepdims=True)
    ibm = np.tile(np.eye(4), (24, 1, 1))
    ibm[:, :3, 3] = -J
    buf = _Bin()
    pos = buf.add(m["v_shaped"].astype(np.float32), "VEC3", target=_ARRAY_BUFFER, minmax=True)
    nrm = buf.add(vertex_normals(m["v_shaped"], faces).astype(np.float32), "VEC3", target=_ARRAY_BUFFER)
    jnt = buf.add(top.astype(np.uint16), "VEC4", target=_ARRAY_BUFFER)
    wgt = buf.add(w4.astype(np.float32), "VEC4", target=_ARRAY_BUFFER)
    idx = buf.add(faces.reshape(-1).astype(np.uint32), "SCALAR", target=_ELEMENT_ARRAY_BUFFER, minmax=True)
    inv = buf.add(ibm.transpose(0, 2, 1).reshape(24, 16).astype(np.float32), "MAT4")  # column-major
    times = buf.add((np.arange(T) / fps).astype(np.float32), "SCALAR", minmax=True)
    q = _quaternions_xyzw(m["R"]).astype(np.float32)
    samplers = [{"input": times, "output": buf.add(np.ascontiguousarray(q[:, k]), "VEC4"), "interpolation": "LINEAR"}
                for k in range(24)]
    samplers.append({"input": times, "output": buf.add(m["root"].astype(np.float32), "VEC3"),
                     "interpolation": "LINEAR"})
    channels = [{"sampler": k, "target": {"node": k, "path": "rotation"}} for k in range(24)]
    channels.append({"sampler": 24, "target": {"node": 0, "path": "translation"}})
    nodes = []
    for k in range(24):
        node = {"name": m["names"][k], "translation": [float(x) for x in (J[0] if k == 0 else m["offsets"][k])]}
        if kids[k]:
            node["children"] = kids[k]
        nodes.append(node)
    nodes.append({"name": "body", "mesh": 0, "skin": 0})
    gltf = {
        "asset": {"version": "2.0", "generator": "pliks_ref.export_anim"},
        "scene": 0, "scenes": [{"nodes": [24, 0]}], "nodes": nodes,
        "meshes": [{"name": "body", "primitives": [{
            "attributes": {"POSITION": pos, "NORMAL": nrm, "JOINTS_0": jnt, "WEIGHTS_0": wgt},
            "indices": idx, "material": 0, "mode": 4}]}],
        "materials": [{"name": "skin", "pbrMetallicRoughness": {
            "baseColorFactor": [0.8, 0.8, 0.8, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.8}}],
        "skins": [{"name": "smpl", "joints": list(range(24)), "inverseBindMatrices": inv, "skeleton": 0}],
        "animations": [{"name": "motion", "samplers": samplers, "channels": channels}],
        "buffers": [{"byteLength": len(buf.data) + (-len(buf.data) % 4)}],
        "bufferViews": buf.views, "accessors": buf.accessors,
    }
    path = Path(path)
    path.write_bytes(_glb(gltf, buf.data))
    return path


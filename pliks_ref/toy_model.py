"""Small synthetic SMPL-format models for fast tests (not a body: a skeleton wrapped in point tubes).

The toy model has SMPL's 24-joint tree, smooth blended skinning weights, a smooth linear shape
space and (optionally) random pose correctives, so it exercises every term of the forward
model at a fraction of the open model's size. It is *not* a substitute for the open model in
accuracy experiments.
"""
from __future__ import annotations

import numpy as np

from .skeleton import PARENTS

__all__ = ["toy_model_arrays", "TOY_JOINTS"]

# Approximate SMPL T-pose joint positions (metres; Y up, +Z forward, +X = body's left).
TOY_JOINTS = np.array([
    [0.00, 0.00, 0.00], [0.06, -0.09, 0.00], [-0.06, -0.09, 0.00], [0.00, 0.11, -0.02],
    [0.10, -0.47, 0.00], [-0.10, -0.47, 0.00], [0.00, 0.24, 0.00], [0.09, -0.87, -0.03],
    [-0.09, -0.87, -0.03], [0.00, 0.30, 0.01], [0.11, -0.93, 0.10], [-0.11, -0.93, 0.10],
    [0.00, 0.51, 0.00], [0.08, 0.42, 0.00], [-0.08, 0.42, 0.00], [0.00, 0.58, 0.05],
    [0.19, 0.45, 0.00], [-0.19, 0.45, 0.00], [0.45, 0.45, 0.00], [-0.45, 0.45, 0.00],
    [0.71, 0.45, 0.00], [-0.71, 0.45, 0.00], [0.79, 0.45, 0.00], [-0.79, 0.45, 0.00],
])


def toy_model_arrays(verts_per_joint: int = 24, num_betas: int = 10, pose_correctives: bool = True,
                     seed: int = 0, kid: bool = False) -> dict[str, np.ndarray]:
    """Build a toy SMPL-format model as a dict of numpy arrays (the keys of an SMPL ``.pkl``).

    Args:
        verts_per_joint: points sampled on the tube around each joint's bone (N = 24 x this).
        num_betas: shape components.
        pose_correctives: random non-zero ``posedirs`` (else zeros).
        seed: RNG seed.
        kid: also return a ``kid_shapedir [N, 3]`` (an extra, generic shape direction).

    Returns:
        dict with ``v_template [N,3]``, ``shapedirs [N,3,num_betas]``, ``posedirs [N,3,207]``,
        ``J_regressor [24,N]``, ``weights [N,24]``, ``kintree_table [2,24]``, ``f [F,3]``.
    """
    rng = np.random.default_rng(seed)
    children = {k: [c for c, p in enumerate(PARENTS) if p == k] for k in range(24)}
    pts, owner = [], []
    for k in range(24):
        a = TOY_JOINTS[k]
        b = TOY_JOINTS[children[k][0]] if children[k] else a + np.array([0.0, 0.08, 0.02])
        axis = b - a
        ref = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 * np.linalg.norm(axis) else np.array([1.0, 0, 0])
        u = np.cross(axis, ref)
        u /= np.linalg.norm(u)
        v = np.cross(axis / np.linalg.norm(axis), u)
        s = rng.uniform(0.0, 1.0, verts_per_joint)
        phi = rng.uniform(0, 2 * np.pi, verts_per_joint)
        r = rng.uniform(0.03, 0.05, verts_per_joint)
        pts.append(a + s[:, None] * axis + r[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v))
        owner += [k] * verts_per_joint
    v_template = np.concatenate(pts)  # [N, 3]
    N = v_template.shape[0]
    # distance of each vertex to each joint's bone segment -> soft weights, top-3
    d = np.zeros((N, 24))
    for k in range(24):
        a = TOY_JOINTS[k]
        b = TOY_JOINTS[children[k][0]] if children[k] else a + np.array([0.0, 0.08, 0.02])
        t = np.clip(((v_template - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
        d[:, k] = np.linalg.norm(v_template - (a + t[:, None] * (b - a)), axis=1)
    logits = -(d ** 2) / (2 * 0.03 ** 2)
    logits[np.arange(N), owner] += 2.0  # the owning bone dominates
    w = np.exp(logits - logits.max(1, keepdims=True))
    keep = np.argsort(-w, axis=1)[:, :3]
    mask = np.zeros_like(w, dtype=bool)
    np.put_along_axis(mask, keep, True, axis=1)
    w = np.where(mask, w, 0.0)
    w /= w.sum(1, keepdims=True)
    # regressor: inverse-distance weights over the 8 vertices nearest each joint
    J_reg = np.zeros((24, N))
    for k in range(24):
        dist = np.linalg.norm(v_template - TOY_JOINTS[k], axis=1)
        nn = np.argsort(dist)[:8]
        J_reg[k, nn] = 1.0 / (dist[nn] + 1e-3)
        J_reg[k] /= J_reg[k].sum()
    # smooth shape fields S_l(x) = A_l [x; 1] + C_l (x * x). The quadratic part matters: affine fields
    # alone contain rigid motions of every segment (4 of 10 combinations), which makes the PLIKS
    # system rank deficient; SMPL's shape space has no such null space.
    A = rng.normal(0, 0.03, (num_betas, 3, 4))
    xh = np.concatenate([v_template, np.ones((N, 1))], 1)  # [N, 4]
    rng_q = np.random.default_rng(seed + 1)
    C = rng_q.normal(0, 0.05, (num_betas, 3, 3))
    shapedirs = np.einsum("lij,nj->nil", A, xh) + np.einsum("lij,nj->nil", C, v_template ** 2)  # [N, 3, L]
    posedirs = rng.normal(0, 2e-3, (N, 3, 207)) if pose_correctives else np.zeros((N, 3, 207))
    f = np.stack([np.arange(N - 2), np.arange(1, N - 1), np.arange(2, N)], 1).astype(np.int64)
    kt = np.stack([np.array([p if p >= 0 else 4294967295 for p in PARENTS]), np.arange(24)]).astype(np.int64)
    out = {"v_template": v_template, "shapedirs": shapedirs, "posedirs": posedirs, "J_regressor": J_reg,
           "weights": w, "kintree_table": kt, "f": f}
    if kid:
        out["kid_shapedir"] = np.einsum("ij,nj->ni", rng_q.normal(0, 0.05, (3, 3)), v_template ** 2) + 0.1 * v_template
    return out

#!/usr/bin/env python3
"""Distil an open, SMPL-format body model from the ``anny`` package (NAVER, Apache-2.0 code,
CC0 MakeHuman assets).

The output is an ``np.savez_compressed`` file with SMPL's pkl layout (see ``data_samples/MODEL_CARD.md``):
``v_template`` [N,3], ``shapedirs`` [N,3,10], ``kid_shapedir`` [N,3], ``posedirs`` [N,3,207] (zeros),
``J_regressor`` [24,N], ``weights`` [N,24], ``kintree_table`` [2,24], ``f`` [F,3], ``mirror_index`` [N],
``joint_names`` [24], with N = 6890, F = 13776, Y up, +Z forward, +X = the model's left, metres.

Pipeline (one function per step):
    load anny -> measure anny's stature vs its height phenotype -> sample a realistic adult population
    (see POPULATION) -> T-pose each with anny's own posing -> SMPL axes, pelvis at origin
    -> decimate the left half of the mean mesh (seam kept on x = 0) and mirror it
    -> barycentric transfer (symmetrised) of shapes and skinning weights from the full-resolution mesh
    -> PCA (10 components, beta ~ N(0,1)) -> kid direction -> non-negative joint regressor
    -> property checks -> save -> fidelity figures (held-out shapes, posed meshes, joints, population)
    -> figures JSON (--card-figures) -> model card (--card, from tools/model_card_template.md).

Deterministic: every random draw comes from ``numpy.random.default_rng(--seed)``; torch runs in float64 on CPU.

Usage:
    python tools/build_open_body_model.py --out data_samples/open_body_model.npz \
        --card-figures data_samples/model_card_figures.json [--card data_samples/MODEL_CARD.md]
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import scipy.optimize
import scipy.sparse
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))
from write_model_card import write_model_card  # noqa: E402  (tools/write_model_card.py)

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from pliks_ref import skeleton as _skeleton  # noqa: E402

# ----------------------------------------------------------------------------------------------
# Constants: SMPL skeleton and the anny-bone -> SMPL-joint merge
# ----------------------------------------------------------------------------------------------
MODEL_VERSION = "open-smpl-anny-0.6.2-v2"
ANNY_VERSION = "0.6.2"
TOPOLOGY = "anny-noeyes-notongue"
N_VERTS = 6890
N_FACES = 13776
N_BETAS = 10

# SMPL's skeleton: one source of truth in the package (pliks_ref/skeleton.py: numpy/torch only)
JOINT_NAMES, PARENTS = list(_skeleton.JOINT_NAMES), list(_skeleton.PARENTS)
JOINT_SWAP = list(_skeleton.MIRROR_JOINTS)  # joint j <-> JOINT_SWAP[j] under the left/right mirror

_TOES = [f"toe{t}-{k}" for t in range(1, 6) for k in range(1, 4) if not (t == 1 and k == 3)]
_HAND = ["finger1-2", "finger1-3"] + [f"finger{t}-{k}" for t in range(2, 6) for k in range(1, 4)]
# SMPL joint -> anny bones (".S" = side suffix). The first bone's head is the joint location,
# except for foot / hand (see JOINT_LOCATION_BONES).
_MERGE_SIDED = {
    "hip": ["upperleg01.S", "upperleg02.S"],
    "knee": ["lowerleg01.S", "lowerleg02.S"],
    "ankle": ["foot.S"],
    "foot": [b + ".S" for b in _TOES],
    "collar": ["clavicle.S", "shoulder01.S"],
    "shoulder": ["upperarm01.S", "upperarm02.S"],
    "elbow": ["lowerarm01.S", "lowerarm02.S"],
    "wrist": ["wrist.S", "metacarpal1.S", "metacarpal2.S", "metacarpal3.S", "metacarpal4.S", "finger1-1.S"],
    "hand": [b + ".S" for b in _HAND],
}
_MERGE_CENTRE = {
    "pelvis": ["root", "pelvis.L", "pelvis.R", "spine05", "spine04"],
    "spine1": ["spine03"],
    "spine2": ["spine02"],
    "spine3": ["spine01"],
    "neck": ["neck01", "neck02", "neck03"],
    "head": ["head", "eye.L", "eye.R"],
}


def joint_merge() -> dict[str, list[str]]:
    """Return {SMPL joint name: [anny bone labels]} for the 24 SMPL joints (all 104 bones covered)."""
    merge = {}
    for name in JOINT_NAMES:
        if name in _MERGE_CENTRE:
            merge[name] = list(_MERGE_CENTRE[name])
        else:
            side, part = name.split("_", 1)
            s = "L" if side == "left" else "R"
            merge[name] = [b.replace(".S", "." + s) for b in _MERGE_SIDED[part]]
    return merge


def joint_location_bones() -> dict[str, list[str]]:
    """Bones whose (posed) heads are averaged to give each SMPL joint location."""
    out = {}
    for name, bones in joint_merge().items():
        if name.endswith("_foot"):
            s = bones[0][-1]
            out[name] = [f"toe{t}-1.{s}" for t in range(1, 6)]
        elif name.endswith("_hand"):
            s = bones[0][-1]
            out[name] = [f"finger{t}-1.{s}" for t in range(2, 6)]
        else:
            out[name] = [bones[0]]
    return out


# (x, y, z)_smpl = (x, z, -y)_anny : anny is Z up / -Y forward, SMPL is Y up / +Z forward.
C_ANNY_TO_SMPL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])

AGE_ANNY = np.array([0.0, 0.05, 0.215, 0.415, 0.67, 0.77, 0.83, 1.0])  # anny's shape_calibration anchors
AGE_YEARS = np.array([0.0, 1.0, 4.0, 11.0, 16.0, 18.0, 64.0, 110.0])
PHENO_LABELS = ["gender", "age", "muscle", "weight", "height", "proportions"]
KID_AGE_YEARS = 7.0
KID_PHENOTYPE = {"gender": 0.5, "muscle": 0.5, "weight": 0.5, "height": 0.5, "proportions": 0.5}


def years_to_anny_age(years: np.ndarray) -> np.ndarray:
    """Morphological age in years -> anny's age phenotype in [0,1] (anny's own calibration anchors)."""
    return np.interp(years, AGE_YEARS, AGE_ANNY)


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


# ----------------------------------------------------------------------------------------------
# Step 1: load anny
# ----------------------------------------------------------------------------------------------
def load_anny():
    """Create anny's body-only model (13,348 vertices, 104 bones) in float64 on CPU.

    Returns:
        (model, info): the ``anny.Anny`` module and a dict with ``faces`` [F0,3] int64, ``labels`` (104 str),
        ``parents`` (104 int), ``W_bones`` [V0,104] float64 dense skinning weights.
    """
    import torch
    import anny

    torch.set_num_threads(max(1, os.cpu_count() or 1))
    assert anny.__version__ == ANNY_VERSION, f"anny {anny.__version__} != {ANNY_VERSION}"
    model = anny.Anny(topology=TOPOLOGY, skinning_method="lbs").to(torch.float64)
    assert list(model.phenotype_labels) == PHENO_LABELS, model.phenotype_labels
    V0 = model.template_vertices.shape[0]
    W = np.zeros((V0, model.bone_count))
    wi = model.vertex_bone_indices.cpu().numpy()
    ww = model.vertex_bone_weights.cpu().numpy()
    np.add.at(W, (np.repeat(np.arange(V0), wi.shape[1]), wi.ravel()), ww.ravel())
    info = dict(
        faces=model.faces.cpu().numpy().astype(np.int64),
        labels=list(model.bone_labels),
        parents=[int(p) for p in model.bone_parents],
        W_bones=W,
    )
    log(f"anny loaded: {V0} vertices, {len(info['faces'])} faces, {model.bone_count} bones")
    return model, info


# ----------------------------------------------------------------------------------------------
# Step 2: phenotype sampling (a realistic adult population)
# ----------------------------------------------------------------------------------------------
# anny's gender phenotype: 0 = male, 1 = female (its targets are interpolated male -> female).
# Stature of the sampled adults: normal within each sex, truncated at +-STATURE_TRUNC_SD, with these means
# and within-sex SD (adult populations: men ~1.76 m, women ~1.63 m, SD ~7 cm; pooled SD ~9.5 cm).
POPULATION = dict(
    female_fraction=0.5,
    gender_beta=(1.0, 10.0),           # men: gender ~ Beta(1, 10) (mean 0.09); women: 1 - Beta(1, 10)
    stature_mean_m={"male": 1.76, "female": 1.63},
    stature_sd_m=0.07,
    stature_trunc_sd=2.5,
    muscle_beta=(2.0, 2.0),
    weight_beta=(2.0, 2.0),
    proportions_beta=(2.5, 2.5),
    age_years=(18.0, 80.0),            # uniform
)
CALIB_GENDERS = np.array([0.0, 0.5, 1.0])
CALIB_HEIGHTS = np.linspace(0.0, 1.0, 5)
CALIB_AGE_YEARS = 40.0


def stature(X: np.ndarray) -> np.ndarray:
    """Standing height (m) of T-posed meshes X [S,V,3] in SMPL axes (Y extent)."""
    return X[..., 1].max(-1) - X[..., 1].min(-1)


def calibrate_stature(model, info) -> dict:
    """Measure anny's stature (T-pose, metres) against its ``height`` phenotype.

    T-poses a grid of CALIB_GENDERS x CALIB_HEIGHTS at age CALIB_AGE_YEARS, muscle / weight / proportions
    0.5, and fits stature = a(g) + k(g) * height per gender anchor (least squares; anny interpolates its
    targets linearly, so the fit is near exact). Between anchors a and k are interpolated linearly in g.

    Returns dict with ``genders``, ``heights``, ``stature_m`` [G,H], ``a_m`` [G], ``k_m`` [G] and the fit's
    ``max_residual_mm``.
    """
    g, h = np.meshgrid(CALIB_GENDERS, CALIB_HEIGHTS, indexing="ij")
    ph = np.stack([g.ravel(), np.full(g.size, years_to_anny_age(CALIB_AGE_YEARS)), np.full(g.size, 0.5),
                   np.full(g.size, 0.5), h.ravel(), np.full(g.size, 0.5)], 1)
    X, _, _ = tposed_smpl(model, info, ph)
    st = stature(X).reshape(g.shape)
    A = np.stack([np.ones_like(CALIB_HEIGHTS), CALIB_HEIGHTS], 1)
    coef = np.linalg.lstsq(A, st.T, rcond=None)[0]  # [2,G]
    res = st - (coef[0][:, None] + coef[1][:, None] * CALIB_HEIGHTS[None])
    out = dict(genders=CALIB_GENDERS.tolist(), heights=CALIB_HEIGHTS.tolist(), age_years=CALIB_AGE_YEARS,
               stature_m=st.tolist(), a_m=coef[0].tolist(), k_m=coef[1].tolist(),
               max_residual_mm=float(np.abs(res).max() * 1e3))
    log(f"stature calibration: a(g) = {np.round(coef[0], 4)} m, k(g) = {np.round(coef[1], 4)} m per unit "
        f"height, max residual {out['max_residual_mm']:.2f} mm")
    return out


def measure_build(model, calib: dict) -> dict:
    """Effect of muscle, weight and age on girth and stature with anny's own anthropometry
    (``anny.anthropometry.Anthropometry`` on the rest mesh: height, waist circumference, BMI = volume x
    980 kg/m^3 / height^2), for a man (gender 0) and a woman (gender 1) at the population mean statures.

    Returns dict with ``muscle`` and ``weight`` grids (0, 0.5, 1), per sex ``bmi`` / ``waist_m`` /
    ``height_m`` [muscle, weight] at age CALIB_AGE_YEARS, proportions 0.5, and ``age_height_m`` at
    18 / 80 years (all else 0.5).
    """
    import torch
    from anny.anthropometry import Anthropometry

    anth = Anthropometry(model)
    grid = [0.0, 0.5, 1.0]

    def measure(ph: np.ndarray) -> dict:
        p = torch.as_tensor(ph, dtype=torch.float64)
        with torch.no_grad():
            z = torch.zeros(p.shape[0], 0, dtype=torch.float64)
            rv = model.get_rest_model(model._get_phenotype_blendshape_coefficients(p, z, z))["rest_vertices"]
            return {k: v.numpy() for k, v in anth(rv).items()}

    out = dict(muscle=grid, weight=grid, age_years=CALIB_AGE_YEARS)
    for sex, g in (("male", 0.0), ("female", 1.0)):
        hx = float(height_phenotype_for(np.array(POPULATION["stature_mean_m"][sex]), np.array(g), calib))
        ph = np.array([[g, years_to_anny_age(CALIB_AGE_YEARS), mu, w, hx, 0.5] for mu in grid for w in grid])
        r = measure(ph)
        ages = np.array([[g, years_to_anny_age(y), 0.5, 0.5, hx, 0.5] for y in POPULATION["age_years"]])
        out[sex] = dict(height_phenotype=hx,
                        bmi=r["bmi"].reshape(3, 3).tolist(), waist_m=r["waist_circumference"].reshape(3, 3).tolist(),
                        height_m=r["height"].reshape(3, 3).tolist(),
                        age_height_m=measure(ages)["height"].tolist())
    return out


def height_phenotype_for(stature_m: np.ndarray, gender: np.ndarray, calib: dict) -> np.ndarray:
    """anny ``height`` phenotype giving ``stature_m`` at ``gender`` (inverse of calibrate_stature's fit)."""
    a = np.interp(gender, calib["genders"], calib["a_m"])
    k = np.interp(gender, calib["genders"], calib["k_m"])
    return (stature_m - a) / k


def _truncated_normal(rng: np.random.Generator, n: int, trunc: float) -> np.ndarray:
    """n standard normal draws truncated to [-trunc, trunc] (rejection, deterministic for a given rng)."""
    z = rng.normal(size=n)
    bad = np.abs(z) > trunc
    while bad.any():
        z[bad] = rng.normal(size=int(bad.sum()))
        bad = np.abs(z) > trunc
    return z


def sample_adult_phenotypes(rng: np.random.Generator, n: int, calib: dict) -> tuple[np.ndarray, np.ndarray]:
    """Sample ``n`` adults of a realistic population (see POPULATION).

    Sex: female with probability 0.5; gender phenotype Beta(1, 10) for men (near 0), 1 - Beta(1, 10) for
    women (near 1). Target stature ~ N(mean_sex, 7 cm) truncated at +-2.5 SD, converted to anny's ``height``
    phenotype with the measured calibration; muscle, weight ~ Beta(2, 2), proportions ~ Beta(2.5, 2.5);
    age uniform in 18..80 years.

    Returns: (phenotypes [n,6] in PHENO_LABELS order, female [n] bool).
    """
    P = POPULATION
    female = rng.random(n) < P["female_fraction"]
    gb = rng.beta(*P["gender_beta"], size=n)
    gender = np.where(female, 1.0 - gb, gb)
    mu = np.where(female, P["stature_mean_m"]["female"], P["stature_mean_m"]["male"])
    target = mu + P["stature_sd_m"] * _truncated_normal(rng, n, P["stature_trunc_sd"])
    height = height_phenotype_for(target, gender, calib)
    assert height.min() >= 0.0 and height.max() <= 1.0, (height.min(), height.max())
    age = years_to_anny_age(rng.uniform(*P["age_years"], size=n))
    muscle = rng.beta(*P["muscle_beta"], size=n)
    weight = rng.beta(*P["weight_beta"], size=n)
    proportions = rng.beta(*P["proportions_beta"], size=n)
    return np.stack([gender, age, muscle, weight, height, proportions], 1), female


def kid_phenotype() -> np.ndarray:
    """The child phenotype [1,6] of the kid direction: 7 years, gender-neutral, all else 0.5."""
    p = np.array([[KID_PHENOTYPE["gender"], years_to_anny_age(KID_AGE_YEARS), KID_PHENOTYPE["muscle"],
                   KID_PHENOTYPE["weight"], KID_PHENOTYPE["height"], KID_PHENOTYPE["proportions"]]])
    return p


# ----------------------------------------------------------------------------------------------
# Step 3: T-pose with anny's own posing (world-orient parameterisation)
# ----------------------------------------------------------------------------------------------
def _rot_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotations taking unit vectors a [B,3] to b [B,3] (or [3]); returns [B,3,3]."""
    b = np.broadcast_to(b, a.shape)
    v = np.cross(a, b)
    c = np.sum(a * b, -1)
    K = np.zeros(a.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    assert np.all(c > -0.99)
    return np.eye(3) + K + (K @ K) / (1.0 + c)[..., None, None]


def _descendants(parents: list[int], bone: int) -> list[int]:
    out, stack = [], [bone]
    while stack:
        b = stack.pop()
        out.append(b)
        stack.extend(i for i, p in enumerate(parents) if p == b)
    return out


def tpose_deltas(info: dict, rest_poses: np.ndarray) -> np.ndarray:
    """World rotation A_c [B,104,3,3] applied to each bone to go from anny's A-pose rest to a T-pose.

    Upper arms -> horizontal along +-X, elbows straightened (forearm along the upper arm), hands and fingers
    follow the forearm; thighs and shins -> straight down (-Z anny); feet and toes keep their rest world
    orientation (soles stay flat). Everything else is unchanged. Minimal rotations throughout.
    """
    lab = {n: i for i, n in enumerate(info["labels"])}
    par = info["parents"]
    h = rest_poses[:, :, :3, 3]
    B = h.shape[0]
    A = np.tile(np.eye(3), (B, len(par), 1, 1))

    def unit(x):
        return x / np.linalg.norm(x, axis=-1, keepdims=True)

    for s, sgn in (("L", 1.0), ("R", -1.0)):
        up = unit(h[:, lab[f"lowerarm01.{s}"]] - h[:, lab[f"upperarm01.{s}"]])
        A_up = _rot_between(up, np.array([sgn, 0.0, 0.0]))
        fore = unit(h[:, lab[f"wrist.{s}"]] - h[:, lab[f"lowerarm01.{s}"]])
        A_fore = _rot_between(np.einsum("bij,bj->bi", A_up, fore), np.array([sgn, 0.0, 0.0])) @ A_up
        for b in (f"upperarm01.{s}", f"upperarm02.{s}"):
            A[:, lab[b]] = A_up
        for b in _descendants(par, lab[f"lowerarm01.{s}"]):
            A[:, b] = A_fore
        th = unit(h[:, lab[f"lowerleg01.{s}"]] - h[:, lab[f"upperleg01.{s}"]])
        A_th = _rot_between(th, np.array([0.0, 0.0, -1.0]))
        sh = unit(h[:, lab[f"foot.{s}"]] - h[:, lab[f"lowerleg01.{s}"]])
        A_sh = _rot_between(np.einsum("bij,bj->bi", A_th, sh), np.array([0.0, 0.0, -1.0])) @ A_th
        for b in (f"upperleg01.{s}", f"upperleg02.{s}"):
            A[:, lab[b]] = A_th
        for b in (f"lowerleg01.{s}", f"lowerleg02.{s}"):
            A[:, lab[b]] = A_sh
    return A


def anny_tpose(model, info: dict, phenos: np.ndarray, batch: int = 50) -> dict[str, np.ndarray]:
    """Pose anny phenotypes [B,6] into the T-pose with anny's forward ('world-orient' deltas).

    Returns (anny axes, metres): ``verts`` [B,V0,3], ``bone_poses`` [B,104,4,4] posed world bone poses.
    """
    import torch

    verts, poses = [], []
    for i in range(0, len(phenos), batch):
        ph = torch.as_tensor(phenos[i:i + batch], dtype=torch.float64)
        with torch.no_grad():
            z = torch.zeros(ph.shape[0], 0, dtype=torch.float64)
            coeffs = model._get_phenotype_blendshape_coefficients(ph, z, z)
            rest = model.get_rest_model(coeffs)["rest_bone_poses"].numpy()
            A = tpose_deltas(info, rest)
            D = rest.copy()
            D[:, :, :3, :3] = A @ rest[:, :, :3, :3]
            out = model(pose_parameters=torch.as_tensor(D), phenotype_kwargs=ph,
                        pose_parameterization="world-orient")
        verts.append(out["vertices"].numpy())
        poses.append(out["bone_poses"].numpy())
    return dict(verts=np.concatenate(verts), bone_poses=np.concatenate(poses))


def anny_posed_world(model, phenos: np.ndarray, bone_poses: np.ndarray) -> np.ndarray:
    """anny's own LBS for given posed world bone poses [B,104,4,4] ('world' parameterisation) -> [B,V0,3]."""
    import torch

    with torch.no_grad():
        out = model(pose_parameters=torch.as_tensor(bone_poses),
                    phenotype_kwargs=torch.as_tensor(phenos, dtype=torch.float64),
                    pose_parameterization="world")
    return out["vertices"].numpy()


# ----------------------------------------------------------------------------------------------
# Step 4: axes + joints
# ----------------------------------------------------------------------------------------------
def anny_joints(info: dict, bone_poses: np.ndarray) -> np.ndarray:
    """SMPL joint locations [B,24,3] (anny axes) from posed bone heads, see joint_location_bones()."""
    lab = {n: i for i, n in enumerate(info["labels"])}
    heads = bone_poses[:, :, :3, 3]
    loc = joint_location_bones()
    return np.stack([heads[:, [lab[b] for b in loc[n]]].mean(1) for n in JOINT_NAMES], 1)


def to_smpl_axes(x_anny: np.ndarray, origin_anny: np.ndarray) -> np.ndarray:
    """Points [B,K,3] in anny axes -> SMPL axes with ``origin_anny`` [B,3] (the pelvis) moved to 0."""
    return np.einsum("ij,bkj->bki", C_ANNY_TO_SMPL, x_anny - origin_anny[:, None, :])


def tposed_smpl(model, info, phenos) -> tuple[np.ndarray, np.ndarray, dict]:
    """T-posed anny samples in SMPL axes, pelvis at origin: verts [B,V0,3], joints [B,24,3], raw anny dict."""
    raw = anny_tpose(model, info, phenos)
    J = anny_joints(info, raw["bone_poses"])
    origin = J[:, 0].copy()
    raw["origin"] = origin
    return to_smpl_axes(raw["verts"], origin), to_smpl_axes(J, origin), raw


# ----------------------------------------------------------------------------------------------
# Step 5: decimate the left half + mirror
# ----------------------------------------------------------------------------------------------
def orient_outward(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Flip all faces if the closed mesh has negative signed volume."""
    vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0
    return f if vol > 0 else f[:, ::-1].copy()


def _tri_min_angle(p: np.ndarray) -> np.ndarray:
    """Smallest interior angle (rad) of triangles p [...,3,3]."""
    e = [p[..., 1, :] - p[..., 0, :], p[..., 2, :] - p[..., 1, :], p[..., 0, :] - p[..., 2, :]]
    out = []
    for i in range(3):
        a, b = -e[i - 1], e[i]
        cos = np.sum(a * b, -1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1) + 1e-300)
        out.append(np.arccos(np.clip(cos, -1, 1)))
    return np.min(out, 0)


def improve_by_flips(v: np.ndarray, f: np.ndarray, max_dihedral_deg: float = 10.0,
                     n_pass: int = 20) -> np.ndarray:
    """Edge flips that raise the smallest angle of the two triangles of an interior edge (open-boundary
    edges, i.e. the seam, are never flipped), restricted to nearly flat edges (dihedral < max_dihedral_deg)
    so the surface is unchanged; vertex count and topology (disc) are kept. f [F,3] -> [F,3]."""
    f = f.copy()
    cos_max = np.cos(np.radians(max_dihedral_deg))
    for _ in range(n_pass):
        edge_faces: dict[tuple[int, int], list[int]] = {}
        for t, (a, b, c) in enumerate(f):
            for u, w in ((a, b), (b, c), (c, a)):
                edge_faces.setdefault((min(u, w), max(u, w)), []).append(t)
        touched = np.zeros(len(f), bool)
        created: set[tuple[int, int]] = set()
        n_flip = 0
        for (u, w), ts in edge_faces.items():
            if len(ts) != 2 or touched[ts[0]] or touched[ts[1]]:
                continue
            t1, t2 = ts
            r1 = list(f[t1])
            k = r1.index(u)
            if r1[(k + 1) % 3] != w:  # orient so that t1 = (a, b, c) with (a, b) = (u, w)
                t1, t2 = t2, t1
                r1 = list(f[t1])
                k = r1.index(u)
            a, b, c = u, w, r1[(k + 2) % 3]
            d = [x for x in f[t2] if x != a and x != b][0]
            if c == d or (min(c, d), max(c, d)) in edge_faces or (min(c, d), max(c, d)) in created:
                continue
            old = np.array([[v[a], v[b], v[c]], [v[b], v[a], v[d]]])
            new = np.array([[v[a], v[d], v[c]], [v[b], v[c], v[d]]])
            n_old = np.cross(old[:, 1] - old[:, 0], old[:, 2] - old[:, 0])
            n_new = np.cross(new[:, 1] - new[:, 0], new[:, 2] - new[:, 0])
            n_old /= np.linalg.norm(n_old, axis=1, keepdims=True)
            nn = np.linalg.norm(n_new, axis=1, keepdims=True)
            if nn.min() < 1e-14 or np.dot(n_old[0], n_old[1]) < cos_max:
                continue
            n_new /= nn
            if min(np.dot(n_new[0], n_old[0] + n_old[1]), np.dot(n_new[1], n_old[0] + n_old[1])) <= 0:
                continue
            if _tri_min_angle(new).min() > _tri_min_angle(old).min() + 1e-3:
                f[t1], f[t2] = (a, d, c), (b, c, d)
                touched[[t1, t2]] = True
                created.add((min(c, d), max(c, d)))
                n_flip += 1
        if n_flip == 0:
            break
    return f


def decimate_and_mirror(v_mean: np.ndarray, faces: np.ndarray) -> dict[str, np.ndarray]:
    """Quadric-decimate the left half (x >= 0) of the symmetric full-res mean mesh, keeping the x = 0 seam
    (its boundary) untouched, then mirror it.

    Args:
        v_mean: [V0,3] full-resolution mean T-pose (SMPL axes); faces: [F0,3].
    Returns:
        dict with ``v`` [N,3] decimated positions (exactly symmetric, seam x = 0), ``f`` [F,3] int64,
        ``mirror_index`` [N], ``n_half`` (vertices 0..n_half-1 are the left half incl. the seam),
        ``seam`` [n_half] bool.
    """
    import fast_simplification

    x = v_mean[faces][:, :, 0]
    assert not ((x > 1e-6).any(1) & (x < -1e-6).any(1)).any(), "faces cross the symmetry plane"
    left = (x > -1e-6).all(1) & (x > 1e-6).any(1)
    fl = faces[left]
    used = np.unique(fl)
    remap = -np.ones(len(v_mean), np.int64)
    remap[used] = np.arange(len(used))
    vh, fh = v_mean[used].copy(), remap[fl]
    n_seam0 = int((np.abs(vh[:, 0]) < 1e-6).sum())
    vh[np.abs(vh[:, 0]) < 1e-6, 0] = 0.0
    # 2*Vh - seam = N and F_half = 2*Vh - seam - 2 for a disc
    n_half_target = (N_VERTS + n_seam0) // 2
    target_faces = 2 * n_half_target - n_seam0 - 2
    vo, fo = fast_simplification.simplify(vh, fh.astype(np.int32), target_count=target_faces,
                                          agg=3.0, preserve_border=True)
    vo = np.asarray(vo, np.float64)
    fo = improve_by_flips(vo, np.asarray(fo, np.int64))
    seam = vo[:, 0] == 0.0
    assert seam.sum() == n_seam0, (seam.sum(), n_seam0)
    assert len(vo) == n_half_target and len(fo) == target_faces, (len(vo), len(fo))
    # order: half vertices (seam included) first, then the mirrored non-seam vertices
    n_half = len(vo)
    interior = np.where(~seam)[0]
    mir_of_half = np.arange(n_half)
    mir_of_half[interior] = n_half + np.arange(len(interior))
    v_right = vo[interior] * np.array([-1.0, 1.0, 1.0])
    v = np.concatenate([vo, v_right])
    mirror_index = np.concatenate([mir_of_half, interior])
    f_right = mir_of_half[fo][:, ::-1]
    f = np.concatenate([fo, f_right])
    f = orient_outward(v, f)
    log(f"decimated: {len(v)} vertices, {len(f)} faces, seam {n_seam0}")
    return dict(v=v, f=f, mirror_index=mirror_index, n_half=n_half, seam=seam)


# ----------------------------------------------------------------------------------------------
# Step 6: barycentric transfer (symmetrised)
# ----------------------------------------------------------------------------------------------
def barycentric_matrix(points: np.ndarray, v: np.ndarray, faces: np.ndarray, k: int = 24) -> scipy.sparse.csr_matrix:
    """Sparse [P,V0] matrix mapping full-res per-vertex data to the closest surface points of ``points`` [P,3]."""
    import trimesh

    tri = v[faces]
    _, cand = cKDTree(tri.mean(1)).query(points, k=k)
    P = len(points)
    pts = np.repeat(points, k, 0)
    tri_c = tri[cand.ravel()]
    cp = trimesh.triangles.closest_point(tri_c, pts)
    d = np.linalg.norm(cp - pts, axis=1).reshape(P, k)
    best = d.argmin(1)
    sel = np.arange(P) * k + best
    bary = trimesh.triangles.points_to_barycentric(tri_c[sel], cp[sel])
    bary = np.clip(bary, 0.0, None)
    bary /= bary.sum(1, keepdims=True)
    fid = cand[np.arange(P), best]
    rows = np.repeat(np.arange(P), 3)
    return scipy.sparse.csr_matrix((bary.ravel(), (rows, faces[fid].ravel())), shape=(P, len(v)))


class Transfer:
    """Symmetrised transfer from the full-res anny mesh to the decimated mesh.

    For a left-half vertex p: data(p) = 0.5 * (B data_full(p) + S B data_full(mirror(p))), S = mirror
    (x negated for vectors, L/R joint swap for weights); the right half is S of the left. Exact symmetry.
    """

    def __init__(self, dec: dict, v_full: np.ndarray, faces_full: np.ndarray):
        n = dec["n_half"]
        ph = dec["v"][:n]
        self.B = barycentric_matrix(ph, v_full, faces_full)
        self.Bm = barycentric_matrix(ph * np.array([-1.0, 1.0, 1.0]), v_full, faces_full)
        self.Bfull = barycentric_matrix(dec["v"], v_full, faces_full)  # plain, for comparisons
        self.dec = dec
        self.n_half = n
        self.interior = np.where(~dec["seam"])[0]

    def vectors(self, X: np.ndarray) -> np.ndarray:
        """X [S,V0,3] (SMPL axes) -> [S,N,3], exactly symmetric."""
        S = X.shape[0]
        Xf = X.transpose(1, 0, 2).reshape(X.shape[1], -1)
        a = (self.B @ Xf).reshape(self.n_half, S, 3)
        b = (self.Bm @ Xf).reshape(self.n_half, S, 3) * np.array([-1.0, 1.0, 1.0])
        half = 0.5 * (a + b)
        half[self.dec["seam"], :, 0] = 0.0
        out = np.concatenate([half, half[self.interior] * np.array([-1.0, 1.0, 1.0])])
        return out.transpose(1, 0, 2)

    def weights(self, W: np.ndarray) -> np.ndarray:
        """W [V0,24] -> [N,24] (rows sum to 1), mirrored with the L/R joint swap."""
        half = 0.5 * (self.B @ W + (self.Bm @ W)[:, JOINT_SWAP])
        half = np.clip(half, 0.0, None)
        half /= half.sum(1, keepdims=True)
        return np.concatenate([half, half[self.interior][:, JOINT_SWAP]])

    def plain(self, X: np.ndarray) -> np.ndarray:
        """Unsymmetrised barycentric map of X [S,V0,3] -> [S,N,3] (for fidelity comparisons)."""
        S = X.shape[0]
        Xf = X.transpose(1, 0, 2).reshape(X.shape[1], -1)
        return (self.Bfull @ Xf).reshape(-1, S, 3).transpose(1, 0, 2)


def merged_weights(info: dict) -> np.ndarray:
    """anny's 104-bone weights [V0,104] summed into SMPL's 24 joints -> [V0,24]."""
    lab = {n: i for i, n in enumerate(info["labels"])}
    M = np.zeros((len(lab), 24))
    merge = joint_merge()
    for j, n in enumerate(JOINT_NAMES):
        for b in merge[n]:
            M[lab[b], j] = 1.0
    assert np.all(M.sum(1) == 1.0), "every anny bone must be merged into exactly one joint"
    return info["W_bones"] @ M


# ----------------------------------------------------------------------------------------------
# Step 7: PCA
# ----------------------------------------------------------------------------------------------
def symmetrise(x: np.ndarray, dec: dict) -> np.ndarray:
    """Force exact symmetry of per-vertex vectors x [N,3,...] from the left half (seam x = 0)."""
    n, interior = dec["n_half"], np.where(~dec["seam"])[0]
    x = x.copy()
    x[:n][dec["seam"], 0] = 0.0
    flip = np.array([-1.0, 1.0, 1.0]).reshape((1, 3) + (1,) * (x.ndim - 2))
    x[n:] = x[:n][interior] * flip
    return x


def pca_shape_space(X: np.ndarray, dec: dict, n_comp: int = N_BETAS) -> dict[str, np.ndarray]:
    """PCA of decimated adult samples X [S,N,3].

    Returns ``mean`` [N,3], ``dirs`` [N,3,n_comp] (eigvec * sqrt(eigval), so beta ~ N(0,1)), ``eigvals``
    [min(S,3N)], ``explained`` (fraction of variance of the n_comp components).
    """
    S, N, _ = X.shape
    mean = X.mean(0)
    Xc = (X - mean).reshape(S, -1)
    _, s, Vt = np.linalg.svd(Xc, full_matrices=False)
    ev = s ** 2 / (S - 1)
    dirs = Vt[:n_comp] * np.sqrt(ev[:n_comp])[:, None]
    # deterministic sign: +beta grows the body (positive dot product with the centred mean shape),
    # falling back to "largest |entry| positive" for components orthogonal to it
    centred = (mean - mean.mean(0)).ravel()
    for k in range(n_comp):
        dot = float(dirs[k] @ centred)
        if (dot < 0) if abs(dot) > 1e-9 * np.linalg.norm(dirs[k]) * np.linalg.norm(centred) \
                else (dirs[k, np.argmax(np.abs(dirs[k]))] < 0):
            dirs[k] *= -1
    dirs = dirs.reshape(n_comp, N, 3).transpose(1, 2, 0)
    return dict(mean=symmetrise(mean, dec), dirs=symmetrise(dirs, dec), eigvals=ev,
                explained=float(ev[:n_comp].sum() / ev.sum()))


def project_betas(X: np.ndarray, mean: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Least-squares betas [S,10] of shapes X [S,N,3]."""
    D = dirs.reshape(-1, dirs.shape[-1])
    return np.linalg.lstsq(D, (X - mean).reshape(len(X), -1).T, rcond=None)[0].T


# ----------------------------------------------------------------------------------------------
# Step 8: joint regressor
# ----------------------------------------------------------------------------------------------
def fit_joint_regressor(X: np.ndarray, J: np.ndarray, dec: dict, n_cand: int = 1000,
                        lam: float = 100.0, prune: float = 1e-3) -> np.ndarray:
    """Non-negative, row-stochastic, sparse regressor R [24,N] with R @ X[s] ~ J[s] over samples.

    Per joint: NNLS over the n_cand vertices nearest to the mean joint with a weighted sum-to-one row;
    weights < prune are dropped and the fit redone on the support; rows renormalised. Centre joints are
    symmetrised (0.5 (w + w[mirror])); right joints are the mirrored left rows.

    Args: X [S,N,3] decimated T-pose shapes, J [S,24,3] anny joints (SMPL axes).
    """
    S, N, _ = X.shape
    mean = X.mean(0)
    Jm = J.mean(0)
    mi = dec["mirror_index"]
    R = np.zeros((24, N))
    tree = cKDTree(mean)

    def solve(j, cols):
        A = X[:, cols, :].transpose(0, 2, 1).reshape(S * 3, len(cols))
        b = J[:, j, :].reshape(S * 3)
        A = np.vstack([A, lam * np.ones((1, len(cols)))])
        b = np.concatenate([b, [lam]])
        w, _ = scipy.optimize.nnls(A, b, maxiter=50 * len(cols))
        return w

    for j, name in enumerate(JOINT_NAMES):
        if name.startswith("right_"):
            continue
        _, cols = tree.query(Jm[j], k=n_cand)
        cols = np.sort(cols)
        w = solve(j, cols)
        keep = w > prune
        cols = cols[keep]
        w = solve(j, cols)
        row = np.zeros(N)
        row[cols] = w
        row /= row.sum()
        if not name.startswith("left_"):
            row = 0.5 * (row + row[mi])
        R[j] = row
    for j, name in enumerate(JOINT_NAMES):
        if name.startswith("right_"):
            R[j] = R[JOINT_SWAP[j]][mi]
    return R


# ----------------------------------------------------------------------------------------------
# Step 9: our LBS (standard SMPL) for the fidelity comparison
# ----------------------------------------------------------------------------------------------
def rodrigues(r: np.ndarray) -> np.ndarray:
    """Axis-angle [...,3] -> rotation matrices [...,3,3]."""
    th = np.linalg.norm(r, axis=-1, keepdims=True)
    k = r / np.maximum(th, 1e-12)
    K = np.zeros(r.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = k[..., 2], -k[..., 1], k[..., 0]
    s, c = np.sin(th)[..., None], np.cos(th)[..., None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def smpl_fk(pose: np.ndarray, J: np.ndarray) -> np.ndarray:
    """SMPL forward kinematics: pose [24,3] axis-angle, rest joints J [24,3] -> skinning transforms
    [24,4,4] (rest -> posed, rotations about the rest joints)."""
    Rm = rodrigues(pose)
    G = np.zeros((24, 4, 4))
    for j in range(24):
        L = np.eye(4)
        L[:3, :3] = Rm[j]
        L[:3, 3] = J[j] - (J[PARENTS[j]] if j else 0.0)
        G[j] = L if j == 0 else G[PARENTS[j]] @ L
    T = G.copy()
    T[:, :3, 3] -= np.einsum("jik,jk->ji", G[:, :3, :3], J)
    return T


def our_lbs(model: dict, betas: np.ndarray, pose: np.ndarray,
            joints: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Standard SMPL LBS of our model (posedirs unused: zeros). betas [10], pose [24,3] ->
    (verts [N,3], posed joints [24,3]). ``joints`` [24,3] overrides J_regressor @ v (diagnostics only)."""
    v = model["v_template"] + model["shapedirs"] @ betas
    J = model["J_regressor"] @ v if joints is None else joints
    T = smpl_fk(pose, J)
    A = np.einsum("nj,jab->nab", model["weights"], T)
    verts = np.einsum("nab,nb->na", A[:, :3, :3], v) + A[:, :3, 3]
    return verts, np.einsum("jab,jb->ja", T[:, :3, :3], J) + T[:, :3, 3]


# ----------------------------------------------------------------------------------------------
# Step 10: checks
# ----------------------------------------------------------------------------------------------
def mesh_stats(v: np.ndarray, f: np.ndarray) -> dict:
    """Topology and triangle quality of a mesh."""
    import trimesh

    m = trimesh.Trimesh(v, f, process=False)
    e = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), 1)
    _, cnt = np.unique(e, axis=0, return_counts=True)
    ang = trimesh.triangles.angles(v[f])
    area = trimesh.triangles.area(v[f])
    n_comp = int(len(trimesh.graph.connected_components(m.face_adjacency, nodes=np.arange(len(f)))))
    return dict(
        n_vertices=int(len(v)), n_faces=int(len(f)), euler=int(m.euler_number),
        genus=int((2 - m.euler_number) // 2), components=n_comp,
        watertight=bool(m.is_watertight), winding_consistent=bool(m.is_winding_consistent),
        volume_m3=float(m.volume), nonmanifold_edges=int((cnt != 2).sum()),
        min_angle_deg=float(np.degrees(ang.min())), pct_angles_below_5deg=float(100 * (ang < np.radians(5)).mean()),
        min_area_mm2=float(area.min() * 1e6), unused_vertices=int(len(v) - len(np.unique(f))),
    )


def check_model(m: dict, dec: dict, stats: dict) -> None:
    """Assert every required property before saving."""
    N = N_VERTS
    assert m["v_template"].shape == (N, 3) and m["v_template"].dtype == np.float32
    assert m["shapedirs"].shape == (N, 3, N_BETAS) and m["kid_shapedir"].shape == (N, 3)
    assert m["posedirs"].shape == (N, 3, 207)
    assert m["J_regressor"].shape == (24, N) and m["weights"].shape == (N, 24)
    assert m["f"].shape == (N_FACES, 3) and m["f"].dtype == np.int32
    assert stats["watertight"] and stats["winding_consistent"] and stats["genus"] == 0
    assert stats["components"] == 1 and stats["nonmanifold_edges"] == 0 and stats["unused_vertices"] == 0
    assert stats["volume_m3"] > 0 and stats["min_area_mm2"] > 0
    mi = m["mirror_index"]
    assert np.all(mi[mi] == np.arange(N))
    flip = np.array([-1, 1, 1], np.float32)
    assert np.abs(m["v_template"][mi] * flip - m["v_template"]).max() <= 1e-6
    assert np.abs(m["shapedirs"][mi] * flip[None, :, None] - m["shapedirs"]).max() <= 1e-6
    assert np.abs(m["kid_shapedir"][mi] * flip - m["kid_shapedir"]).max() <= 1e-6
    assert np.abs(m["weights"][mi][:, JOINT_SWAP] - m["weights"]).max() <= 1e-6
    assert np.abs(m["J_regressor"][JOINT_SWAP][:, mi] - m["J_regressor"]).max() <= 1e-6
    assert m["weights"].min() >= 0 and np.allclose(m["weights"].sum(1), 1, atol=1e-5)
    R = m["J_regressor"]
    assert R.min() >= 0 and np.allclose(R.sum(1), 1, atol=1e-5) and (R > 0).sum(1).max() <= 200
    assert np.all(np.bincount(m["weights"].argmax(1), minlength=24) > 0)
    J = R @ m["v_template"]
    assert J[15, 1] > J[0, 1] + 0.3, "head above pelvis (+Y up)"
    assert abs(J[20, 1] - J[16, 1]) < 0.05 and abs(J[21, 1] - J[17, 1]) < 0.05, "T-pose arms"
    assert J[16, 0] > 0 and J[20, 0] > J[18, 0] > J[16, 0], "left arm along +X"
    assert J[7, 1] < J[4, 1] < J[1, 1], "legs down"
    assert J[10, 2] > J[7, 2], "toes forward (+Z)"
    h = m["v_template"][:, 1].max() - m["v_template"][:, 1].min()
    assert 1.60 < h < 1.80, h  # mean adult of a realistic mixed-sex population
    # realistic shape space: the stature component moves the height by 4-15 cm per unit beta, no single
    # beta at +-2 leaves 1.35-2.05 m
    v, sd = m["v_template"].astype(np.float64), m["shapedirs"].astype(np.float64)
    hb = np.array([[stature((v + t * sd[:, :, k])[None])[0] for t in (-2.0, -1.0, 1.0, 2.0)]
                   for k in range(N_BETAS)])
    dh = np.abs(hb[:, 2] - hb[:, 1]) / 2
    assert 0.04 < dh.max() < 0.15 and hb.min() > 1.35 and hb.max() < 2.05, (dh, hb.min(), hb.max())
    kid = m["v_template"] + m["kid_shapedir"]
    assert kid[:, 1].max() - kid[:, 1].min() < h - 0.3


# ----------------------------------------------------------------------------------------------
# Step 11: fidelity
# ----------------------------------------------------------------------------------------------
def sample_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """n SMPL poses [n,24,3]: axis-angle ~ N(0, 0.35 rad) per joint and axis, root included."""
    return rng.normal(0.0, 0.35, size=(n, 24, 3))


def posed_fidelity(anny_model, info, trans: Transfer, m: dict, phenos: np.ndarray, raw: dict,
                   Xfull_smpl: np.ndarray, poses: np.ndarray) -> dict:
    """Pose our model (betas projected from each held-out phenotype) and anny (bone transforms from the
    same SMPL pose via the merge, rotations about anny's own joints) and compare at our vertices (mm)."""
    lab = {n: i for i, n in enumerate(info["labels"])}
    merge = joint_merge()
    bone_joint = np.zeros(len(lab), np.int64)
    for j, n in enumerate(JOINT_NAMES):
        for b in merge[n]:
            bone_joint[lab[b]] = j
    Cm = np.eye(4)
    Cm[:3, :3] = C_ANNY_TO_SMPL
    md = {k: m[k].astype(np.float64) for k in ("v_template", "shapedirs", "J_regressor", "weights")}
    X_dec = trans.plain(Xfull_smpl)
    J_anny = to_smpl_axes(anny_joints(info, raw["bone_poses"]), raw["origin"])
    betas = project_betas(X_dec, md["v_template"], md["shapedirs"])
    errs, errs_t, errs_j, errs_aj = [], [], [], []
    for s in range(len(phenos)):
        # anny posed equivalently: T_anny = M^-1 T_smpl M with M = [C | -C o]
        M = Cm.copy()
        M[:3, 3] = -C_ANNY_TO_SMPL @ raw["origin"][s]
        T_smpl = smpl_fk(poses[s], J_anny[s])
        T_anny = np.linalg.inv(M) @ T_smpl @ M
        W_posed = T_anny[bone_joint] @ raw["bone_poses"][s]
        va = anny_posed_world(anny_model, phenos[s:s + 1], W_posed[None])
        va = trans.plain(to_smpl_axes(va, raw["origin"][s:s + 1]))[0]
        vo, _ = our_lbs(md, betas[s], poses[s])
        errs.append(np.linalg.norm(vo - va, axis=1))
        errs_aj.append(np.linalg.norm(our_lbs(md, betas[s], poses[s], J_anny[s])[0] - va, axis=1))
        vt, _ = our_lbs(md, betas[s], np.zeros((24, 3)))
        errs_t.append(np.linalg.norm(vt - X_dec[s], axis=1))
        errs_j.append(np.linalg.norm(md["J_regressor"] @ vt - J_anny[s], axis=1))
    e, et, ej, eaj = (np.concatenate(x) * 1e3 for x in (errs, errs_t, errs_j, errs_aj))
    return dict(posed_mean_mm=float(e.mean()), posed_max_mm=float(e.max()),
                posed_p99_mm=float(np.percentile(e, 99)),
                tpose_same_samples_mean_mm=float(et.mean()), tpose_same_samples_max_mm=float(et.max()),
                joints_same_samples_mean_mm=float(ej.mean()), n_poses=int(len(poses)),
                posed_with_anny_joints_mean_mm=float(eaj.mean()), posed_with_anny_joints_max_mm=float(eaj.max()),
                pose_sigma_rad=0.35)


def regressor_fidelity(R: np.ndarray, X: np.ndarray, J: np.ndarray) -> dict:
    """Joint-regressor error (mm) of R @ X[s] vs anny joints J [S,24,3]."""
    e = np.linalg.norm(np.einsum("jn,snk->sjk", R, X) - J, axis=2) * 1e3
    return dict(mean_mm=float(e.mean()), max_mm=float(e.max()),
                per_joint_mean_mm={n: round(float(e[:, j].mean()), 2) for j, n in enumerate(JOINT_NAMES)})


# ----------------------------------------------------------------------------------------------
# main
# ----------------------------------------------------------------------------------------------
def _float32_rows_summing_to_one(w: np.ndarray) -> np.ndarray:
    """float32 rows [K,J] whose float64 sums are 1 to ~3e-8: the largest entry absorbs the remainder."""
    w = w.astype(np.float64)
    w /= w.sum(1, keepdims=True)
    w32 = w.astype(np.float32)
    i = w32.argmax(1)
    rest = w32.astype(np.float64)
    rest[np.arange(len(w)), i] = 0.0
    w32[np.arange(len(w)), i] = (1.0 - rest.sum(1)).astype(np.float32)
    return w32


def _bmi(X: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """anny's BMI estimate (anny.anthropometry: mesh volume x 980 kg/m^3 / height^2) of meshes X [S,V,3]."""
    t = X[:, faces]
    vol = np.abs(np.einsum("sij,sij->s", t[:, :, 0], np.cross(t[:, :, 1], t[:, :, 2]))) / 6.0
    return vol * 980.0 / stature(X) ** 2


def _dist(x: np.ndarray) -> dict:
    return dict(mean=float(x.mean()), sd=float(x.std(ddof=1)), p5=float(np.percentile(x, 5)),
                p50=float(np.percentile(x, 50)), p95=float(np.percentile(x, 95)),
                min=float(x.min()), max=float(x.max()))


def population_figures(info: dict, Xf_train: np.ndarray, fem_train: np.ndarray, ph_train: np.ndarray,
                       Xf_test: np.ndarray, fem_test: np.ndarray, b_test: np.ndarray, calib: dict) -> dict:
    """Stature and BMI of the sampled adults (full-resolution T-posed anny meshes) and which beta tracks
    stature (correlation of held-out betas with held-out statures)."""
    faces = info["faces"]
    h_tr, h_te = stature(Xf_train), stature(Xf_test)
    bmi = np.concatenate([_bmi(Xf_train[i:i + 200], faces) for i in range(0, len(Xf_train), 200)])
    corr = [float(np.corrcoef(b_test[:, k], h_te)[0, 1]) for k in range(b_test.shape[1])]
    P = POPULATION
    return dict(
        sampling=dict(P, stature_mean_m=dict(P["stature_mean_m"])),
        stature_calibration=calib,
        train_stature_m=dict(pooled=_dist(h_tr), male=_dist(h_tr[~fem_train]), female=_dist(h_tr[fem_train])),
        heldout_stature_m=dict(pooled=_dist(h_te), male=_dist(h_te[~fem_test]), female=_dist(h_te[fem_test])),
        train_bmi=dict(pooled=_dist(bmi), male=_dist(bmi[~fem_train]), female=_dist(bmi[fem_train])),
        train_female_fraction=float(fem_train.mean()),
        train_phenotype_mean={k: float(x) for k, x in zip(PHENO_LABELS, ph_train.mean(0))},
        train_phenotype_sd={k: float(x) for k, x in zip(PHENO_LABELS, ph_train.std(0, ddof=1))},
        heldout_beta_stature_corr=[round(c, 4) for c in corr],
        stature_component=int(np.argmax(np.abs(corr))),
    )


def beta_height_figures(m: dict) -> dict:
    """Height (m) of the saved (float32) model at each single beta in {-2, -1, 0, +1, +2}."""
    v = m["v_template"].astype(np.float64)
    sd = m["shapedirs"].astype(np.float64)
    steps = [-2.0, -1.0, 0.0, 1.0, 2.0]
    per = [[float(stature((v + t * sd[:, :, k])[None])[0]) for t in steps] for k in range(sd.shape[2])]
    return dict(steps=steps, height_m=per, mean_m=float(stature(v[None])[0]))


def save_model(path: Path, m: dict) -> str:
    """np.savez_compressed the model; returns its sha256."""
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **m)
    return hashlib.sha256(path.read_bytes()).hexdigest()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("data_samples/open_body_model.npz"))
    ap.add_argument("--card-figures", type=Path, default=Path("data_samples/model_card_figures.json"))
    ap.add_argument("--card", type=Path, default=Path("data_samples/MODEL_CARD.md"),
                    help="model card written from tools/model_card_template.md and the figures")
    ap.add_argument("--seed", type=int, default=20230618)
    ap.add_argument("--n-train", type=int, default=2000)
    ap.add_argument("--n-test", type=int, default=300)
    ap.add_argument("--n-regressor", type=int, default=600)
    ap.add_argument("--n-poses", type=int, default=10)
    args = ap.parse_args()
    t0 = time.time()
    rng = np.random.default_rng(args.seed)

    anny_model, info = load_anny()
    calib = calibrate_stature(anny_model, info)
    calib["build_effects"] = measure_build(anny_model, calib)
    ph_train, fem_train = sample_adult_phenotypes(rng, args.n_train, calib)
    ph_test, fem_test = sample_adult_phenotypes(rng, args.n_test, calib)
    poses = sample_poses(rng, args.n_poses)

    log("T-posing training samples")
    Xf_train, J_train, _ = tposed_smpl(anny_model, info, ph_train)
    faces0 = orient_outward(Xf_train.mean(0), info["faces"])
    v_mean_full = Xf_train.mean(0)
    # symmetrise the full-res mean (anny's mesh is symmetric to ~1e-5 m) before decimating
    _, mir0 = cKDTree(v_mean_full).query(v_mean_full * np.array([-1.0, 1.0, 1.0]))
    v_mean_full = 0.5 * (v_mean_full + v_mean_full[mir0] * np.array([-1.0, 1.0, 1.0]))
    v_mean_full[np.abs(v_mean_full[:, 0]) < 1e-6, 0] = 0.0

    dec = decimate_and_mirror(v_mean_full, faces0)
    trans = Transfer(dec, v_mean_full, faces0)
    log("transferring samples")
    X_train = trans.vectors(Xf_train)
    W = trans.weights(merged_weights(info))

    log("PCA")
    pca = pca_shape_space(X_train, dec)

    log("kid direction")
    Xk, _, _ = tposed_smpl(anny_model, info, kid_phenotype())
    kid = symmetrise(trans.vectors(Xk)[0], dec)
    kid_dir = kid - pca["mean"]

    log("joint regressor")
    R = fit_joint_regressor(X_train[: args.n_regressor], J_train[: args.n_regressor], dec)

    parents = np.array(PARENTS, np.int64)
    parents[0] = 4294967295
    m = dict(
        v_template=pca["mean"].astype(np.float32),
        shapedirs=pca["dirs"].astype(np.float32),
        kid_shapedir=kid_dir.astype(np.float32),
        posedirs=np.zeros((N_VERTS, 3, 207), np.float32),
        J_regressor=R.astype(np.float32),
        weights=W.astype(np.float32),
        kintree_table=np.stack([parents, np.arange(24, dtype=np.int64)]),
        f=dec["f"].astype(np.int32),
        mirror_index=dec["mirror_index"].astype(np.int64),
        joint_names=np.array(JOINT_NAMES, dtype=np.str_),
        shape_mean_phenotype=ph_train.mean(0).astype(np.float64),
        phenotype_labels=np.array(PHENO_LABELS, dtype=np.str_),
        kid_phenotype=kid_phenotype()[0],
        version=np.array(MODEL_VERSION),
    )
    # float32 rounding may break exact symmetry: re-mirror in float32
    for k in ("v_template", "shapedirs", "kid_shapedir"):
        m[k] = symmetrise(m[k].astype(np.float64), dec).astype(np.float32)
        n, interior = dec["n_half"], np.where(~dec["seam"])[0]
        flip = np.array([-1, 1, 1], np.float32).reshape((1, 3) + (1,) * (m[k].ndim - 2))
        m[k][n:] = m[k][:n][interior] * flip
    m["weights"] = _float32_rows_summing_to_one(m["weights"])
    m["weights"][dec["n_half"]:] = m["weights"][:dec["n_half"]][np.where(~dec["seam"])[0]][:, JOINT_SWAP]
    m["J_regressor"] /= m["J_regressor"].sum(1, keepdims=True)
    for j, name in enumerate(JOINT_NAMES):
        if name.startswith("right_"):
            m["J_regressor"][j] = m["J_regressor"][JOINT_SWAP[j]][dec["mirror_index"]]

    stats = mesh_stats(m["v_template"].astype(np.float64), m["f"])
    log(f"mesh: {stats}")
    check_model(m, dec, stats)
    sha = save_model(args.out, m)
    log(f"saved {args.out} sha256 {sha}")

    log("fidelity: held-out shapes")
    Xf_test, J_test, raw_test = tposed_smpl(anny_model, info, ph_test)
    X_test = trans.vectors(Xf_test)
    b_test = project_betas(X_test, pca["mean"], pca["dirs"])
    rec = pca["mean"] + np.einsum("nkc,sc->snk", pca["dirs"], b_test)
    e = np.linalg.norm(rec - X_test, axis=2) * 1e3
    b_train = project_betas(X_train, pca["mean"], pca["dirs"])
    population = population_figures(info, Xf_train, fem_train, ph_train, Xf_test, fem_test, b_test, calib)
    beta_heights = beta_height_figures(m)
    reg = regressor_fidelity(m["J_regressor"].astype(np.float64), X_test, J_test)
    log("fidelity: posed")
    ps = posed_fidelity(anny_model, info, trans, m, ph_test[: args.n_poses],
                        {k: v[: args.n_poses] for k, v in raw_test.items()}, Xf_test[: args.n_poses], poses)
    v32 = m["v_template"]
    kidv = v32 + m["kid_shapedir"]
    transfer_err = np.linalg.norm(trans.plain(Xf_test[:20]) - X_test[:20], axis=2) * 1e3
    figures = dict(
        model_version=MODEL_VERSION, anny_version=ANNY_VERSION, topology=TOPOLOGY, seed=args.seed,
        n_train=args.n_train, n_test=args.n_test, n_regressor_fit=args.n_regressor,
        sha256=sha, file_bytes=args.out.stat().st_size,
        shape_space=dict(
            n_components=N_BETAS, explained_variance=round(pca["explained"], 5),
            heldout_recon_mean_mm=float(e.mean()), heldout_recon_max_mm=float(e.max()),
            heldout_recon_p99_mm=float(np.percentile(e, 99)),
            eigvals_top10=[float(x) for x in pca["eigvals"][:N_BETAS]],
            train_beta_std=[round(float(x), 4) for x in b_train.std(0)],
            heldout_beta_std=[round(float(x), 4) for x in b_test.std(0)],
        ),
        joint_regressor_heldout=reg,
        joint_regressor_nnz_per_row=[int(x) for x in (m["J_regressor"] > 0).sum(1)],
        posed=ps,
        symmetrised_transfer_vs_plain_mean_mm=float(transfer_err.mean()),
        population=population,
        beta_heights=beta_heights,
        mean_template_height_m=float(v32[:, 1].max() - v32[:, 1].min()),
        kid_template_height_m=float(kidv[:, 1].max() - kidv[:, 1].min()),
        kid_age_years=KID_AGE_YEARS,
        kid_anny_age=float(kid_phenotype()[0, 1]),
        mesh=stats,
        segment_sizes={n: int(c) for n, c in zip(JOINT_NAMES, np.bincount(m["weights"].argmax(1), minlength=24))},
        build_wall_s=round(time.time() - t0, 1),
        python=platform.python_version(),
    )
    args.card_figures.parent.mkdir(parents=True, exist_ok=True)
    args.card_figures.write_text(json.dumps(figures, indent=2) + "\n")
    log(json.dumps(figures, indent=2))
    write_model_card(figures, args.out, args.card)
    log(f"wrote {args.card}")
    log(f"done in {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()

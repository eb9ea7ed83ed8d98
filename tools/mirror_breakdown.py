"""Where a network confuses left and right: the distal-limb mirror confusion split by view, separation and depth gap.

:func:`pliks_ref.metrics.mirror_confusion` scores a forearm, hand, shin or foot as *confused* when its predicted 2D
centroid is nearer the other side's ground truth than its own. This tool splits that rate on a validation set (never
a test seed) by

* the **view**: the body's forward axis (model +Z) in the camera frame, :math:`f_z = (R_{root} e_z)_z`: facing the
  camera (:math:`f_z < -0.5`), side view (:math:`|f_z| < 0.5`), facing away (:math:`f_z > 0.5`);
* the ground-truth 2D **separation** of the limb and its mirror (pixels of the crop);
* their ground-truth **depth gap** (metres), for pairs more than 40 px apart, i.e. where the limbs do not overlap
  in the image and the confusion is a real side error rather than localisation;
* **visibility**: the share of the limb's predicted vertices the camera sees on the ground-truth body
  (:func:`pliks_ref.learn.visibility.vertex_visibility`), alone and against its mirror limb's;
* with ``--swap``, how much the **image** would change if the limb's chain pair were traded left for right
  (:func:`pliks_ref.skeleton.swap_limbs`: arms from the collars, legs from the hips): the silhouette's symmetric
  difference over its union, and the mean change of a uniformly grey, shaded render over that union (0–255), both from
  :func:`pliks_ref.learn.data.render.render_mesh` of the ground-truth body and the swapped one. A confusion where the
  swap barely changes the image is an ambiguity of the renderer's images; one where it changes them a lot is the
  network's to fix.

With ``--average B.pt [C.pt ...]`` it scores the mean of the (test-time augmented) outputs of ``ckpt`` and those
networks, an ensemble. With ``--bodies`` it also scores the fitted bodies: the vertices of the ARE and the PLIKS-known bodies (the
checkpoint's inference settings), projected into the crop, in place of the network's.

For a network with a part head (``backbone_kw["parts"]``), it also scores the head's labels (no test-time
augmentation) against :func:`pliks_ref.learn.visibility.part_map`: the accuracy on the body's cells, and on the
distal limbs' cells the share labelled with their own segment and with their mirror's.

Every row also gives the **chance** rate (:func:`pliks_ref.metrics.mirror_confusion_chance`): what errors of the same
lengths would score in uniformly random directions. A rate well above it means the errors point toward the mirror limb.

Usage::

    python tools/mirror_breakdown.py data_samples/pliks_small.pt --n 256 --seed 10000 [--flip-test] [--shift 4] \
        [--swap] [--bodies] [--average OTHER.pt ...]

Prints one table per split (share of the limb pairs, confusion rate, chance rate).
"""
from __future__ import annotations

import numpy as np
import torch

from pliks_ref.camera import project
from pliks_ref.learn.data.render import render_mesh
from pliks_ref.learn.evaluate import forward_tta, inference_joint, inference_params, load_checkpoint
from pliks_ref.learn.pipeline import are_stage, fixed_intrinsics, pliks_stage, targets, to_pixels
from pliks_ref.learn.visibility import part_map, vertex_visibility
from pliks_ref.metrics import DISTAL_SEGMENTS, mirror_confusion, mirror_confusion_chance, segment_means
from pliks_ref.rotations import axis_angle_to_matrix
from pliks_ref.skeleton import LIMBS, MIRROR_JOINTS, swap_limbs


def limb_pairs(model, ids, gt_uvd: torch.Tensor, size: int):
    """Ground-truth 2D separation (px) and depth gap (m) of each distal segment and its mirror: two ``[B, 12]``."""
    seg = model.segments[ids]
    cen = segment_means(to_pixels(gt_uvd[..., :2], size), seg)[0]  # [B, 24, 2]
    dep = segment_means(gt_uvd[..., 2:], seg)[0][..., 0]  # [B, 24]
    d, m = list(DISTAL_SEGMENTS), [MIRROR_JOINTS[k] for k in DISTAL_SEGMENTS]
    return (cen[:, d] - cen[:, m]).norm(dim=-1), (dep[:, d] - dep[:, m]).abs()


def limb_visibility(model, ids, verts: torch.Tensor, K: torch.Tensor, size: int):
    """Visible share of each distal segment's predicted vertices, and of its mirror's: two ``[B, 12]``.

    ``verts [B, N, 3]`` ground-truth camera-frame vertices, ``K [B, 3, 3]`` crop intrinsics.
    """
    vis = vertex_visibility(verts, K, size)[:, ids].to(verts.dtype)  # [B, n]
    frac = segment_means(vis[..., None], model.segments[ids])[0][..., 0]  # [B, 24]
    return frac[:, list(DISTAL_SEGMENTS)], frac[:, [MIRROR_JOINTS[k] for k in DISTAL_SEGMENTS]]


def swap_change(model, pose: torch.Tensor, betas: torch.Tensor, transl: torch.Tensor, K: torch.Tensor, size: int,
                light=(0.3, -0.5, -0.8)) -> tuple[torch.Tensor, torch.Tensor]:
    """How much trading each distal limb's chain pair left for right changes the image: two ``[B, 12]``.

    For the arms and the legs (:data:`pliks_ref.skeleton.LIMBS`) it renders the ground-truth body and the body with
    :func:`~pliks_ref.skeleton.swap_limbs`, both uniformly grey and shaded under one light, with the crop's ``K``
    ``[B, 3, 3]``, and returns per distal segment (the columns of :data:`~pliks_ref.metrics.DISTAL_SEGMENTS`) the
    silhouette's symmetric difference over its union, and the mean absolute change of the render over that union
    (0–255, averaged over the channels).
    """
    faces = np.asarray(model.faces)
    grey = np.full((model.num_verts, 3), 0.7)
    lit = np.asarray(light, np.float64) / np.linalg.norm(light)
    B = pose.shape[0]
    Ks = K.double().numpy()  # [B, 3, 3]

    def render(verts):  # [B, N, 3] camera frame -> B pairs (image [S, S, 3] float64, mask [S, S])
        out = []
        for v, k in zip(verts, Ks):
            image, mask, _ = render_mesh(v, faces, k, (size, size), grey, light_dir=lit)
            out.append((image.astype(np.float64), mask))
        return out

    base = render(model(betas=betas, pose=pose, transl=transl, pose_blendshapes=False).verts.double().numpy())
    sil, img = {}, {}
    for name, js in LIMBS.items():
        sw = render(model(betas=betas, pose=swap_limbs(pose, js), transl=transl,
                          pose_blendshapes=False).verts.double().numpy())
        sil[name], img[name] = np.zeros(B), np.zeros(B)
        for i, ((ia, ma), (ib, mb)) in enumerate(zip(base, sw)):
            union = ma | mb
            sil[name][i] = (ma ^ mb).sum() / max(int(union.sum()), 1)
            img[name][i] = np.abs(ia - ib).mean(-1)[union].mean() if union.any() else 0.0
    limb = ["legs" if k in LIMBS["legs"] else "arms" for k in DISTAL_SEGMENTS]
    return (torch.from_numpy(np.stack([sil[n] for n in limb], 1)), torch.from_numpy(np.stack([img[n] for n in limb], 1)))


def body_pixels(model, ids, out: dict, batch: dict, size: int, ck: dict) -> dict[str, torch.Tensor]:
    """Crop pixels ``[B, n, 2]`` of the network's vertices on the fitted ARE and PLIKS-known bodies.

    ``out`` holds the network's (test-time augmented) outputs; PLIKS runs with the checkpoint's inference settings
    (:func:`~pliks_ref.learn.evaluate.inference_params`, :func:`~pliks_ref.learn.evaluate.inference_joint`).
    """
    wb, wp = inference_params(ck)
    are = are_stage(model, out["uvd"], out["w"], out["betas"], out["cam"], size, ids)
    known = pliks_stage(model, out["uvd"], out["w"], out["betas"], out["cam"], size, ids, are.R_world, batch["K"],
                        w_beta=wb, w_pose=wp, w_joint=inference_joint(ck))
    Kf = fixed_intrinsics(size, batch=out["uvd"].shape[0], dtype=are.verts.dtype, device=are.verts.device)
    return {"ARE body": project(are.verts[:, ids], Kf),  # [B, n, 2]
            "PLIKS-known body": project(known.verts[:, ids], batch["K"].to(known.verts.dtype))}


def part_head_counts(pred: torch.Tensor, lab: torch.Tensor) -> torch.Tensor:
    """Counts that score a part head's labels ``pred`` against :func:`~pliks_ref.learn.visibility.part_map`'s ``lab``.

    Both are ``[B, h, h]`` long part labels (0 background, ``1 + segment``). Returns ``[5]`` (float64): body cells, body
    cells labelled right, distal-limb cells, distal-limb cells labelled with their own segment, and with their mirror's.
    """
    mirror_label = torch.arange(25)  # part label -> its mirror's; background -> background
    mirror_label[1:] = 1 + torch.tensor([MIRROR_JOINTS[k] for k in range(24)])
    distal = torch.zeros(25, dtype=torch.bool)
    distal[[1 + k for k in DISTAL_SEGMENTS]] = True
    body, dist = lab > 0, distal[lab]  # [B, h, h]
    return torch.tensor([body.sum(), (pred == lab)[body].sum(), dist.sum(), (pred == lab)[dist].sum(),
                         (pred == mirror_label[lab])[dist].sum()], dtype=torch.float64)


def _table(title: str, conf: torch.Tensor, chance: torch.Tensor, bins) -> None:
    """One markdown table: per bin its share of the limbs, their confusion and chance rates, and the bin's points of
    the overall rate (share × confused)."""
    print(f"\n{title}\n| bin | share of the pairs | confused | chance | points of the rate |\n|---|---|---|---|---|")
    for name, mask in bins:
        if int(mask.sum()):
            print(f"| {name} | {100 * float(mask.float().mean()):.0f} % | {100 * float(conf[mask].float().mean()):.1f} % "
                  f"| {100 * float(chance[mask].mean()):.1f} % | {100 * float(conf[mask].float().sum()) / conf.numel():.2f} |")


def main() -> None:
    from diagnose_checkpoint import load_validation, validation_parser  # tools/, beside this script

    ap = validation_parser(__doc__)
    ap.add_argument("--flip-test", action="store_true", help="score the flip-test outputs (pliks_ref.learn.flip_test)")
    ap.add_argument("--shift", type=int, default=0, help="> 0: and the shift test by this many px (.shift_test)")
    ap.add_argument("--swap", action="store_true", help="split by how much a left/right swap of the limb changes "
                    "the image (renders every crop twice per limb pair: ~2 s per 64 crops)")
    ap.add_argument("--bodies", action="store_true", help="also score the fitted ARE and PLIKS-known bodies")
    ap.add_argument("--average", nargs="+", default=[], metavar="CKPT",
                    help="average the outputs of ckpt and these networks (same vertex subset)")
    a = ap.parse_args()
    net, model, ck, size, ids, loader = load_validation(a)
    others = [load_checkpoint(p)[0] for p in a.average]
    if any(not torch.equal(o.vertex_ids, ids) for o in others):
        raise ValueError("--average: every network must use the same vertex subset as ckpt")
    conf, chance, fz, sep, gap, vis, mvis = [], [], [], [], [], [], []
    swap_sil, swap_img, bodies = [], [], {}
    parts = getattr(net, "part_head", None) is not None
    cells = torch.zeros(5, dtype=torch.float64)  # part_head_counts, summed over the batches
    with torch.no_grad():
        for b in loader:
            gt = targets(model, b["pose"], b["betas"], b["transl"], b["K"], size, ids)
            out = forward_tta(net, model, b["image"], a.flip_test, a.shift)
            if others:
                outs = [out] + [forward_tta(o, model, b["image"], a.flip_test, a.shift) for o in others]
                out = {k: sum(o[k] for o in outs) / len(outs) for k in ("uvd", "w", "betas", "cam")}
            uv, uv_gt = to_pixels(out["uvd"][..., :2], size), to_pixels(gt["uvd"][..., :2], size)  # [B, n, 2]
            conf.append(mirror_confusion(uv, uv_gt, model.segments[ids]))
            chance.append(mirror_confusion_chance(uv, uv_gt, model.segments[ids]))
            fz.append((axis_angle_to_matrix(b["pose"][:, 0].double()) @ torch.tensor([0.0, 0.0, 1.0]).double())[:, 2])
            s_, g_ = limb_pairs(model, ids, gt["uvd"], size)
            sep.append(s_); gap.append(g_)
            v_, mv_ = limb_visibility(model, ids, gt["verts"], b["K"], size)
            vis.append(v_); mvis.append(mv_)
            if a.swap:
                s_, i_ = swap_change(model, b["pose"], b["betas"], b["transl"], b["K"], size)
                swap_sil.append(s_); swap_img.append(i_)
            if a.bodies:
                for name, px in body_pixels(model, ids, out, b, size, ck).items():
                    bodies.setdefault(name, []).append(mirror_confusion(px.to(uv_gt.dtype), uv_gt, model.segments[ids]))
            if parts:
                logits = net(b["image"])["logits_parts"]  # [B, 25, h, h]
                lab = part_map(gt["verts"], b["K"], size, model.segments, cell=size // logits.shape[-1])  # [B, h, h]
                cells += part_head_counts(logits.argmax(1), lab)
    conf, chance, sep, gap = torch.cat(conf), torch.cat(chance), torch.cat(sep), torch.cat(gap)  # [B, 12]
    vis, mvis = torch.cat(vis), torch.cat(mvis)  # [B, 12]
    fz = torch.cat(fz)[:, None].expand_as(conf)  # [B, 12]
    tta = (" (flip test" + (f", shift {a.shift} px" if a.shift else "") + ")") if a.flip_test else \
        (f" (shift {a.shift} px)" if a.shift else "")
    print(f"{a.ckpt}{''.join(' + ' + p for p in a.average)}: {a.set} n = {a.n} seed {a.seed}{tta}: mirror confusion "
          f"{100 * float(conf.float().mean()):.1f} % of {conf.numel()} distal limbs (chance at the same error lengths "
          f"{100 * float(chance.mean()):.1f} %)")
    for name, c in bodies.items():
        print(f"{name} (the checkpoint's inference): mirror confusion {100 * float(torch.cat(c).float().mean()):.1f} %")
    if parts:
        print(f"part head (no test-time augmentation): {100 * float(cells[1] / cells[0]):.1f} % of {int(cells[0])} body "
              f"cells labelled right; distal-limb cells: {100 * float(cells[3] / cells[2]):.1f} % their own segment, "
              f"{100 * float(cells[4] / cells[2]):.1f} % the mirror segment")
    _table("by view (the body's forward axis in the camera frame)", conf, chance,
           [("facing the camera", fz < -0.5), ("side view", fz.abs() <= 0.5), ("facing away", fz > 0.5)])
    _table("by the 2D separation of the limb and its mirror", conf, chance,
           [(f"{lo}–{hi} px" if hi else f"> {lo} px", (sep >= lo) & (sep < (hi or 1e9)))
            for lo, hi in ((0, 10), (10, 20), (20, 40), (40, None))])
    far = sep >= 40
    _table("pairs > 40 px apart, by view", conf, chance, [("facing the camera or away", far & (fz.abs() > 0.5)),
                                                  ("side view", far & (fz.abs() <= 0.5))])
    _table("pairs > 40 px apart, by their depth gap", conf, chance,
           [(f"{lo}–{hi} m" if hi else f"> {lo} m", far & (gap >= lo) & (gap < (hi or 1e9)))
            for lo, hi in ((0, 0.1), (0.1, 0.2), (0.2, 0.4), (0.4, None))])
    _table("by the limb's visible share", conf, chance,
           [(f"{name} %", (vis >= lo) & (vis < hi)) for name, lo, hi in (("0–20", 0, 0.2), ("20–50", 0.2, 0.5),
                                                                        ("50–80", 0.5, 0.8), ("80–100", 0.8, 1.01))])
    _table("by its visible share against its mirror limb's", conf, chance,
           [("less visible by > 0.3", vis < mvis - 0.3), ("within 0.3", (vis - mvis).abs() <= 0.3),
            ("more visible by > 0.3", vis > mvis + 0.3)])
    if a.swap:
        ss, si = torch.cat(swap_sil), torch.cat(swap_img)  # [B, 12]
        _table("by how much a left/right swap of the limb pair changes the silhouette (xor / union)", conf, chance,
               [(f"{lo:g}–{hi:g}" if hi else f"> {lo:g}", (ss >= lo) & (ss < (hi or 9.0)))
                for lo, hi in ((0, 0.05), (0.05, 0.1), (0.1, 0.2), (0.2, None))])
        _table("by how much it changes the grey shaded render (mean |ΔI| over the union, 0–255)", conf, chance,
               [(f"{lo:g}–{hi:g}" if hi else f"> {lo:g}", (si >= lo) & (si < (hi or 1e9)))
                for lo, hi in ((0, 10), (10, 20), (20, 40), (40, None))])


if __name__ == "__main__":
    main()

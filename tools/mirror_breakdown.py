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
  (:func:`pliks_ref.learn.visibility.vertex_visibility`), alone and against its mirror limb's.

For a network with a part head (``backbone_kw["parts"]``), it also scores the head's labels (no test-time
augmentation) against :func:`pliks_ref.learn.visibility.part_map`: the accuracy on the body's cells, and on the
distal limbs' cells the share labelled with their own segment and with their mirror's.

Every row also gives the **chance** rate (:func:`pliks_ref.metrics.mirror_confusion_chance`): what errors of the same
lengths would score in uniformly random directions. A rate well above it means the errors point toward the mirror limb.

Usage::

    python tools/mirror_breakdown.py data_samples/pliks_small.pt --n 256 --seed 10000 [--flip-test] [--shift 4]

Prints one table per split (share of the limb pairs, confusion rate, chance rate).
"""
from __future__ import annotations

import torch

from pliks_ref.learn.evaluate import forward_tta
from pliks_ref.learn.pipeline import targets, to_pixels
from pliks_ref.learn.visibility import part_map, vertex_visibility
from pliks_ref.metrics import DISTAL_SEGMENTS, mirror_confusion, mirror_confusion_chance, segment_means
from pliks_ref.rotations import axis_angle_to_matrix
from pliks_ref.skeleton import MIRROR_JOINTS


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
    print(f"\n{title}\n| bin | share of the pairs | confused | chance |\n|---|---|---|---|")
    for name, mask in bins:
        if int(mask.sum()):
            print(f"| {name} | {100 * float(mask.float().mean()):.0f} % | {100 * float(conf[mask].float().mean()):.1f} % "
                  f"| {100 * float(chance[mask].mean()):.1f} % |")


def main() -> None:
    from diagnose_checkpoint import load_validation, validation_parser  # tools/, beside this script

    ap = validation_parser(__doc__)
    ap.add_argument("--flip-test", action="store_true", help="score the flip-test outputs (pliks_ref.learn.flip_test)")
    ap.add_argument("--shift", type=int, default=0, help="> 0: and the shift test by this many px (.shift_test)")
    a = ap.parse_args()
    net, model, ck, size, ids, loader = load_validation(a)
    conf, chance, fz, sep, gap, vis, mvis = [], [], [], [], [], [], []
    parts = getattr(net, "part_head", None) is not None
    cells = torch.zeros(5, dtype=torch.float64)  # part_head_counts, summed over the batches
    with torch.no_grad():
        for b in loader:
            gt = targets(model, b["pose"], b["betas"], b["transl"], b["K"], size, ids)
            out = forward_tta(net, model, b["image"], a.flip_test, a.shift)
            uv, uv_gt = to_pixels(out["uvd"][..., :2], size), to_pixels(gt["uvd"][..., :2], size)  # [B, n, 2]
            conf.append(mirror_confusion(uv, uv_gt, model.segments[ids]))
            chance.append(mirror_confusion_chance(uv, uv_gt, model.segments[ids]))
            fz.append((axis_angle_to_matrix(b["pose"][:, 0].double()) @ torch.tensor([0.0, 0.0, 1.0]).double())[:, 2])
            s_, g_ = limb_pairs(model, ids, gt["uvd"], size)
            sep.append(s_); gap.append(g_)
            v_, mv_ = limb_visibility(model, ids, gt["verts"], b["K"], size)
            vis.append(v_); mvis.append(mv_)
            if parts:
                logits = net(b["image"])["logits_parts"]  # [B, 25, h, h]
                lab = part_map(gt["verts"], b["K"], size, model.segments, cell=size // logits.shape[-1])  # [B, h, h]
                cells += part_head_counts(logits.argmax(1), lab)
    conf, chance, sep, gap = torch.cat(conf), torch.cat(chance), torch.cat(sep), torch.cat(gap)  # [B, 12]
    vis, mvis = torch.cat(vis), torch.cat(mvis)  # [B, 12]
    fz = torch.cat(fz)[:, None].expand_as(conf)  # [B, 12]
    tta = (" (flip test" + (f", shift {a.shift} px" if a.shift else "") + ")") if a.flip_test else \
        (f" (shift {a.shift} px)" if a.shift else "")
    print(f"{a.ckpt}: {a.set} n = {a.n} seed {a.seed}{tta}: mirror confusion "
          f"{100 * float(conf.float().mean()):.1f} % of {conf.numel()} distal limbs (chance at the same error lengths "
          f"{100 * float(chance.mean()):.1f} %)")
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


if __name__ == "__main__":
    main()

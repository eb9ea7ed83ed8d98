r"""Experiment 1, paper Table 2: ARE alone vs PLIKS (1, 2, 3 passes) given ground-truth vertex projections.

Protocol (paper Sec. 4.1; the default variant ``paper``): for every scene,

* the **ARE** row gets the GT pixel-aligned vertices ``(u, v, d)`` of the crop, lifted by Eq. 2 with the
  *fixed* intrinsics :math:`K_f` (f = 1000 px on a 224 px crop, :func:`pliks_ref.camera.fixed_intrinsics`) at a fixed
  root depth of 7 m, and the GT betas; the body posed with ARE's rotations and the GT betas is scored;
* the **PLIKS** rows' initialisation is ARE on the same lift *without* GT betas (the template shape:
  "we only provide the GT SMPL mesh vertex projections and a root depth of 7 m to the ARE module");
  PLIKS gets the GT crop projections ``uv`` and the GT crop intrinsics :math:`\hat K`, starts from
  :math:`\beta = 0` with :math:`\omega_\beta = 0`; each further pass re-linearises around the last one.

Errors: MPJPE over the model's 24 joints and PVE over its 6,890 vertices, both root-aligned.

Deviations from the paper that remain (each also stated beside the numbers in docs/results):

* joints: the model's 24 joints, not the 14 LSP joints (no LSP regressor for the open model);
* ``linearize="current"``: pass k > 1 linearises at pass k - 1's shape; pass 1 is at the template
  (:math:`\beta = 0`), which is the paper's Eq. 6;
* no shape prior and no pose regulariser (:math:`\omega_\beta = \omega_\theta = 0`, as the paper states);
* the segments' centroids in ARE are weighted by the blend weights raised to ``blend_power = 2``
  (the paper: the maximum blend influence, power 1; the ``blend_power 8`` variant shows the effect);
* data: seeded synthetic scenes under 3DPW-like (``narrow``) and AGORA-like (``agora``) cameras
  (:mod:`pliks_ref.synth`), bodies of the open model, not the datasets.

Named variants of the ARE input (diagnostics):

* ``K̂, 7 m``: the lift with the true crop :math:`\hat K` at 7 m, and ARE with GT betas for the PLIKS
  initialisation too;
* ``K̂, true depth``: the true crop :math:`\hat K` at the true root depth: no weak-perspective
  distortion, only the rigid-segment assumption is left;
* ``K̂, 7 m, blend_power 8``: ARE weighting that discounts the blended vertices near joints;
* ``K̂, 7 m, PLIKS β₀ = GT``: PLIKS's first pass linearised around the GT shape instead of
  :math:`\beta = 0` (pass 1 then keeps the cross term :math:`[\omega]_\times \tilde R \mathbf B \beta`
  that linearising around the template drops);

and one diagnostic set, ``narrow_7m`` (the narrow cameras with subjects 6.5-7.5 m away, where the fixed
7 m is nearly the truth).
"""
from __future__ import annotations

import torch

from ..camera import fixed_intrinsics
from ..metrics import mpjpe
from ..rotations import rotation_angle
from ..synth import make_scenes
from .common import pliks_solve as solve, Timer, are_errors, are_init, errors, load_model, machine_note, markdown_table

PAPER = {"narrow": {"ARE": (23.0, 24.9), "PLIKS 1 pass": (1.3, 1.5)},
         "agora": {"ARE": (52.0, 55.3), "PLIKS 1 pass": (8.4, 10.3), "PLIKS 2 passes": (1.1, 1.7)}}
PAPER_SET = {"narrow": "3DPW", "agora": "AGORA", "wide": "–", "narrow_7m": "–"}
#: diagnostic sets: a preset with changed keywords (``narrow_7m``: subjects 6.5-7.5 m away, where the 7 m lift
#: is nearly right)
SETS = {"narrow": dict(preset="narrow"), "wide": dict(preset="wide"), "agora": dict(preset="agora"),
        "narrow_7m": dict(preset="narrow", depth=(6.5, 7.5))}
#: ARE input variants: ``lift`` = the lift's intrinsics (``fixed``: Eq. 2's :math:`K_f`; ``crop``: the true
#: :math:`\hat K`), ``depth`` = the root depth (7 m or the truth), ``pliks_init_gt_betas`` = whether the ARE that
#: initialises PLIKS gets the GT betas (the paper: no), ``betas0`` = PLIKS's first linearisation shape
VARIANTS = {"paper": dict(lift="fixed", depth="7m", blend_power=2.0, pliks_init_gt_betas=False),
            "K̂, 7 m": dict(lift="crop", depth="7m", blend_power=2.0, pliks_init_gt_betas=True),
            "K̂, true depth": dict(lift="crop", depth="true", blend_power=2.0, pliks_init_gt_betas=True),
            "K̂, 7 m, blend_power 8": dict(lift="crop", depth="7m", blend_power=8.0, pliks_init_gt_betas=True),
            "K̂, 7 m, PLIKS β₀ = GT": dict(lift="crop", depth="7m", blend_power=2.0, pliks_init_gt_betas=True,
                                          betas0="gt")}
#: the paper's protocol (the default of :func:`get` and the thick line of :func:`plot`)
MAIN = "paper"


def _pass_name(k: int) -> str:
    return f"PLIKS {k} pass" + ("es" if k > 1 else "")


def run(n: int = 64, seed: int = 0, presets=("narrow", "agora", "narrow_7m"), passes: int = 3,
        variants=tuple(VARIANTS)) -> dict:
    """Table 2 on ``n`` seeded scenes per preset; returns ``{"rows", "config", "markdown"}``.

    Each row: set, ARE input variant, method (``ARE`` or ``PLIKS k pass(es)``), MPJPE, PVE (mm),
    the mean rotation error of ARE (its own row) or of the ARE that initialised PLIKS (the PLIKS rows;
    deg), the paper's MPJPE / PVE where it has one, the worst scene's MPJPE and the cumulative solve
    time per fit (s). ``per_scene``: each scene's mean ARE rotation
    error and pass-1 MPJPE (what the pass-1 error grows with).
    """
    model = load_model()
    rows, scatter = [], []
    for preset in presets:
        s = make_scenes(model, n, seed=seed, **SETS[preset])
        for vname in variants:
            v = VARIANTS[vname]
            depth = 7.0 if v["depth"] == "7m" else s.joints[:, 0, 2]
            K_lift = fixed_intrinsics(s.crop_size, batch=n, dtype=s.K_crop.dtype) if v["lift"] == "fixed" else None
            R_are = are_init(model, s.verts, s.joints[:, 0], s.K_crop, s.betas, depth, v["blend_power"], K_lift)
            main = vname == MAIN
            e = are_errors(model, R_are, s.betas, s.verts, s.joints)
            pp = PAPER.get(preset, {}).get("ARE", (float("nan"),) * 2) if main else (float("nan"),) * 2
            rows.append(dict(set=preset, are_input=vname, method="ARE", mpjpe=e["mpjpe"], pve=e["pve"],
                             are_rot_deg=(rotation_angle(R_are, s.R_world).mean() * 180 / torch.pi).item(),
                             paper_mpjpe=pp[0], paper_pve=pp[1], s_per_fit=float("nan")))
            R0 = R_are if v["pliks_init_gt_betas"] else \
                are_init(model, s.verts, s.joints[:, 0], s.K_crop, None, depth, v["blend_power"], K_lift)
            rot = (rotation_angle(R0, s.R_world).mean() * 180 / torch.pi).item()  # of PLIKS's initialisation
            R, betas, total = R0, (s.betas if v.get("betas0") == "gt" else None), 0.0
            for k in range(1, passes + 1):  # pass k = one more pass from pass k-1 (linearize="current")
                with Timer() as t:
                    r = solve(model, s.uv, s.K_crop, R, betas_init=betas, iters=1, w_beta=0.0)
                R, betas, total = r.R_world, r.betas, total + t.s
                e = errors(model, r.verts, r.joints, s.verts, s.joints)
                per_scene = mpjpe(r.joints, s.joints)
                name = _pass_name(k)
                pp = PAPER.get(preset, {}).get(name, (float("nan"),) * 2) if main else (float("nan"),) * 2
                rows.append(dict(set=preset, are_input=vname, method=name, mpjpe=e["mpjpe"], pve=e["pve"],
                                 are_rot_deg=rot, paper_mpjpe=pp[0], paper_pve=pp[1], s_per_fit=total / n,
                                 max_mpjpe=per_scene.max().item()))
                if k == 1:
                    ang = rotation_angle(R0, s.R_world) * 180 / torch.pi  # [B, 24]
                    scatter.append(dict(set=preset, are_input=vname, are_rot_deg=ang.mean(-1).tolist(),
                                        are_rot_rms_deg=ang.pow(2).mean(-1).sqrt().tolist(),
                                        pass1_mpjpe=per_scene.tolist()))
    cols = ["set", "are_input", "method", "mpjpe", "pve", "paper_mpjpe", "paper_pve", "are_rot_deg", "max_mpjpe",
            "s_per_fit"]
    md = (f"Table 2 protocol, n = {n} scenes per set, seed {seed}, presets {list(presets)} "
          f"(narrow ~ 3DPW, agora ~ AGORA); MPJPE over 24 joints, root-aligned; mm. Variant `paper`: the paper's "
          f"protocol (ARE lifts with Eq. 2's fixed K, f = 1000 px on 224 px, at 7 m; ARE row with GT betas, PLIKS "
          f"initialised by ARE without them); the `K̂` variants lift with the true crop intrinsics and give ARE the "
          f"GT betas throughout. are_rot_deg: of the ARE row, or of PLIKS's initialisation. "
          f"Machine: {machine_note()}.\n\n" + markdown_table(rows, cols))
    return {"rows": rows, "per_scene": scatter, "config": dict(n=n, seed=seed, presets=list(presets), passes=passes,
                                         variants=list(variants)), "markdown": md}


def get(result: dict, preset: str, method: str, are_input: str = MAIN, key: str = "mpjpe") -> float:
    """One number of a :func:`run` result."""
    for r in result["rows"]:
        if r["set"] == preset and r["method"] == method and r["are_input"] == are_input:
            return r[key]
    raise KeyError((preset, method, are_input))


def plot(result: dict, axes=None):
    """MPJPE per pass (log scale) per set and ARE input, with the paper's numbers as stars."""
    import matplotlib.pyplot as plt

    presets = result["config"]["presets"]
    if axes is None:
        fig, axes = plt.subplots(1, len(presets), figsize=(5 * len(presets), 3.6), squeeze=False)
        axes = axes[0]
    fig = axes[0].figure
    P = result["config"]["passes"]
    for ax, preset in zip(axes, presets):
        for vname in result["config"]["variants"]:
            ys = [get(result, preset, "ARE", vname)] + [get(result, preset, _pass_name(k), vname)
                                                         for k in range(1, P + 1)]
            main = vname == MAIN
            ax.semilogy(range(P + 1), ys, "o-" if main else "o--", lw=2.5 if main else 1.2, zorder=3 if main else 2,
                        label=f"ours, ARE input: {vname}")
        pp = PAPER.get(preset, {})
        xs = [i for i, m in enumerate(["ARE"] + [_pass_name(k) for k in range(1, P + 1)]) if m in pp]
        ys = [pp[m][0] for m in ["ARE"] + [_pass_name(k) for k in range(1, P + 1)] if m in pp]
        if xs:
            ax.semilogy(xs, ys, "k*", ms=12, label=f"paper ({PAPER_SET[preset]})")
        ax.set_xticks(range(P + 1), ["ARE"] + [f"{k} pass" for k in range(1, P + 1)])
        ax.set_title(f"{preset} set")
        ax.set_ylabel("MPJPE (mm)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


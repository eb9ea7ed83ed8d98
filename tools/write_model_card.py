#!/usr/bin/env python3
"""Write ``data_samples/MODEL_CARD.md`` from ``tools/model_card_template.md`` and the build's figures.

Called by ``tools/build_open_body_model.py`` after it saves the model and the figures JSON, so the card's
figures, file size and ``sha256:`` line always describe the file on disk. Standalone (no anny needed,
standard library only), e.g. after editing the template's prose:

    python tools/write_model_card.py --figures data_samples/model_card_figures.json \\
        --model data_samples/open_body_model.npz --card data_samples/MODEL_CARD.md

Placeholders in the template are ``{{name}}``; every placeholder must have a value and every value must be
used (a stale template fails loudly instead of writing a half-filled card).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import re
from pathlib import Path

TEMPLATE = Path(__file__).resolve().parent / "model_card_template.md"
_PLACEHOLDER = re.compile(r"\{\{([a-z0-9_]+)\}\}")


def _f(x: float, nd: int) -> str:
    return f"{x:.{nd}f}"


def _cm(x_m: float) -> str:
    return f"{100 * x_m:+.1f}"


def card_values(d: dict, sha: str, file_bytes: int, model_file: str) -> dict[str, str]:
    """Template values (strings) from the figures dict ``d`` (``model_card_figures.json``)."""
    ss, reg, ps, mesh = d["shape_space"], d["joint_regressor_heldout"], d["posed"], d["mesh"]
    pop, bh = d["population"], d["beta_heights"]
    cal = pop["stature_calibration"]
    smp = pop["sampling"]
    seg = d["segment_sizes"]
    nnz = d["joint_regressor_nnz_per_row"]
    pj = reg["per_joint_mean_mm"]

    # anny's stature vs its height phenotype
    gname = {0.0: "0 (male)", 0.5: "0.5", 1.0: "1 (female)"}
    hdr = " | ".join(f"height {h:g}" for h in cal["heights"])
    rows = [f"| gender | {hdr} | stature = a + k · height |",
            "| --- |" + " --- |" * (len(cal["heights"]) + 1)]
    for g, st, a, k in zip(cal["genders"], cal["stature_m"], cal["a_m"], cal["k_m"]):
        rows.append(f"| {gname.get(g, g)} | " + " | ".join(f"{x:.3f} m" for x in st)
                    + f" | {a:.4f} m + {k:.4f} m · height |")
    calib_table = "\n".join(rows)

    # girth: BMI and waist vs muscle / weight
    be = cal["build_effects"]
    rows = ["| sex | muscle | BMI | waist |", "| --- | --- | --- | --- |"]
    dh = []
    for sex in ("male", "female"):
        e = be[sex]
        for i, mu in enumerate(be["muscle"]):
            rows.append(f"| {'men' if sex == 'male' else 'women'} | {mu:g} | "
                        + " → ".join(f"{x:.1f}" for x in e["bmi"][i]) + " | "
                        + " → ".join(f"{x:.2f}" for x in e["waist_m"][i]) + " m |")
        dh += [abs(h - e["height_m"][1][1]) for row in e["height_m"] for h in row]
    girth_table = "\n".join(rows)
    age_dh = max(abs(be[s]["age_height_m"][-1] - be[s]["age_height_m"][0]) for s in ("male", "female"))

    # population statistics
    def dist_row(label, key, unit, nd, scale=1.0):
        cells = []
        for grp in ("male", "female", "pooled"):
            x = pop[key][grp]
            cells.append(f"{scale * x['mean']:.{nd}f} ± {scale * x['sd']:.{nd}f} ({scale * x['p5']:.{nd}f}–"
                         f"{scale * x['p95']:.{nd}f}){unit}")
        return f"| {label} | " + " | ".join(cells) + " |"

    pop_table = "\n".join([
        "| figure | men | women | pooled |", "| --- | --- | --- | --- |",
        dist_row(f"stature, {d['n_train']} training adults: mean ± SD (p5–p95)", "train_stature_m", " m", 3),
        dist_row(f"stature, {d['n_test']} held-out adults", "heldout_stature_m", " m", 3),
        dist_row("BMI (anny's estimate: volume × 980 kg/m³ / height²), training", "train_bmi", "", 1),
    ])

    # height per single beta
    corr = pop["heldout_beta_stature_corr"]
    k_st = pop["stature_component"]
    rows = ["| β | −2 | −1 | 0 | +1 | +2 | corr. with stature |", "| --- |" + " --- |" * 6]
    for k, hs in enumerate(bh["height_m"]):
        name = f"**β{k + 1}**" if k == k_st else f"β{k + 1}"
        rows.append(f"| {name} | " + " | ".join(f"{h:.3f} m" for h in hs) + f" | {corr[k]:+.2f} |")
    beta_table = "\n".join(rows)
    h_st = bh["height_m"][k_st]
    i0 = bh["steps"].index(0.0)
    all_h = [h for hs in bh["height_m"] for h in hs]

    pj_rows = "\n".join(f"| {n} | {pj[n]:.1f} | {seg[n]} | {nnz[i]} |" for i, n in enumerate(pj))
    pooled, male, female = (pop["train_stature_m"][g] for g in ("pooled", "male", "female"))
    return dict(
        model_file=model_file, file_bytes=f"{file_bytes:,}", model_version=d["model_version"], sha256=sha,
        nnz_min=str(min(nnz)), nnz_max=str(max(nnz)),
        anny_version=d["anny_version"], topology=d["topology"], python=d["python"], seed=str(d["seed"]),
        build_wall_s=f"{d['build_wall_s']:.0f}",
        n_train=str(d["n_train"]), n_test=str(d["n_test"]), n_regressor_fit=str(d["n_regressor_fit"]),
        female_fraction=f"{smp['female_fraction']:g}",
        gender_beta=f"Beta({smp['gender_beta'][0]:g}, {smp['gender_beta'][1]:g})",
        stature_male=f"{smp['stature_mean_m']['male']:.2f}", stature_female=f"{smp['stature_mean_m']['female']:.2f}",
        stature_sd_cm=f"{100 * smp['stature_sd_m']:g}", stature_trunc=f"{smp['stature_trunc_sd']:g}",
        muscle_beta=f"Beta({smp['muscle_beta'][0]:g}, {smp['muscle_beta'][1]:g})",
        weight_beta=f"Beta({smp['weight_beta'][0]:g}, {smp['weight_beta'][1]:g})",
        proportions_beta=f"Beta({smp['proportions_beta'][0]:g}, {smp['proportions_beta'][1]:g})",
        age_min=f"{smp['age_years'][0]:g}", age_max=f"{smp['age_years'][1]:g}",
        calib_age=f"{cal['age_years']:g}", calib_resid=f"{cal['max_residual_mm']:.1f}",
        calib_k_cm=f"{100 * cal['k_m'][0] / 10:.1f}", calib_table=calib_table,
        calib_gap_cm=f"{100 * (cal['a_m'][0] - cal['a_m'][-1]):.1f}",
        girth_table=girth_table, girth_dh_cm=f"{100 * max(dh):.1f}", age_dh_cm=f"{100 * age_dh:.1f}",
        calib_min_m=f"{min(min(r) for r in cal['stature_m']):.2f}",
        calib_max_m=f"{max(max(r) for r in cal['stature_m']):.2f}",
        sex_gap_cm=f"{100 * (smp['stature_mean_m']['male'] - smp['stature_mean_m']['female']):.0f}",
        expected_pooled_sd_cm=f"{100 * (smp['stature_sd_m'] ** 2 + ((smp['stature_mean_m']['male'] - smp['stature_mean_m']['female']) / 2) ** 2) ** 0.5:.1f}",
        pop_table=pop_table, pooled_sd_cm=_f(100 * pooled["sd"], 1),
        male_sd_cm=_f(100 * male["sd"], 1), female_sd_cm=_f(100 * female["sd"], 1),
        pooled_mean_m=_f(pooled["mean"], 3),
        bmi_male_mean=_f(pop["train_bmi"]["male"]["mean"], 1), bmi_female_mean=_f(pop["train_bmi"]["female"]["mean"], 1),
        beta_table=beta_table, stature_beta=str(k_st + 1), stature_corr=f"{corr[k_st]:+.2f}",
        st_p1_cm=_cm(h_st[i0 + 1] - h_st[i0]), st_m1_cm=_cm(h_st[i0 - 1] - h_st[i0]),
        st_p2_cm=_cm(h_st[i0 + 2] - h_st[i0]), st_m2_cm=_cm(h_st[i0 - 2] - h_st[i0]),
        beta_h_min=_f(min(all_h), 3), beta_h_max=_f(max(all_h), 3),
        explained_pct=_f(100 * ss["explained_variance"], 3),
        kid_anny_age=_f(d["kid_anny_age"], 4), kid_age_years=f"{d['kid_age_years']:g}",
        mean_height=_f(d["mean_template_height_m"], 3), kid_height=_f(d["kid_template_height_m"], 3),
        transfer_mm=_f(d["symmetrised_transfer_vs_plain_mean_mm"], 3),
        rec_mean=_f(ss["heldout_recon_mean_mm"], 2), rec_max=_f(ss["heldout_recon_max_mm"], 1),
        rec_p99=_f(ss["heldout_recon_p99_mm"], 1),
        reg_mean=_f(reg["mean_mm"], 2), reg_max=_f(reg["max_mm"], 1),
        n_poses=str(ps["n_poses"]), posed_mean=_f(ps["posed_mean_mm"], 2), posed_max=_f(ps["posed_max_mm"], 1),
        posed_p99=_f(ps["posed_p99_mm"], 1),
        posed_aj_mean=_f(ps["posed_with_anny_joints_mean_mm"], 2),
        posed_aj_max=_f(ps["posed_with_anny_joints_max_mm"], 1),
        tpose_mean=_f(ps["tpose_same_samples_mean_mm"], 2), tpose_max=_f(ps["tpose_same_samples_max_mm"], 1),
        heldout_beta_std=", ".join(f"{x:.2f}" for x in ss["heldout_beta_std"]),
        train_beta_std=f"{ss['train_beta_std'][0]:.4f}", pose_sigma=f"{ps['pose_sigma_rad']:g}",
        per_joint_rows=pj_rows,
        min_angle=_f(mesh["min_angle_deg"], 2), pct_below5=_f(mesh["pct_angles_below_5deg"], 3),
        min_area=_f(mesh["min_area_mm2"], 2), volume=_f(mesh["volume_m3"], 4), euler=str(mesh["euler"]),
        nonmanifold=str(mesh["nonmanifold_edges"]),
        collar_seg=str(seg["left_collar"]),
        big_seg=str(seg["head"] + 2 * (seg["left_hand"] + seg["left_foot"] + seg["left_ankle"])),
    )


def render(template: str, values: dict[str, str]) -> str:
    """Fill ``{{name}}`` placeholders; fails on a missing or an unused value."""
    names = set(_PLACEHOLDER.findall(template))
    missing = names - values.keys()
    unused = values.keys() - names
    if missing or unused:
        raise KeyError(f"model card template: missing values {sorted(missing)}, unused values {sorted(unused)}")
    return _PLACEHOLDER.sub(lambda mt: values[mt.group(1)], template)


def write_model_card(figures: dict, model_path: Path, card_path: Path, template_path: Path = TEMPLATE) -> str:
    """Render the card for the saved model ``model_path`` and write it to ``card_path``; returns its text.

    The sha256 and size are read from the file itself and must agree with ``figures``.
    """
    model_path, card_path = Path(model_path), Path(card_path)
    data = model_path.read_bytes()
    sha = hashlib.sha256(data).hexdigest()
    if figures.get("sha256") != sha:
        raise ValueError(f"{model_path}: sha256 {sha} differs from the figures' {figures.get('sha256')}")
    model_file = model_path.as_posix()
    try:  # repository-relative when possible
        model_file = model_path.resolve().relative_to(Path(__file__).resolve().parents[1]).as_posix()
    except ValueError:
        pass
    text = render(Path(template_path).read_text(), card_values(figures, sha, len(data), model_file))
    card_path.parent.mkdir(parents=True, exist_ok=True)
    card_path.write_text(text)
    return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--figures", type=Path, default=Path("data_samples/model_card_figures.json"))
    ap.add_argument("--model", type=Path, default=Path("data_samples/open_body_model.npz"))
    ap.add_argument("--card", type=Path, default=Path("data_samples/MODEL_CARD.md"))
    ap.add_argument("--template", type=Path, default=TEMPLATE)
    args = ap.parse_args()
    write_model_card(json.loads(args.figures.read_text()), args.model, args.card, args.template)
    print(f"wrote {args.card}")


if __name__ == "__main__":
    main()

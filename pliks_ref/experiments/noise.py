r"""Paper Table 2 with noisy input: ARE and the PLIKS solver presets under pixel noise and network-like residuals.

The protocol is :mod:`.table2`'s ``paper`` variant (paper Sec. 4.1) with noise added to what ARE and PLIKS see:

* **ARE** lifts :math:`(u + e_u, v + e_v, d + e_d)` by Eq. 2 with the fixed :math:`K_f`
  (:func:`pliks_ref.camera.fixed_intrinsics`) at a root depth of 7 m; the ``ARE`` row is posed with the GT betas,
  ``ARE (template)`` (PLIKS's initialisation) with the template shape;
* **PLIKS** gets the noisy crop pixels :math:`uv + e` and the true crop intrinsics :math:`\hat K`, starts from
  ``ARE (template)`` and runs one solve per named solver preset (:data:`SOLVERS`), as the preset is;
  ``passes > 1`` adds rows of the same solve with ``iters = passes`` (each pass linearised at the last one).

Noise columns: i.i.d. Gaussian :math:`e_u, e_v \sim \mathcal N(0, \sigma^2)` crop pixels for each
:math:`\sigma` in :data:`SIGMAS`, with :math:`e_d \sim \mathcal N(0, (5\,\mathrm{cm})^2)` (0 at :math:`\sigma = 0`);
one standard-normal draw per set is scaled by every :math:`\sigma` (common random numbers). The ``network``
column adds the shipped network's own residual fields instead (:func:`network_pool`, :func:`resample_fields`):
``uv_pred - uv_gt`` and ``d_pred - d_gt`` of whole held-out crops, spread from the network's vertices to all
6,890 (each vertex takes its nearest network vertex of the same segment on the template mesh) and scaled to
the scenes' crop by the crop-size ratio, one whole field per scene, so its spatial correlation is kept.
:func:`field_stats` measures that correlation: the RMS of the per-segment mean residual against the i.i.d.
expectation :math:`\sigma/\sqrt{n_{seg}}`.

Per row: MPJPE (24 joints, root-aligned), PA-MPJPE (:func:`pliks_ref.metrics.pa_mpjpe`), and for PLIKS the
median root-depth ratio :math:`Z_{root} / Z_{root}^{gt}` over the scenes (below 1: the body came out nearer
and, to project to the same pixels, smaller). A ``zero-pose oracle`` row per set: the GT root orientation,
shape and translation with every other joint at zero rotation.
"""
from __future__ import annotations

import inspect
import os
import tempfile
from pathlib import Path

import torch

from ..are import estimate_rotations
from ..camera import fixed_intrinsics
from ..metrics import mpjpe, pa_mpjpe
from ..pliks import solve
from ..resources import CHECKPOINTS, data_path
from ..synth import make_scenes
from .common import Timer, _fmt, are_errors, gt_uvd, lift_uvd, load_model, machine_note, markdown_table

#: i.i.d. pixel noise levels (crop pixels, per coordinate)
SIGMAS = (0.0, 0.5, 1.0, 2.0, 4.0)
#: std of the root-relative depth noise ARE's lift gets when sigma > 0 (metres)
DEPTH_NOISE_M = 0.05
#: the Table 2 sets; each network-like field comes from the held-out crops of the same preset
PRESETS = ("narrow", "agora")
#: PLIKS rows: name -> the keywords of :func:`pliks_ref.pliks.solve` (``preset`` and overrides)
SOLVERS = {"PLIKS paper": dict(preset="paper"), "PLIKS dlt": dict(preset="dlt"),
           "PLIKS dlt, w_β=1e4 (mean shape)": dict(preset="dlt", w_beta=1e4),
           "PLIKS robust": dict(preset="robust"),
           "PLIKS robust, no chord step": dict(preset="robust", chord_limit=0.0),
           "PLIKS robust, chord step uncapped": dict(preset="robust", chord_limit=1e6)}
#: the shipped checkpoint whose residuals make the network-like column (``small``: installed or in the checkout,
#: :func:`pliks_ref.resources.data_path`)
CHECKPOINT = data_path(CHECKPOINTS["small"], required=False)
#: held-out seed of the crops the residual fields come from (the eval's test seed)
HELDOUT_SEED = 1000
#: ARE's centroid weighting (as Table 2's ``paper`` variant)
BLEND_POWER = 2.0


def has_presets() -> bool:
    """Whether :func:`pliks_ref.pliks.solve` takes ``preset=`` (without it only today's solver, ``dlt``, runs)."""
    return "preset" in inspect.signature(solve).parameters


def available_solvers() -> dict[str, dict]:
    """The rows of :data:`SOLVERS` the installed solver can run: all, or the ``dlt`` ones (``preset`` dropped)."""
    if has_presets():
        return dict(SOLVERS)
    return {k: {a: b for a, b in v.items() if a != "preset"} for k, v in SOLVERS.items() if v["preset"] == "dlt"}


def iid_noise(n: int, num_verts: int, seed: int, dtype=torch.float64) -> tuple[torch.Tensor, torch.Tensor]:
    """Seeded standard-normal draws for the pixels and the depths (scaled by sigma and 5 cm by the caller).

    Args:
        n: scenes. num_verts: N. seed: the generator's seed.

    Returns:
        ``z_uv [n, N, 2]`` and ``z_d [n, N]``.
    """
    g = torch.Generator().manual_seed(seed)
    return (torch.randn((n, num_verts, 2), generator=g, dtype=dtype),
            torch.randn((n, num_verts), generator=g, dtype=dtype))


def nearest_map(model, vertex_ids: torch.Tensor) -> torch.Tensor:
    """For every mesh vertex, its nearest vertex among ``vertex_ids`` on the template, same segment first.

    Args:
        model: body model (``v_template [N, 3]``, ``segments [N]``). vertex_ids: ``[n]`` the network's vertices.

    Returns:
        ``[N]`` long indices into ``0..n-1``.
    """
    X = model.v_template.double()
    seg = model.segments
    D = torch.cdist(X, X[vertex_ids])  # [N, n] metres
    other = seg[:, None] != seg[vertex_ids][None, :]
    covered = (~other).any(1, keepdim=True)  # [N, 1] the vertex's segment has network vertices
    return (D + 10.0 * (other & covered)).argmin(1)


def network_pool(preset: str, n: int, seed: int = HELDOUT_SEED, ckpt=CHECKPOINT, batch_size: int = 32) -> dict:
    """The shipped network's residual fields on ``n`` held-out crops of ``preset``.

    The crops are rendered by :func:`pliks_ref.learn.data.generate` (no crop jitter) into ``$PLIKS_CACHE/data`` or,
    when ``PLIKS_CACHE`` is unset, a folder under the system's temporary directory; the network runs as the eval
    runs it (:func:`~pliks_ref.learn.evaluate.forward_tta` with the checkpoint's flip-test choice).

    Args:
        preset: held-out preset (``narrow``, ``wide``, ``agora``). n: crops. seed: their seed.
        ckpt: checkpoint path. batch_size: network batch.

    Returns:
        dict ``uv [n, m, 2]`` (``uv_pred - uv_gt``, the network's crop pixels), ``d [n, m]`` (``d_pred - d_gt``,
        metres), ``vertex_ids [m]``, ``size`` (the network's crop side).
    """
    from ..learn.data import ImageDataset, generate
    from ..learn.evaluate import forward_tta, inference_flip, load_checkpoint
    from ..learn.pipeline import targets, to_pixels

    net, bm, info = load_checkpoint(ckpt)
    size = int(info["config"]["image_size"])
    root = Path(os.environ["PLIKS_CACHE"]) / "data" if "PLIKS_CACHE" in os.environ else \
        Path(tempfile.gettempdir()) / "pliks_ref_noise" / "data"
    from ..learn.data import dataset_name

    path = generate(root / dataset_name(n=n, seed=seed, size=size, presets=(preset,), jitter=False), n=n, seed=seed,
                    size=size, presets=(preset,), jitter=False, progress=False)
    loader = torch.utils.data.DataLoader(ImageDataset(path), batch_size=batch_size, shuffle=False)
    uv, d = [], []
    with torch.no_grad():
        for b in loader:
            gt = targets(bm, b["pose"], b["betas"], b["transl"], b["K"], size, net.vertex_ids)["uvd"]
            out = forward_tta(net, bm, b["image"], inference_flip(info))["uvd"]
            uv.append((to_pixels(out[..., :2], size) - to_pixels(gt[..., :2], size)).double())
            d.append((out[..., 2] - gt[..., 2]).double())
    return dict(uv=torch.cat(uv), d=torch.cat(d), vertex_ids=net.vertex_ids.cpu(), size=size)


def resample_fields(pool: dict, n: int, seed: int, index_map: torch.Tensor, scale: float):
    """Draw ``n`` whole residual fields from ``pool``, spread to the mesh and scaled (seeded).

    Without replacement when the pool has at least ``n`` crops (a seeded permutation), else with replacement.

    Args:
        pool: :func:`network_pool`'s dict (``uv [M, m, 2]``, ``d [M, m]``). n: fields. seed: the draw's seed.
        index_map: ``[N]`` network vertex of each mesh vertex (:func:`nearest_map`). scale: pixel scale
            (the scenes' crop side / the network's).

    Returns:
        ``e_uv [n, N, 2]`` (pixels of the scenes' crop), ``e_d [n, N]`` (metres, unscaled) and ``pick [n]`` (the crops).
    """
    M = pool["uv"].shape[0]
    g = torch.Generator().manual_seed(seed)
    pick = torch.randperm(M, generator=g)[:n] if M >= n else torch.randint(M, (n,), generator=g)
    return pool["uv"][pick][:, index_map] * scale, pool["d"][pick][:, index_map], pick


def field_stats(e_uv: torch.Tensor, segments: torch.Tensor) -> dict[str, float]:
    r"""RMS and spatial correlation of residual fields: per-segment means against the i.i.d. expectation.

    .. math::
        \sigma = \sqrt{\overline{e^2}}\ \text{(per coordinate)}, \qquad
        \rho = \sqrt{\overline{\bar e_k^2}} \Big/ \sqrt{\overline{\sigma^2 / n_k}}

    with :math:`\bar e_k` the mean residual of segment :math:`k`'s :math:`n_k` vertices (averaged over fields,
    coordinates and segments). :math:`\rho \approx 1` for i.i.d. noise; :math:`\rho \gg 1`: the residuals of a
    segment move together (a segment-wide shift no number of vertices averages away).

    Args:
        e_uv: ``[B, n, 2]`` residuals (pixels). segments: ``[n]`` segment of each vertex.

    Returns:
        dict ``rms_px``, ``seg_mean_rms_px``, ``iid_seg_mean_rms_px``, ``ratio``.
    """
    onehot = torch.stack([segments == k for k in range(24)], 1).to(e_uv.dtype)  # [n, 24]
    cnt = onehot.sum(0)
    used = cnt > 0
    means = torch.einsum("bni,nk->bki", e_uv, onehot)[:, used] / cnt[used][:, None]  # [B, S, 2]
    rms = e_uv.pow(2).mean().sqrt()
    seg = means.pow(2).mean().sqrt()
    iid = (rms ** 2 / cnt[used]).mean().sqrt()
    return dict(rms_px=float(rms), seg_mean_rms_px=float(seg), iid_seg_mean_rms_px=float(iid), ratio=float(seg / iid))


def _fit(model, uv, K, R0, kw: dict):
    """One PLIKS solve from ``R0``; a batch that raises is re-solved scene by scene (NaN joints where it fails).

    Args:
        model: body model. uv: ``[B, N, 2]`` crop pixels. K: ``[B, 3, 3]``. R0: ``[B, 24, 3, 3]`` initial rotations.
        kw: :func:`pliks_ref.pliks.solve` keywords (``check_front=False`` unless given: a collapsed body is scored
            too, whatever its vertices' depths).

    Returns:
        ``joints [B, 24, 3]``, the number of failed scenes and the wall seconds.
    """
    kw = {"check_front": False} | dict(kw)
    with Timer() as t:
        try:
            joints, failed = solve(model, uv, K, R0, **kw).joints, 0
        except ValueError:
            joints, failed = torch.full((uv.shape[0], 24, 3), float("nan"), dtype=uv.dtype), 0
            for i in range(uv.shape[0]):
                try:
                    joints[i] = solve(model, uv[i:i + 1], K[i:i + 1], R0[i:i + 1], **kw).joints[0]
                except ValueError:
                    failed += 1
    return joints, failed, t.s


def _scores(joints, s) -> dict:
    """MPJPE / PA-MPJPE means (mm, NaN scenes skipped) and the median root-depth ratio of fitted ``joints``."""
    e, pa = mpjpe(joints, s.joints), pa_mpjpe(joints, s.joints)
    ratio = joints[:, 0, 2] / s.joints[:, 0, 2]
    ok = torch.isfinite(e)
    return dict(mpjpe=float(e[ok].mean()) if ok.any() else float("nan"),
                pa_mpjpe=float(pa[ok].mean()) if ok.any() else float("nan"),
                depth_ratio=float(ratio[ok].median()) if ok.any() else float("nan"))


def _noise_label(sigma) -> str:
    return sigma if isinstance(sigma, str) else f"{sigma:g}"


def run(n: int = 32, seed: int = 0, presets=PRESETS, sigmas=SIGMAS, network: bool = True, passes: int = 3,
        solvers: dict | None = None, pool_n: int | None = None) -> dict:
    """Table 2 with noisy input on ``n`` seeded scenes per set; returns ``{"rows", "config", "network", "markdown"}``.

    Args:
        n: scenes per set (the same scenes as :func:`.table2.run` with the same seed).
        seed: the scenes' seed; the noise draws use ``seed`` too (offset per set).
        presets: Table 2 sets. sigmas: i.i.d. pixel noise levels. network: add the network-like column.
        passes: when > 1, each solver also runs with ``iters = passes`` (rows with ``passes`` = that number; the
            rows with ``passes`` = 1 are the preset as it is).
        solvers: name -> :func:`pliks_ref.pliks.solve` keywords (default :func:`available_solvers`).
        pool_n: held-out crops rendered for the network-like fields (default ``n``).

    Returns:
        ``rows``: dicts ``set, noise, method, passes, mpjpe, pa_mpjpe, depth_ratio, s_per_fit, failed``;
        ``network``: per set :func:`field_stats` of the fields used (on the network's vertices and spread to the
        mesh) and the i.i.d. reference; ``config``.
    """
    model = load_model()
    solvers = available_solvers() if solvers is None else solvers
    rows, net_stats = [], {}
    for pi, preset in enumerate(presets):
        s = make_scenes(model, n, seed=seed, preset=preset)
        K_f = fixed_intrinsics(s.crop_size, batch=n, dtype=s.K_crop.dtype)
        uv0, d0 = gt_uvd(s.verts, s.joints[:, 0], s.K_crop)
        z_uv, z_d = iid_noise(n, model.num_verts, seed * 1000 + 17 * pi + 1)
        o = _zero_pose(model, s)
        rows.append(dict(set=preset, noise="–", method="zero-pose oracle", passes=0,
                         mpjpe=float(mpjpe(o, s.joints).mean()), pa_mpjpe=float(pa_mpjpe(o, s.joints).mean()),
                         depth_ratio=float("nan"), s_per_fit=float("nan"), failed=0))
        cols = [(sg, sg * z_uv, (DEPTH_NOISE_M if sg > 0 else 0.0) * z_d) for sg in sigmas]
        if network:
            pool = network_pool(preset, pool_n or n)
            imap = nearest_map(model, pool["vertex_ids"])
            e_uv, e_d, pick = resample_fields(pool, n, seed * 1000 + 17 * pi + 2, imap, s.crop_size / pool["size"])
            net_stats[preset] = dict(
                crops=pick.tolist(), scale=s.crop_size / pool["size"],
                network_vertices=field_stats(pool["uv"][pick] * (s.crop_size / pool["size"]),
                                             model.segments[pool["vertex_ids"]]),
                mesh=field_stats(e_uv, model.segments), iid_mesh=field_stats(z_uv, model.segments),
                d_rms_m=float(e_d.pow(2).mean().sqrt()))
            cols.append(("network", e_uv, e_d))
        for sigma, e_uv, e_d in cols:
            X = lift_uvd(uv0 + e_uv, d0 + e_d, K_f, 7.0)
            label = _noise_label(sigma)
            base = dict(set=preset, noise=label, passes=0, depth_ratio=float("nan"), s_per_fit=float("nan"), failed=0)
            R_gt = estimate_rotations(model, X, s.betas, blend_power=BLEND_POWER)
            e = are_errors(model, R_gt, s.betas, s.verts, s.joints)
            rows.append(dict(base, method="ARE", mpjpe=e["mpjpe"], pa_mpjpe=_are_pa(model, R_gt, s.betas, s)))
            R0 = estimate_rotations(model, X, None, blend_power=BLEND_POWER)
            e = are_errors(model, R0, None, s.verts, s.joints)
            rows.append(dict(base, method="ARE (template)", mpjpe=e["mpjpe"], pa_mpjpe=_are_pa(model, R0, None, s)))
            for name, kw in solvers.items():
                for k in sorted({1, passes}):  # 1: the preset as it is; passes > 1: iters = passes
                    joints, failed, sec = _fit(model, s.uv + e_uv, s.K_crop, R0, kw if k == 1 else kw | {"iters": k})
                    rows.append(dict(base, method=name, passes=k, **_scores(joints, s), s_per_fit=sec / n,
                                     failed=failed))
    cols = ["set", "noise", "method", "passes", "mpjpe", "pa_mpjpe", "depth_ratio", "failed"]
    md = (f"Table 2 protocol under input noise, n = {n} scenes per set, seed {seed}, sets {list(presets)} "
          f"(narrow ~ 3DPW, agora ~ AGORA), all {model.num_verts} vertices, float64. noise: i.i.d. Gaussian σ on u, v "
          f"(crop px) for ARE's lift and PLIKS, and {DEPTH_NOISE_M * 100:g} cm on d for ARE (0 at σ = 0); `network`: "
          f"the shipped network's residual fields ({CHECKPOINT.name}, held-out crops, seed {HELDOUT_SEED}). "
          f"ARE: GT betas; ARE (template): PLIKS's initialisation. MPJPE / PA-MPJPE over 24 joints, mm; "
          f"depth_ratio: median of Z_root / Z_root^gt over the scenes. Solver presets: "
          f"{'paper, dlt, robust' if has_presets() else 'dlt only (solve() without presets)'}. "
          f"Machine: {machine_note()}.\n\n" + markdown_table(rows, cols))
    if net_stats:
        md += "\n\n" + _stats_table(net_stats)
    labels = [_noise_label(x) for x in sigmas] + (["network"] if network else [])
    md += "\n\n" + "\n\n".join(_summary_table(rows, preset, k, labels, net_stats.get(preset))
                                 for preset in presets for k in sorted({1, passes}))
    return {"rows": rows, "network": net_stats, "markdown": md,
            "config": dict(n=n, seed=seed, presets=list(presets), sigmas=list(sigmas), network=network,
                           passes=passes, solvers={k: dict(v) for k, v in solvers.items()},
                           presets_api=has_presets(), depth_noise_m=DEPTH_NOISE_M)}


def _zero_pose(model, s) -> torch.Tensor:
    """Joints ``[B, 24, 3]`` of the zero-pose oracle: GT root orientation, betas and translation, the rest zero."""
    p0 = torch.zeros_like(s.pose)
    p0[:, 0] = s.pose[:, 0]
    return model(betas=s.betas, pose=p0, transl=s.transl, pose_blendshapes=False).joints


def _are_pa(model, R_world, betas, s) -> float:
    """PA-MPJPE (mm) of the body posed with ARE's rotations and ``betas``."""
    from ..are import world_to_relative

    out = model(betas=betas, pose=world_to_relative(R_world, model.parents), pose_blendshapes=False)
    return float(pa_mpjpe(out.joints, s.joints).mean())


def _stats_table(stats: dict) -> str:
    """The network-like fields' RMS and correlation beside the i.i.d. draw's, as a markdown table."""
    rows = []
    for preset, st in stats.items():
        for where, key in (("network's vertices", "network_vertices"), ("mesh (6,890)", "mesh"),
                           ("i.i.d. σ = 1, mesh", "iid_mesh")):
            f = st[key]
            rows.append(dict(set=preset, field=where, rms_px=f["rms_px"], seg_mean_rms_px=f["seg_mean_rms_px"],
                             iid_expected_px=f["iid_seg_mean_rms_px"], ratio=f["ratio"],
                             d_rms_mm=st["d_rms_m"] * 1000 if key != "iid_mesh" else DEPTH_NOISE_M * 1000))
    return ("Residual fields (scenes' crop px, per coordinate): rms_px; seg_mean_rms_px = RMS of the per-segment "
            "mean residual; iid_expected_px = σ/sqrt(n_seg) for i.i.d. noise of that RMS; ratio = the two's "
            "quotient (1: uncorrelated).\n\n" + markdown_table(rows))


def _summary_table(rows: list[dict], preset: str, passes: int, labels: list[str], net: dict | None) -> str:
    """One set's rows as method x noise: MPJPE (mm) and, for PLIKS, the median root-depth ratio (markdown)."""
    head = [f"σ = {c} px" if c != "network" else f"network (RMS {net['mesh']['rms_px']:.1f} px)" for c in labels]
    methods = list(dict.fromkeys(r["method"] for r in rows if r["set"] == preset and r["passes"] in (0, passes)
                                 and r["method"] != "zero-pose oracle" and not (passes > 1 and r["passes"] == 0)))
    lines = [f"**{preset}**, PLIKS {passes} pass{'es' if passes > 1 else ''} (iters = {passes}): MPJPE mm / median "
             f"Z_root / Z_root^gt", "", "| method | " + " | ".join(head) + " |", "|---|" + "---|" * len(labels)]
    for m in methods:
        cells = []
        for c in labels:
            r = next(x for x in rows if x["set"] == preset and x["method"] == m and x["noise"] == c
                     and x["passes"] in (0, passes))
            cells.append(_fmt(r["mpjpe"]) + ("" if r["passes"] == 0 else " / " + _fmt(r["depth_ratio"])))
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    o = next(x for x in rows if x["set"] == preset and x["method"] == "zero-pose oracle")
    if passes > 1:
        return "\n".join(lines)
    return "\n".join(lines) + f"\n\nzero-pose oracle ({preset}): MPJPE {_fmt(o['mpjpe'])} mm, PA-MPJPE {_fmt(o['pa_mpjpe'])} mm"


def get(result: dict, preset: str, noise, method: str, key: str = "mpjpe", passes: int | None = None) -> float:
    """One number of a :func:`run` result.

    Args:
        result: :func:`run`'s dict. preset: the set. noise: a sigma (float), ``"network"`` or ``"–"`` (the oracle row).
        method: the row's method. key: the column. passes: the row's ``passes`` (default: the first matching row).

    Returns:
        the number (float).
    """
    label = _noise_label(noise)
    for r in result["rows"]:
        if r["set"] == preset and r["noise"] == label and r["method"] == method and \
                (passes is None or r["passes"] == passes):
            return r[key]
    raise KeyError((preset, label, method, passes))


def plot(result: dict, axes=None):
    """Root-depth ratio (left) and MPJPE (right) vs σ per set, one line per method (ARE dashed), network markers.

    Args:
        result: :func:`run`'s dict (or the recorded JSON). axes: optional ``[len(presets), 2]`` axes.

    Returns:
        the matplotlib figure.
    """
    import matplotlib.pyplot as plt

    presets = result["config"]["presets"]
    if axes is None:
        fig, axes = plt.subplots(len(presets), 2, figsize=(11, 3.8 * len(presets)), squeeze=False)
    fig = axes[0][0].figure
    sig = [float(x) for x in result["config"]["sigmas"]]
    methods = list(dict.fromkeys(r["method"] for r in result["rows"]  # (the chord-step variants: tables only)
                                 if r["method"] != "zero-pose oracle" and "chord" not in r["method"]))
    for (ax_d, ax_m), preset in zip(axes, presets):
        net = result.get("network", {}).get(preset)
        for i, m in enumerate(methods):
            c = f"C{i}"
            mpj = [get(result, preset, x, m, passes=None if m.startswith("ARE") else 1) for x in sig]
            style = "--" if m.startswith("ARE") else "-"
            lw = 4.5 if m == "PLIKS paper" else 1.5  # drawn under dlt, which it equals on pass 1
            ax_m.semilogy(sig, mpj, "o" + style, color=c, label=m, lw=lw, alpha=0.5 if lw > 2 else 1.0)
            if not m.startswith("ARE"):
                ax_d.plot(sig, [get(result, preset, x, m, "depth_ratio", passes=1) for x in sig], "o-", color=c,
                          label=m, lw=lw, alpha=0.5 if lw > 2 else 1.0)
            if net is not None:
                x = net["mesh"]["rms_px"]
                ax_m.semilogy([x], [get(result, preset, "network", m, passes=None if m.startswith("ARE") else 1)],
                              "*", color=c, ms=13, mec="k")
                if not m.startswith("ARE"):
                    ax_d.plot([x], [get(result, preset, "network", m, "depth_ratio", passes=1)], "*", color=c,
                              ms=13, mec="k")
        oracle = get(result, preset, "–", "zero-pose oracle")
        ax_m.axhline(oracle, color="k", lw=0.8, ls=":", label="zero-pose oracle")
        ax_d.axhline(1.0, color="k", lw=0.8)
        ax_d.set_ylabel("median Z_root / Z_root,gt")
        ax_m.set_ylabel("MPJPE (mm)")
        for ax in (ax_d, ax_m):
            ax.set_xlabel("σ (crop px; ★ = network residuals at their RMS)")
            ax.set_title(f"{preset} set, 1 PLIKS pass")
            ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0][1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig


__all__ = ["SIGMAS", "DEPTH_NOISE_M", "PRESETS", "SOLVERS", "run", "get", "plot", "has_presets", "available_solvers",
           "iid_noise", "nearest_map", "network_pool", "resample_fields", "field_stats"]

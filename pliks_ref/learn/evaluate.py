r"""Evaluate a trained network end to end on a rendered held-out set, in each ablation mode (paper Table 7).

``python -m pliks_ref eval --ckpt PATH --set narrow|wide --n N --seed S`` renders (or reuses from
the cache) ``N`` images of the preset with :func:`pliks_ref.learn.data.generate` (no crop jitter), runs
the network, then for each mode of :data:`pliks_ref.learn.pipeline.MODES`

* ``are``   — ARE only, weak perspective (the body from :math:`\tilde R, \tilde\beta`);
* ``weak``  — PLIKS with a near-orthographic K;
* ``fov``   — PLIKS with :math:`f = \sqrt{W^2 + H^2}` for the full image, cropped;
* ``known`` — PLIKS with the crop's true :math:`\hat K`;

and prints JSON: per mode the mean MPJPE, PA-MPJPE, PVE (root-aligned) and MRPE in mm, each with
its standard error (std / sqrt(N): the sampling noise of the set). Two rows put these in context:

* ``oracle`` — the **zero-pose oracle** (:func:`zero_pose_oracle`): the ground-truth root
  orientation, shape and root position, every other joint at zero rotation. What "no pose at all"
  scores on the same images; a network that sees must beat it by far.
* ``pixels`` — the network's 2D error: median and 90th percentile over all used vertices of the
  set (crop pixels), and the distal-limb mirror-confusion rate (:func:`pliks_ref.metrics.mirror_confusion`);
  and its root-relative vertex depth error :math:`|d - d^{gt}|` (median, mm) beside two baselines on the same
  vertices, :math:`d = 0` and the zero-pose oracle's depths (``depth_mm``, ``depth_zero_mm``, ``depth_oracle_mm``).

``--inputs`` (:data:`INPUTS`, :func:`solver_inputs`) replaces part of what ARE and PLIKS receive by the ground
truth, to show where the error comes from (the ``pixels`` entry always describes the network's own outputs):

* ``network`` (default): the network's outputs;
* ``oracle-w``: the confidences replaced by :math:`w_i = \exp(-(e_i / 3\,\mathrm{px})^2)` (at least
  :math:`10^{-3}`) of each vertex's *true* pixel error :math:`e_i`, in ARE and PLIKS (what perfectly calibrated
  confidences could give);
* ``gt-uv``: ARE as with ``network`` (its rotations and the network's betas are PLIKS's linearisation point), and
  PLIKS solving from the *ground-truth* pixels :math:`u, v` of the network's vertices, with the network's depths and
  confidences (what PLIKS could give if only the pixels were exact).

``--solver`` (:data:`SOLVERS`) picks PLIKS's solver: ``dlt``, the algebraic rows the network was trained with, or
``robust``, :func:`pliks_ref.pliks.solve`'s default preset (a Gauss-Newton step on the pixel error per pass); default:
the checkpoint's pinned choice (:func:`inference_solver`, ``dlt`` without one).
"""
from __future__ import annotations

import math

import torch

from ..metrics import mirror_confusion, mpjpe, mrpe, pa_mpjpe, pve
from .flip_test import flip_test, subset_mirror
from .pipeline import MODES, are_stage, pliks_stage, solver_intrinsics, targets, to_pixels

__all__ = ["INPUTS", "SOLVERS", "predict", "evaluate", "zero_pose_oracle", "summarise", "load_checkpoint", "run_eval",
           "run_ablation", "inference_params", "inference_flip", "inference_joint", "inference_solver", "heldout_loader",
           "sweep_regularisers", "format_table", "forward_tta", "solver_inputs"]

#: What ARE and PLIKS are fed (module docstring): the network's outputs, or parts of them replaced by the ground truth.
INPUTS = ("network", "oracle-w", "gt-uv")
#: PLIKS's solver at inference (:func:`~pliks_ref.learn.pipeline.pliks_stage`): the algebraic rows, or the robust preset.
SOLVERS = ("dlt", "robust")


def predict(net, model, batch: dict, size: int, modes=MODES, w_beta: float = 10.0, w_pose: float = 0.0,
            flip: bool = False, w_joint: float = 0.0, inputs: str = "network", iters: int = 1,
            solver: str = "dlt") -> dict:
    """Run the network and the requested pipeline stages on one batch (no grad).

    Args:
        net: the network (``forward(image) -> dict(uvd, w, betas, cam)``), with ``vertex_ids``.
        model: body model. batch: a collated :class:`pliks_ref.learn.data.ImageDataset` batch.
        size: crop side S. modes: subset of :data:`~pliks_ref.learn.pipeline.MODES`.
        w_beta, w_pose: PLIKS shape and pose regularisers (pixel units, :mod:`pliks_ref.learn.pipeline`).
        flip: average the network's outputs over the crop and its mirror image (:mod:`.flip_test`; needs the
            body model's ``mirror_index``).
        w_joint: PLIKS's joint-consistency weight (pixel units, :func:`~pliks_ref.learn.pipeline.pliks_stage`;
            0 = the paper's solver).
        inputs: what ARE and PLIKS are fed, one of :data:`INPUTS` (:func:`solver_inputs`; the module docstring).
        iters: PLIKS passes, each linearised at the last one's rotations (1 = the paper).
        solver: PLIKS's solver, one of :data:`SOLVERS` (:func:`~pliks_ref.learn.pipeline.pliks_stage`).

    Returns:
        dict mode -> :class:`~pliks_ref.learn.pipeline.StageOutput`, plus ``"net"`` -> the network outputs.
    """
    if inputs not in INPUTS:
        raise ValueError(f"inputs must be one of {INPUTS}, got {inputs!r}")
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    args = (size, modes, w_beta, w_pose, w_joint, inputs, iters, solver)
    with torch.no_grad():
        out = forward_tta(net, model, batch["image"], flip)
        ok = torch.stack([torch.isfinite(out[k]).flatten(1).all(1) for k in ("uvd", "w", "betas", "cam")]).all(0)  # [B]
        if bool(ok.all()):
            return {"net": out, **_stages(net.vertex_ids, model, out, batch, *args)}
        # a non-finite network output: score the other samples, NaN rows for these (counted by evaluate, not fatal)
        take = lambda d: {k: (v[ok] if isinstance(v, torch.Tensor) and v.dim() > 0 and v.shape[0] == ok.shape[0]  # noqa: E731
                              else v) for k, v in d.items()}
        st = _stages(net.vertex_ids, model, take(out), take(batch), *args) if bool(ok.any()) else None
        return {"net": out, **{m: _nan_rows(None if st is None else st[m], ok, model) for m in modes}}


def forward_tta(net, model, image: torch.Tensor, flip: bool) -> dict:
    """The network's outputs: ``net(image)``, or with ``flip`` its flip-test average (:func:`.flip_test.flip_test`).

    Args:
        net: the network (``vertex_ids``; ``forward(image) -> dict``). model: body model (``mirror_index`` for ``flip``).
        image: ``[B, 3, S, S]``. flip: the flip test.

    Returns:
        dict ``uvd [B, n, 3]``, ``w [B, n]``, ``betas [B, b]``, ``cam [B, 3]`` (and, without the flip test, the
        network's other outputs).
    """
    if not flip:
        return net(image)
    if getattr(model, "mirror_index", None) is None:
        raise ValueError("flip=True needs a body model with a mirror_index (the embedded open model has one)")
    return flip_test(net, image, subset_mirror(net.vertex_ids.cpu(), model.mirror_index.cpu()))


def solver_inputs(out: dict, gt_uvd: torch.Tensor | None, size: int, inputs: str = "network") -> tuple[dict, dict]:
    r"""What ARE and PLIKS are fed under ``inputs`` (:data:`INPUTS`, the module docstring).

    Args:
        out: network outputs ``uvd [B, n, 3]``, ``w [B, n]``.
        gt_uvd: ``[B, n, 3]`` the ground-truth uvd of the network's vertices (:func:`~pliks_ref.learn.pipeline.targets`;
            unused, may be None, for ``"network"``).
        size: crop side ``S`` (the oracle confidences are computed from errors in crop pixels).
        inputs: ``"network"``, ``"oracle-w"`` or ``"gt-uv"``.

    Returns:
        ``(are_in, pliks_in)``: two dicts ``uvd [B, n, 3]``, ``w [B, n]``.
    """
    if inputs not in INPUTS:
        raise ValueError(f"inputs must be one of {INPUTS}, got {inputs!r}")
    net_in = {"uvd": out["uvd"], "w": out["w"]}
    if inputs == "network":
        return net_in, net_in
    if inputs == "oracle-w":
        e = (to_pixels(out["uvd"][..., :2], size) - to_pixels(gt_uvd[..., :2], size)).norm(dim=-1)  # [B, n] px
        oracle = {"uvd": out["uvd"], "w": torch.exp(-(e / 3.0) ** 2).clamp_min(1e-3).to(out["w"].dtype)}
        return oracle, oracle
    gt_uv = torch.cat([gt_uvd[..., :2].to(out["uvd"].dtype), out["uvd"][..., 2:]], -1)  # true pixels, the net's d
    return net_in, {"uvd": gt_uv, "w": out["w"]}


def _stages(ids, model, out: dict, batch: dict, size: int, modes, w_beta: float, w_pose: float,
            w_joint: float = 0.0, inputs: str = "network", iters: int = 1, solver: str = "dlt") -> dict:
    """ARE and the PLIKS modes of :func:`predict` from finite network outputs ``out``."""
    gt_uvd = None if inputs == "network" else \
        targets(model, batch["pose"], batch["betas"], batch["transl"], batch["K"], size, ids)["uvd"]
    a, p = solver_inputs(out, gt_uvd, size, inputs)
    are = are_stage(model, a["uvd"], a["w"], out["betas"], out["cam"], size, ids)
    res = {}
    for mode in modes:
        if mode == "are":
            res[mode] = are
            continue
        K = solver_intrinsics(mode, batch["K"], size, batch.get("K_full"), batch.get("bbox_center"),
                              batch.get("bbox_size"), batch.get("rotation"))
        res[mode] = pliks_stage(model, p["uvd"], p["w"], out["betas"], out["cam"], size, ids, are.R_world,
                                K, w_beta=w_beta, w_pose=w_pose, w_joint=w_joint, iters=iters, solver=solver)
    return res


def zero_pose_oracle(model, pose: torch.Tensor, betas: torch.Tensor, transl: torch.Tensor):
    r"""The "no pose" reference: ground-truth root orientation, shape and translation, body pose zero.

    .. math::
        \theta^{0}_1 = \theta_1, \quad \theta^{0}_k = 0\ (k = 2..24), \qquad
        (V^0, J^0) = \mathrm{SMPL}(\theta^0, \beta, t)

    Args:
        model: the body model of the data. pose: ``[B, 24, 3]``; betas: ``[B, nb]``; transl: ``[B, 3]``.

    Returns:
        the :class:`~pliks_ref.body_model.BodyModel` output (``verts [B, N, 3]``, ``joints [B, 24, 3]``).
    """
    p0 = torch.zeros_like(pose)
    p0[:, 0] = pose[:, 0]
    return model(betas=betas, pose=p0, transl=transl, pose_blendshapes=False)


def _nan_rows(stage, ok: torch.Tensor, model):
    """A :class:`~pliks_ref.learn.pipeline.StageOutput` of the full batch: ``stage``'s rows where ``ok``, NaN elsewhere."""
    from .pipeline import StageOutput

    B = ok.shape[0]
    shapes = dict(R_rel=(24, 3, 3), R_world=(24, 3, 3), betas=(model.num_betas,), transl=(3,),
                  verts=(model.num_verts, 3), joints=(24, 3), joints2d=(24, 2))
    fields = {}
    for name, shp in shapes.items():
        x = torch.full((B,) + shp, float("nan"), dtype=model.dtype, device=ok.device)
        if stage is not None:
            x[ok] = getattr(stage, name).to(x.dtype)
        fields[name] = x
    return StageOutput(**fields)


def evaluate(net, model, loader, size: int, modes=MODES, w_beta: float = 10.0, max_batches: int | None = None,
             device="cpu", w_pose: float = 0.0, oracle: bool = True, flip: bool = False, w_joint: float = 0.0,
             inputs: str = "network", iters: int = 1, solver: str = "dlt") -> dict:
    """Per-sample errors over a data loader, summarised per mode (:func:`summarise`).

    Args:
        net, model, size, modes, w_beta, w_pose, flip, w_joint, inputs, iters, solver: as in :func:`predict`.
        loader: iterable of collated batches (images and ground truth).
        max_batches: stop after this many batches.
        oracle: add the ``oracle`` row (:func:`zero_pose_oracle`) and the ``pixels`` entry
            (``median``, ``p90`` pixel error over all used vertices, ``mirror`` confusion rate, the median
            depth errors ``depth_mm`` / ``depth_zero_mm`` / ``depth_oracle_mm``).

    Returns:
        dict mode -> dict metric -> mean (mm), ``<metric>_se`` standard error, and ``n``; with
        ``oracle`` also ``"oracle"`` (same metrics) and ``"pixels"``.
    """
    was_training = net.training
    net.eval()
    rows = tuple(modes) + (("oracle",) if oracle else ())
    per = {m: {"mpjpe": [], "pa_mpjpe": [], "pve": [], "mrpe": []} for m in rows}
    px, mirror, dep = [], [], {"net": [], "zero": [], "oracle": []}
    seg = model.segments[net.vertex_ids]  # [n]
    for i, batch in enumerate(loader):
        if max_batches is not None and i >= max_batches:
            break
        batch = {k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}
        gt = targets(model, batch["pose"], batch["betas"], batch["transl"], batch["K"], size, net.vertex_ids)
        res = predict(net, model, batch, size, modes, w_beta, w_pose, flip, w_joint, inputs, iters, solver)
        if oracle:
            res["oracle"] = zero_pose_oracle(model, batch["pose"], batch["betas"], batch["transl"])
            uv = to_pixels(res["net"]["uvd"][..., :2], size)  # [B, n, 2] pixels
            uv_gt = to_pixels(gt["uvd"][..., :2], size)
            fin = torch.isfinite(uv).flatten(1).all(1)  # [B] (non-finite outputs are counted by the mode rows)
            px.append((uv[fin] - uv_gt[fin]).norm(dim=-1).flatten())
            mirror.append(mirror_confusion(uv[fin], uv_gt[fin], seg).float())
            o = res["oracle"]
            d_gt = gt["uvd"][fin][..., 2]  # [b, n] root-relative depth (m)
            d_or = o.verts[fin][:, net.vertex_ids, 2] - o.joints[fin][:, :1, 2]  # [b, n]
            for k, d in (("net", res["net"]["uvd"][fin][..., 2]), ("zero", torch.zeros_like(d_gt)), ("oracle", d_or)):
                dep[k].append((d - d_gt).abs().flatten() * 1000)
        for m in rows:
            s = res[m]
            per[m]["mpjpe"].append(mpjpe(s.joints, gt["joints"]))
            per[m]["pa_mpjpe"].append(pa_mpjpe(s.joints, gt["joints"]))
            per[m]["pve"].append(pve(s.verts, gt["verts"], s.joints[:, 0], gt["joints"][:, 0]))
            per[m]["mrpe"].append(mrpe(s.joints[:, 0], gt["joints"][:, 0])["mrpe"])
    net.train(was_training)
    out = {m: summarise({k: torch.cat(v) for k, v in d.items()}) for m, d in per.items()}
    if oracle:
        e = torch.cat(px).double()
        out["pixels"] = {"median": float(e.median()), "p90": float(torch.quantile(e, 0.9)),
                         "mean": float(e.mean()), "mirror": float(torch.cat(mirror).mean()), "n": out["oracle"]["n"],
                         **{f"depth{'' if k == 'net' else '_' + k}_mm": float(torch.cat(v).median()) for k, v in dep.items()}}
    return out


def summarise(values: dict[str, torch.Tensor]) -> dict:
    """Mean and standard error (std / sqrt(n)) of each ``[n]`` per-sample metric; non-finite samples counted."""
    out = {}
    for k, v in values.items():
        v = v.double()
        ok = torch.isfinite(v)
        vv = v[ok]
        n = int(vv.numel())
        out[k] = float(vv.mean()) if n else float("nan")
        out[k + "_se"] = float(vv.std() / math.sqrt(n)) if n > 1 else float("nan")
        if int((~ok).sum()):
            out[k + "_nonfinite"] = int((~ok).sum())
    out["n"] = int(next(iter(values.values())).numel())
    return out


def load_checkpoint(path, map_location="cpu"):
    """Load a training checkpoint safely (``torch.load(weights_only=True)``) and rebuild its network.

    ``path`` is a file, or the name of a shipped checkpoint (``"small"``, when no such file is in the working folder):
    :func:`pliks_ref.resources.checkpoint_path` finds it in the installed package data or the checkout's
    ``data_samples/``, and says where it looked when it is in neither. The file is checked first
    (:func:`~pliks_ref.learn.runfiles.load_checked`): against its sha256 sidecar ``<path>.sha256`` when it has one (the
    shipped checkpoint must have one), whole, with finite weights.

    Returns:
        ``(net, model, ckpt)``: the network in eval mode, its body model, the checkpoint dict
        (``config``, ``epoch``, ``metrics`` ...).

    Raises:
        CheckpointError (a ``ValueError``): the file is corrupted, damaged, incomplete or does not fit its config's
        network, naming the file. FileNotFoundError: no such file.
    """
    from pathlib import Path

    from ..body_model import BodyModel
    from ..resources import CHECKPOINTS, checkpoint_path, is_shipped
    from .recipes import build
    from .runfiles import CheckpointError, load_checked

    if not Path(path).is_file() and str(path) in CHECKPOINTS:
        path = checkpoint_path(str(path))
    shipped = [name for name, file in CHECKPOINTS.items() if is_shipped(path, file)]
    if shipped and not Path(path).is_file():  # a shipped one's default place, empty: the other place, or a clear error
        path = checkpoint_path(shipped[0])
    ckpt = load_checked(path, need=("network", "config"), map_location=map_location, sha256=True if shipped else None)
    need = ("name", "backbone", "backbone_kw", "image_size", "per_segment", "num_betas", "w_beta")
    missing = [k for k in need if k not in ckpt["config"]]
    if missing:
        raise ValueError(f"{path}: the checkpoint's config lacks {missing} (a pliks_ref.learn.train config dict is "
                         f"needed)")
    model = BodyModel.load(num_betas=ckpt["config"]["num_betas"], kid=True)
    net = build(ckpt["config"], model)
    try:
        net.load_state_dict(ckpt["network"])
    except RuntimeError as e:
        raise CheckpointError(f"{path}: its weights do not fit its config's network "
                              f"({str(e).strip().splitlines()[0][:200]})") from None
    net.eval()
    return net, model, ckpt


def inference_params(ckpt: dict) -> tuple[float, float]:
    """``(w_beta, w_pose)`` for PLIKS at inference: the checkpoint's ``"inference"`` entry, else ``(config w_beta, 0)``."""
    inf = ckpt.get("inference") or {}
    return float(inf.get("w_beta", ckpt["config"]["w_beta"])), float(inf.get("w_pose", 0.0))


def inference_flip(ckpt: dict) -> bool:
    """Whether the checkpoint's ``"inference"`` entry chose the flip test (:mod:`.flip_test`); False without one."""
    return bool((ckpt.get("inference") or {}).get("flip", False))


def inference_joint(ckpt: dict) -> float:
    """PLIKS's joint-consistency weight that the checkpoint's ``"inference"`` entry chose; 0 (the paper's) without."""
    return float((ckpt.get("inference") or {}).get("w_joint", 0.0))


def inference_solver(ckpt: dict) -> str:
    """PLIKS's solver (:data:`SOLVERS`) that the checkpoint's ``"inference"`` entry pinned; ``"dlt"`` without one."""
    return str((ckpt.get("inference") or {}).get("solver", "dlt"))


def heldout_loader(set_name: str, n: int, seed: int, size: int, batch_size: int = 32, progress: bool = False):
    """A DataLoader (in order) over ``n`` crops of a held-out preset: :func:`~pliks_ref.learn.data.generate` without
    crop jitter (rendered once, then read from the cache). Test sets take the test seeds, validation the config's."""
    from .data import ImageDataset, generate

    path = generate(n=n, seed=seed, size=size, presets=(set_name,), jitter=False, progress=progress)
    return torch.utils.data.DataLoader(ImageDataset(path), batch_size=batch_size, shuffle=False)


def run_eval(ckpt: str, set_name: str = "wide", n: int = 256, seed: int = 1000, modes=MODES, batch_size: int = 32,
             progress: bool = True, w_beta: float | None = None, w_pose: float | None = None,
             flip: bool | None = None, w_joint: float | None = None, inputs: str = "network", iters: int = 1,
             solver: str | None = None) -> dict:
    """The ``eval`` command: render/reuse the held-out set, evaluate every mode, return the JSON-able dict.

    ``w_beta`` / ``w_pose``: PLIKS regularisers at inference. Default: the checkpoint's
    ``"inference"`` entry when it has one (values chosen on the validation set, recorded with how),
    else the training config's ``w_beta`` and no pose regulariser. ``flip``: the flip test (:mod:`.flip_test`);
    ``w_joint``: PLIKS's joint-consistency weight (0 = the paper's solver); default for both: the checkpoint's
    ``"inference"`` choice (off without one). ``inputs``: :data:`INPUTS` (the module docstring); ``iters``: PLIKS
    passes (1 = the paper); ``solver``: :data:`SOLVERS` (default: :func:`inference_solver`, ``"dlt"`` unless pinned).
    """
    net, model, info = load_checkpoint(ckpt)
    cfg = info["config"]
    size = cfg["image_size"]
    loader = heldout_loader(set_name, n, seed, size, batch_size, progress)
    wb0, wp0 = inference_params(info)
    wb = wb0 if w_beta is None else w_beta
    wp = wp0 if w_pose is None else w_pose
    fl = inference_flip(info) if flip is None else bool(flip)
    wj = inference_joint(info) if w_joint is None else float(w_joint)
    sv = inference_solver(info) if solver is None else solver
    res = evaluate(net, model, loader, size, modes, w_beta=wb, w_pose=wp, flip=fl, w_joint=wj, inputs=inputs,
                   iters=iters, solver=sv)
    return {"ckpt": str(ckpt), "config": cfg["name"], "set": set_name, "n": n, "seed": seed, "w_beta": wb,
            "w_pose": wp, "w_joint": wj, "flip": fl, "inputs": inputs, "iters": iters, "solver": sv, "modes": res}


def format_table(result: dict) -> str:
    """A Markdown table of a :func:`run_eval` result (mode rows; MPJPE / PA-MPJPE / PVE / MRPE ± s.e.)."""
    lines = ["| mode | MPJPE | PA-MPJPE | PVE | MRPE |", "|---|---|---|---|---|"]
    for m, r in result["modes"].items():
        if m == "pixels":
            continue
        cells = [f"{r[k]:.1f} ± {r[k + '_se']:.1f}" for k in ("mpjpe", "pa_mpjpe", "pve", "mrpe")]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    if "pixels" in result["modes"]:
        p = result["modes"]["pixels"]
        lines.append(f"\npixel error {p['median']:.2f} px median, {p['p90']:.2f} px p90; "
                     f"mirror confusion {100 * p['mirror']:.1f} % (oracle: zero body pose, GT root and shape)")
        if "depth_mm" in p:  # records written before the depth entry lack it
            lines.append(f"vertex depth error {p['depth_mm']:.0f} mm median (d = 0: {p['depth_zero_mm']:.0f} mm, "
                         f"zero-pose oracle: {p['depth_oracle_mm']:.0f} mm)")
    return "\n".join(lines)


def run_ablation(ckpt: str, n: int = 500, seed: int = 1000, sets=("wide", "narrow"), out: str | None = None,
                 command: str = "", progress: bool = True, w_beta: float | None = None,
                 w_pose: float | None = None, flip: bool | None = None, w_joint: float | None = None,
                 solver: str | None = None) -> dict:
    """The Table 7 pattern: :func:`run_eval` on each held-out set, every mode; optionally written as JSON to ``out``.

    Returns:
        ``{"command", "ckpt", "n", "seed", "sets": {set: run_eval result}, "margin": {set: 1 - known/are MPJPE}}``.
    """
    import json
    from pathlib import Path

    res = {"command": command, "ckpt": str(ckpt), "n": n, "seed": seed,
           "sets": {s: run_eval(ckpt, s, n, seed, progress=progress, w_beta=w_beta, w_pose=w_pose, flip=flip,
                                w_joint=w_joint, solver=solver) for s in sets}}
    res["margin"] = {s: 1.0 - r["modes"]["known"]["mpjpe"] / r["modes"]["are"]["mpjpe"] for s, r in res["sets"].items()}
    if out is not None:
        from .runfiles import atomic_write_text

        Path(out).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out, json.dumps(res, indent=2) + "\n")
    return res


def sweep_regularisers(net, model, loader, size: int, w_betas=(1.0, 3.0, 10.0, 30.0, 100.0),
                       w_poses=(0.0, 0.1, 1.0, 10.0), flip: bool = False, w_joints=(0.0,)) -> list[dict]:
    """PLIKS-known MPJPE / PA-MPJPE over a grid of inference regularisers (network and ARE run once per batch).

    ``flip``: the network's outputs are the flip test's (:mod:`.flip_test`); every row records it. ``w_joints``:
    PLIKS's joint-consistency weights to try (0 = the paper's solver; :func:`~pliks_ref.learn.pipeline.pliks_stage`).

    For choosing ``(w_beta, w_pose)`` on a *validation* set (never on the test sets).

    Returns:
        list of ``{"w_beta", "w_pose", "w_joint", "mpjpe", "pa_mpjpe"}`` (means, mm), plus one ``{"mode": "are", ...}``
        row.
    """
    net.eval()
    ids = net.vertex_ids
    errs = {(wb, wp, wj): ([], []) for wb in w_betas for wp in w_poses for wj in w_joints}
    are_e = ([], [])
    with torch.no_grad():
        for batch in loader:
            gt = targets(model, batch["pose"], batch["betas"], batch["transl"], batch["K"], size, ids)
            out = forward_tta(net, model, batch["image"], flip)
            are = are_stage(model, out["uvd"], out["w"], out["betas"], out["cam"], size, ids)
            are_e[0].append(mpjpe(are.joints, gt["joints"]))
            are_e[1].append(pa_mpjpe(are.joints, gt["joints"]))
            for (wb, wp, wj), (e1, e2) in errs.items():
                pk = pliks_stage(model, out["uvd"], out["w"], out["betas"], out["cam"], size, ids, are.R_world,
                                 batch["K"], w_beta=wb, w_pose=wp, w_joint=wj)
                e1.append(mpjpe(pk.joints, gt["joints"]))
                e2.append(pa_mpjpe(pk.joints, gt["joints"]))
    rows = [{"mode": "are", "flip": flip, "mpjpe": float(torch.cat(are_e[0]).mean()),
             "pa_mpjpe": float(torch.cat(are_e[1]).mean())}]
    for (wb, wp, wj), (e1, e2) in errs.items():
        rows.append({"w_beta": wb, "w_pose": wp, "w_joint": wj, "flip": flip, "mpjpe": float(torch.cat(e1).nanmean()),
                     "pa_mpjpe": float(torch.cat(e2).nanmean())})
    return rows

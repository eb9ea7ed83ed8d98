r"""Evaluate a trained network end to end on a rendered held-out set, in each ablation mode (paper Table 6).

``python -m pliks_ref eval --ckpt PATH --set narrow|wide --n N --seed S`` renders (or reuses from
the cache) ``N`` images of the preset with :func:`pliks_ref.data.generate` (no crop jitter), runs
the network, then for each mode of :data:`pliks_ref.pipeline.MODES`

* ``are``   — ARE only, weak perspective (the body from :math:`\tilde R, \tilde\beta`);
* ``weak``  — PLIKS with a near-orthographic K;
* ``fov``   — PLIKS with :math:`f = \sqrt{W^2 + H^2}` for the full image, cropped;
* ``known`` — PLIKS with the crop's true :math:`\hat K`;

and prints JSON: per mode the mean MPJPE, PA-MPJPE, PVE (root-aligned) and MRPE in mm, each with
its standard error (std / sqrt(N): the sampling noise of the set).
"""
from __future__ import annotations

import math

import torch

from .metrics import mpjpe, mrpe, pa_mpjpe, pve
from .pipeline import MODES, are_stage, pliks_stage, solver_intrinsics, targets

__all__ = ["predict", "evaluate", "summarise", "load_checkpoint", "run_eval", "format_table"]


def predict(net, model, batch: dict, size: int, modes=MODES, w_beta: float = 10.0) -> dict:
    """Run the network and the requested pipeline stages on one batch (no grad).

    Args:
        net: the network (``forward(image) -> dict(uvd, w, betas, cam)``), with ``vertex_ids``.
        model: body model. batch: a collated :class:`pliks_ref.data.ImageDataset` batch.
        size: crop side S. modes: subset of :data:`~pliks_ref.pipeline.MODES`.
        w_beta: PLIKS shape regulariser (pixel units, :mod:`pliks_ref.pipeline`).

    Returns:
        dict mode -> :class:`~pliks_ref.pipeline.StageOutput`, plus ``"net"`` -> the network outputs.
    """
    ids = net.vertex_ids
    with torch.no_grad():
        out = net(batch["image"])
        are = are_stage(model, out["uvd"], out["w"], out["betas"], out["cam"], size, ids)
        res = {"net": out}
        for mode in modes:
            if mode == "are":
                res[mode] = are
                continue
            K = solver_intrinsics(mode, batch["K"], size, batch.get("K_full"), batch.get("bbox_center"),
                                  batch.get("bbox_size"), batch.get("rotation"))
            res[mode] = pliks_stage(model, out["uvd"], out["w"], out["betas"], out["cam"], size, ids, are.R_world,
                                    K, w_beta=w_beta)
    return res


def evaluate(net, model, loader, size: int, modes=MODES, w_beta: float = 10.0, max_batches: int | None = None,
             device="cpu") -> dict:
    """Per-sample errors over a data loader, summarised per mode (:func:`summarise`).

    Args:
        net, model, size, modes, w_beta: as in :func:`predict`.
        loader: iterable of collated batches (images and ground truth).
        max_batches: stop after this many batches.

    Returns:
        dict mode -> dict metric -> mean (mm), ``<metric>_se`` standard error, and ``n``.
    """
    was_training = net.training
    net.eval()
    per = {m: {"mpjpe": [], "pa_mpjpe": [], "pve": [], "mrpe": []} for m in modes}
    for i, batch in enumerate(loader):
        if max_batches is not None and i >= max_batches:
            break
        batch = {k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}
        gt = targets(model, batch["pose"], batch["betas"], batch["transl"], batch["K"], size, net.vertex_ids)
        res = predict(net, model, batch, size, modes, w_beta)
        for m in modes:
            s = res[m]
            per[m]["mpjpe"].append(mpjpe(s.joints, gt["joints"]))
            per[m]["pa_mpjpe"].append(pa_mpjpe(s.joints, gt["joints"]))
            per[m]["pve"].append(pve(s.verts, gt["verts"], s.joints[:, 0], gt["joints"][:, 0]))
            per[m]["mrpe"].append(mrpe(s.joints[:, 0], gt["joints"][:, 0])["mrpe"])
    net.train(was_training)
    return {m: summarise({k: torch.cat(v) for k, v in d.items()}) for m, d in per.items()}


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

    Returns:
        ``(net, model, ckpt)``: the network in eval mode, its body model, the checkpoint dict
        (``config``, ``epoch``, ``metrics`` ...).
    """
    from .body_model import BodyModel
    from .train import build

    ckpt = torch.load(path, map_location=map_location, weights_only=True)
    if not isinstance(ckpt, dict) or "network" not in ckpt or "config" not in ckpt:
        raise ValueError(f"{path} is not a pliks_ref training checkpoint (needs 'network' and 'config' keys)")
    model = BodyModel.load(num_betas=ckpt["config"]["num_betas"], kid=True)
    net = build(ckpt["config"], model)
    net.load_state_dict(ckpt["network"])
    net.eval()
    return net, model, ckpt


def run_eval(ckpt: str, set_name: str = "wide", n: int = 256, seed: int = 1000, modes=MODES, batch_size: int = 32,
             progress: bool = True) -> dict:
    """The ``eval`` command: render/reuse the held-out set, evaluate every mode, return the JSON-able dict."""
    from .data import ImageDataset, generate

    net, model, info = load_checkpoint(ckpt)
    cfg = info["config"]
    size = cfg["image_size"]
    path = generate(n=n, seed=seed, size=size, presets=(set_name,), jitter=False, progress=progress)
    loader = torch.utils.data.DataLoader(ImageDataset(path), batch_size=batch_size, shuffle=False)
    res = evaluate(net, model, loader, size, modes, w_beta=cfg["w_beta"])
    return {"ckpt": str(ckpt), "config": cfg["name"], "set": set_name, "n": n, "seed": seed, "modes": res}


def format_table(result: dict) -> str:
    """A Markdown table of a :func:`run_eval` result (mode rows; MPJPE / PA-MPJPE / PVE / MRPE ± s.e.)."""
    lines = ["| mode | MPJPE | PA-MPJPE | PVE | MRPE |", "|---|---|---|---|---|"]
    for m, r in result["modes"].items():
        cells = [f"{r[k]:.1f} ± {r[k + '_se']:.1f}" for k in ("mpjpe", "pa_mpjpe", "pve", "mrpe")]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


"""Ship a trained checkpoint: choose PLIKS's inference regularisers on the validation set, write data_samples/.

``python tools/ship_checkpoint.py runs/small/model.pt data_samples/pliks_small.pt [--config-name small]``

Reads the training ``model.pt`` (network + config + final validation metrics; ``weights_only=True``),
evaluates PLIKS-known on the config's validation set (wide FOV, ``val_seed``, never a test seed)
over a grid of ``(w_beta, w_pose, w_joint)`` (:func:`pliks_ref.learn.evaluate.sweep_regularisers`; ``w_joint`` = 0 is
the paper's solver, > 0 adds the joint-consistency rows) without and with the flip test
(:data:`FLIPS`, :mod:`pliks_ref.learn.flip_test`), stores the best
as the checkpoint's ``"inference"`` entry together with the grid and how it was chosen, and saves
the result (network weights and buffers, config, metrics: a few MB, no optimiser state) atomically, with its sha256
in ``<dst>.sha256`` (``sha256sum`` format), which loading it checks.
"""
from __future__ import annotations

import argparse
import json

import torch

from pliks_ref.learn.data import ImageDataset, generate
from pliks_ref.learn.evaluate import load_checkpoint, sweep_regularisers
from pliks_ref.learn.runfiles import atomic_save, write_sha256

#: The test-time augmentations compared on validation: without and with the flip test.
FLIPS = (False, True)
#: The PLIKS regulariser grid (pixel units, :func:`pliks_ref.learn.pipeline.pliks_stage`).
GRID = dict(w_betas=(1.0, 3.0, 10.0, 30.0, 100.0), w_poses=(0.0, 0.1, 1.0, 3.0, 10.0), w_joints=(0.0, 0.1, 0.3, 1.0))


def renamed_config(cfg: dict, name: str) -> dict:
    """``cfg`` under the name ``name``; raises ``ValueError`` naming the fields where it differs from ``CONFIGS[name]``.

    A field that ``TrainConfig`` gained after the run was written takes its default (as on ``--resume``).
    """
    from dataclasses import asdict

    from pliks_ref.learn.train import CONFIGS, fill_defaults

    if name not in CONFIGS:
        raise ValueError(f"--config-name must be one of {sorted(CONFIGS)}, got {name!r}")
    want = json.loads(json.dumps(asdict(CONFIGS[name])))  # tuples -> lists, as in the checkpoint's JSON-like dict
    cfg = fill_defaults(cfg)
    got = json.loads(json.dumps(cfg))
    diff = sorted(k for k in set(want) | set(got) if k != "name" and want.get(k) != got.get(k))
    if diff:
        raise ValueError(f"the run's config differs from CONFIGS[{name!r}] in {diff}: it was not trained by it")
    return dict(cfg, name=name)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("src")
    p.add_argument("dst")
    p.add_argument("--config-name", default=None,
                   help="record the run under this CONFIGS name (the run's config must equal it in every other field; "
                        "for a run launched as another config plus --set overrides)")
    args = p.parse_args()
    net, model, ck = load_checkpoint(args.src)
    cfg = ck["config"]
    if args.config_name is not None:
        cfg = ck["config"] = renamed_config(cfg, args.config_name)
    import math
    path = generate(n=cfg["n_val"], seed=cfg["val_seed"], size=cfg["image_size"], presets=(cfg["val_set"],),
                    jitter=False, progress=False, spread=cfg.get("pose_spread", 0.5),
                    max_heading=cfg.get("max_heading", math.pi))  # the validation set the run itself used
    loader = torch.utils.data.DataLoader(ImageDataset(path), batch_size=32, shuffle=False)
    rows = [r for flip in FLIPS for r in sweep_regularisers(net, model, loader, cfg["image_size"], flip=flip, **GRID)]
    grid = [r for r in rows if "w_beta" in r]
    best = min(grid, key=lambda r: r["mpjpe"])
    ck["inference"] = {"w_beta": best["w_beta"], "w_pose": best["w_pose"], "w_joint": best["w_joint"],
                       "flip": best["flip"], "selected_on": f"validation set: {cfg['val_set']} preset, n = {cfg['n_val']}, "
                                                            f"seed {cfg['val_seed']} (lowest PLIKS-known MPJPE)",
                       "grid": rows}
    atomic_save({k: ck[k] for k in ("network", "config", "epoch", "metrics", "seconds", "world_size", "inference")
                 if k in ck}, args.dst)
    side = write_sha256(args.dst)  # checked by pliks_ref.learn.evaluate.load_checkpoint
    print(json.dumps(rows, indent=1))
    are = next(r for r in rows if r.get("mode") == "are" and r["flip"] == best["flip"])
    print(f"chose w_beta = {best['w_beta']}, w_pose = {best['w_pose']}, w_joint = {best['w_joint']}, "
          f"flip = {best['flip']}: val MPJPE {best['mpjpe']:.1f} mm (ARE {are['mpjpe']:.1f}); wrote {args.dst} and {side}")


if __name__ == "__main__":
    main()

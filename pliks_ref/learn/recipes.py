r"""The training recipes: :class:`TrainConfig` (everything a run depends on) and :data:`CONFIGS` (the named ones).

Each shipped checkpoint records its config as a plain dict; :data:`CONFIGS` keeps the recipe of every checkpoint
shipped so far and of the candidates measured against them (``small_v1`` ... ``small_v9``; v10 is ``small``), each with the measurement
that retired it, so a row of ``docs/results/training.md`` names a config that still trains. ``small`` is the shipped checkpoint's recipe (``make train-small``); ``tiny`` is notebook
06's run; ``full`` the paper-scale schedule for a GPU. Used by :mod:`.train` (which re-exports these names),
``tools/ship_checkpoint.py`` (``--config-name``) and ``python -m pliks_ref train --config NAME --set KEY=VALUE``
(:func:`parse_overrides`).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

from .losses import LOSS_WEIGHTS
from .models.network import CONFIGS as NET_CONFIGS

__all__ = ["TrainConfig", "CONFIGS", "parse_overrides", "fill_defaults", "same_config"]


@dataclass
class TrainConfig:
    """Everything a run depends on (saved in every checkpoint as a plain dict)."""

    name: str
    image_size: int = 128
    n_train: int = 20000
    n_val: int = 256
    data_seed: int = 0
    data_rounds: int = 1  # epochs split into this many blocks, block r on the set at data_seed + r (train_data)
    val_seed: int = 10_000
    val_set: str = "wide"
    kid_fraction: float = 0.2
    backbone: str = "hrnet"
    backbone_kw: dict = field(default_factory=dict)
    per_segment: int = 40
    num_betas: int = 11
    batch_size: int = 32
    epochs_pre: int = 6
    epochs_stab: int = 1
    epochs_pliks: int = 4
    lr_pre: float = 1e-4
    lr_pliks: float = 5e-5
    w_beta_stab: tuple = (100.0, 10.0)
    w_pose_stab: float = 10.0
    w_beta: float = 10.0
    w_joint: float = 0.0  # PLIKS's joint-consistency rows in the loop (stab and pliks phases, and validation); 0 = paper
    lr_schedule: str = "cosine"
    grad_clip: float = 5.0
    seed: int = 0
    loss_weights: dict = field(default_factory=lambda: dict(LOSS_WEIGHTS))
    heatmap_sigma: float = 1.0
    flip: float = 0.0
    pose_spread: float = 0.5
    max_heading: float = math.pi
    init_from: str = ""  # start (not resume) from this run's network weights (train.load_init); "" = from scratch

    @property
    def epochs(self) -> int:
        return self.epochs_pre + self.epochs_stab + self.epochs_pliks


_SMALL_V3 = TrainConfig(name="small_v3", image_size=128, n_train=20000, n_val=256, backbone="hrnet",
                        backbone_kw=dict(width=16, stem_width=16, modules=(1, 1), blocks=1, kernel=1, bf16=True,
                                         depth_range=1.0, layout=256),
                        per_segment=40, batch_size=32, epochs_pre=7, epochs_stab=1, epochs_pliks=1,
                        lr_pre=1e-3, lr_pliks=2e-4, flip=0.5, init_from="runs/small_v2/model.pt",
                        loss_weights=dict(LOSS_WEIGHTS, heatmap=1.0))

# v5 (shipped before v6; docs/results/training.md, "One larger network from scratch"): the network of
# models.CONFIGS["small"] (HRNet w24, 2 blocks per branch, 0.71 M backbone parameters, bf16, depth heatmap and layout
# input of psi_d) trained from scratch in one run, 26 ARE + 1 stabilisation + 2 PLIKS epochs on 20,000 crops; ~2.6 h on
# 2 CPU cores. It spends the budget the v2 -> v3 -> v4 chain spent in 3 + 5 PLIKS-phase epochs on ARE-phase steps.
_SMALL_V5 = replace(_SMALL_V3, name="small_v5", init_from="", epochs_pre=26, epochs_stab=1, epochs_pliks=2,
                    lr_pre=2e-3, lr_pliks=2e-4,
                    backbone_kw={k: v for k, v in NET_CONFIGS["small"].items()
                                 if k not in ("backbone", "image_size", "per_segment")})

# v6 (shipped before v7), step 1 of 2 of `small`: v5's recipe on twice the rendered crops at the same number of ARE
# steps (40,000 x 13 epochs = 20,000 x 26), then 1 stabilisation and 1 PLIKS epoch of 40,000; ~2 h 25 min on 2 cores.
_SMALL_V6 = replace(_SMALL_V5, name="small_v6", n_train=40_000, epochs_pre=13, epochs_pliks=1)

# v8 (issue 11, tenth/eleventh sessions; not shipped): v6's network from scratch on five rounds of 40,000 crops
# (data_rounds 5: three epochs on each of the sets at seeds 0-4, 200,000 distinct crops), 14 ARE epochs then 1 PLIKS
# epoch at 1e-4, no stabilisation epoch; one run in place of v7's two steps (~2 h 32 min at v6's epoch speed). It tied
# v7 on ARE, pixels and the mirror rate and was 1.8 mm behind on validation PLIKS-known (training.md, tenth session)
_SMALL_V8 = replace(_SMALL_V6, name="small_v8", data_rounds=5, epochs_pre=14, epochs_stab=0, epochs_pliks=1,
                    lr_pliks=1e-4)

# v7 (shipped before v9), step 2 of 2 after small_v6: 40,000 crops v6 never saw (data_seed 1), 2 ARE epochs at
# lr 5e-4 -> 5e-5 and 1 PLIKS epoch at 1e-4 -> 1e-5, no stabilisation epoch; ~40 min
_SMALL_V7 = replace(_SMALL_V6, name="small_v7", init_from="runs/small_v6/model.pt", data_seed=1, epochs_pre=2,
                    lr_pre=5e-4, epochs_stab=0, epochs_pliks=1, lr_pliks=1e-4)

CONFIGS = {
    # under nbmake (notebook 06) and the DDP test: 64 px, 1024 images, ~90 s of training on 2 cores. An easier pose
    # distribution than the test sets' (spread 0.3, bodies turned at most 1 rad from the camera) so that a student sees
    # the network learn within the notebook's budget. Measured (docs/results/training.md, sixteenth session): pixels
    # 6.5 -> 2.9 px and PLIKS-known PA-MPJPE -32 % in float32, 6.5 -> 2.8 px and -28 % in bf16; 8 epochs at lr 3e-3
    # (before) gave -23 % in float32, -26 % in bf16
    "tiny": TrainConfig(name="tiny", image_size=64, n_train=1024, n_val=64, backbone="hrnet",
                        backbone_kw=dict(width=8, stem_width=16, modules=(1, 1), blocks=1, kernel=1, bf16=True),
                        per_segment=40, batch_size=16, epochs_pre=10, epochs_stab=1, epochs_pliks=1, lr_pre=5e-3,
                        lr_pliks=5e-4, flip=0.5, pose_spread=0.3, max_heading=1.0,
                        loss_weights=dict(LOSS_WEIGHTS, heatmap=1.0)),
    # the shipped checkpoint (v10; docs/results/training.md, "The shipped checkpoint v10"), step 2 of 2: small_v6's
    # network on 40,000 crops it never saw (data_seed 1), 2 ARE epochs at lr 2e-3 and 1 PLIKS epoch at 1e-4; ~37 min.
    # v7's step 2 at four times its ARE learning rate (arm L2, sixteenth session), so it costs what v7's did
    "small": replace(_SMALL_V7, name="small", lr_pre=2e-3),
    # v9 (shipped before v10): the same step 2 at lr 1e-3 (arm L1 of the twelfth session)
    "small_v9": replace(_SMALL_V7, name="small_v9", lr_pre=1e-3),
    # v7 (shipped before v9): the same step 2 at lr 5e-4 (arm D of the eighth session)
    "small_v7": _SMALL_V7,
    "small_v8": _SMALL_V8,
    "small_v6": _SMALL_V6,
    "small_v5": _SMALL_V5,
    # v4 (shipped before v5): small_v3's network trained on (the "longer training" lever of issue 11's study): 8 more
    # ARE epochs at half v3's learning rate, 1 stabilisation and 2 PLIKS epochs. The third step of the v2 -> v3 -> v4
    # chain (~3 h in all).
    "small_v4": replace(_SMALL_V3, name="small_v4", epochs_pre=8, epochs_pliks=2, lr_pre=5e-4,
                        init_from="runs/small_v3/model.pt"),
    # v3: small_v2's network fine-tuned with the depth heatmap (depth_range: its vertex depths were no better than
    # d = 0) and the layout input of psi_d; ~45 min on 2 CPU cores. The second step of `small_v4`.
    "small_v3": _SMALL_V3,
    # v2 (2026-12-15, ~60 min on 2 CPU cores): the bf16 backbone and the heatmap loss L_H moved the pixels at equal
    # time; flips (p = 0.5) were not measured alone. The first step of `small_v4`.
    "small_v2": TrainConfig(name="small_v2", image_size=128, n_train=20000, n_val=256, backbone="hrnet",
                            backbone_kw=dict(width=16, stem_width=16, modules=(1, 1), blocks=1, kernel=1, bf16=True),
                            per_segment=40, batch_size=32, epochs_pre=9, epochs_stab=1, epochs_pliks=2,
                            lr_pre=2e-3, lr_pliks=2e-4, flip=0.5,
                            loss_weights=dict(LOSS_WEIGHTS, heatmap=1.0)),
    # the previous shipped recipe (58 min, 2026-12-13), kept for the study's baseline rows
    "small_v1": TrainConfig(name="small_v1", image_size=128, n_train=20000, n_val=256, backbone="hrnet",
                            backbone_kw=dict(width=16, stem_width=16, modules=(1, 1), blocks=1, kernel=1),
                            per_segment=40, batch_size=32, epochs_pre=9, epochs_stab=1, epochs_pliks=3,
                            lr_pre=2e-3, lr_pliks=2e-4),
    # paper-scale schedule (20 + 2 + 30 epochs, lr 1e-4 / 5e-5, 224 px, HRNet-W32-like): for a GPU
    "full": TrainConfig(name="full", image_size=224, n_train=100_000, n_val=1000, backbone="hrnet",
                        backbone_kw=dict(width=32, num_branches=3, modules=(1, 1), blocks=2, kernel=3),
                        per_segment=40, batch_size=32, epochs_pre=20, epochs_stab=2, epochs_pliks=30,
                        lr_pre=1e-4, lr_pliks=5e-5, lr_schedule="constant"),
}


def parse_overrides(items: list[str]) -> dict:
    """``["epochs_pre=2", "backbone_kw={\"width\": 8}"]`` -> TrainConfig overrides (values parsed as JSON, else str)."""
    import json
    from dataclasses import fields

    names = {f.name for f in fields(TrainConfig)}
    out = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or key not in names:
            raise ValueError(f"--set expects KEY=VALUE with KEY a TrainConfig field ({sorted(names)}), got {item!r}")
        try:
            v = json.loads(val)
        except json.JSONDecodeError:
            v = val
        out[key] = tuple(v) if isinstance(v, list) else v
    return out


def fill_defaults(saved: dict) -> dict:
    """A checkpoint's stored config with every :class:`TrainConfig` field it lacks (added after it was written) at
    that field's default, as plain Python."""
    defaults = _plain(asdict(TrainConfig(name=saved.get("name", ""))))
    return {**{k: v for k, v in defaults.items() if k not in saved}, **saved}


def same_config(saved: dict, cfg: TrainConfig) -> bool:
    """Whether a checkpoint's stored config is ``cfg``; a field added to :class:`TrainConfig` after the checkpoint was
    written counts as equal when ``cfg`` keeps that field's default (so runs survive new, default-off options)."""
    return fill_defaults(saved) == _plain(asdict(cfg))


def _plain(x):
    """Config/metrics as plain Python (tuples -> lists) so ``weights_only`` loading and comparison work."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, float) and math.isnan(x):
        return None
    return x

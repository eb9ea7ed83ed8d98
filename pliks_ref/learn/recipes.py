r"""The training recipes: :class:`TrainConfig` (everything a run depends on) and :data:`CONFIGS` (the named ones).

* ``tiny``: notebook 06's run (64 px, ~4–5 min on 2 CPU cores);
* ``small_base`` then ``small``: the shipped checkpoint ``data_samples/pliks_small.pt`` in two runs
  (``make train-small``): ``small_base`` trains the network from scratch, ``small`` fine-tunes it on crops it has
  not seen;
* ``full``: the paper-scale schedule, for a GPU.

A checkpoint records its config as a plain dict, from which :func:`build` rebuilds its network (for :mod:`.train`
and :mod:`.evaluate`). Used by :mod:`.train` (which re-exports these names), ``tools/ship_checkpoint.py``
(``--config-name``) and ``python -m pliks_ref train --config NAME --set KEY=VALUE`` (:func:`parse_overrides`). The
networks are those of :data:`pliks_ref.learn.models.NETWORKS`.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

from .losses import LOSS_WEIGHTS

__all__ = ["TrainConfig", "CONFIGS", "RETIRED", "build", "check_field", "parse_overrides", "fill_defaults", "same_config"]


@dataclass
class TrainConfig:
    """Everything a run depends on (saved in every checkpoint as a plain dict)."""

    name: str
    image_size: int = 128
    n_train: int = 20000
    n_val: int = 256
    data_seed: int = 0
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

    def validate(self) -> "TrainConfig":
        """Check every field's type and range, and ``n_train >= batch_size`` and ``epochs >= 1``; returns ``self``.

        Raises:
            TypeError / ValueError: naming the field and what it accepts.
        """
        for f in fields(self):
            check_field(f.name, getattr(self, f.name))
        if self.epochs < 1:
            raise ValueError(f"epochs_pre + epochs_stab + epochs_pliks must be >= 1, got {self.epochs}")
        if self.n_train < self.batch_size:
            raise ValueError(f"n_train ({self.n_train}) must be >= batch_size ({self.batch_size}): training drops "
                             f"the last incomplete batch, so no step would run")
        return self


CONFIGS: dict[str, TrainConfig] = {
    # notebook 06 and the DDP test: 64 px, 1024 images, ~90 s of training on 2 cores. An easier pose distribution
    # than the test sets' (spread 0.3, bodies turned at most 1 rad from the camera), so that the network visibly
    # learns within the notebook's budget.
    "tiny": TrainConfig(name="tiny", image_size=64, n_train=1024, n_val=64,
                        backbone_kw=dict(width=8, stem_width=16, modules=(1, 1), blocks=1, kernel=1, bf16=True),
                        batch_size=16, epochs_pre=10, epochs_pliks=1, lr_pre=5e-3, lr_pliks=5e-4,
                        loss_weights=dict(LOSS_WEIGHTS, heatmap=1.0), flip=0.5, pose_spread=0.3, max_heading=1.0),
    # step 1 of 2 of the shipped checkpoint: NETWORKS["small"] from scratch on 40,000 crops, 13 ARE epochs,
    # 1 stabilisation and 1 PLIKS epoch; ~2 h 25 min on 2 CPU cores.
    "small_base": TrainConfig(name="small_base", n_train=40_000,
                              backbone_kw=dict(width=24, stem_width=16, modules=(1, 1), blocks=2, kernel=1, bf16=True,
                                               depth_range=1.0, layout=256),
                              epochs_pre=13, epochs_pliks=1, lr_pre=2e-3, lr_pliks=2e-4,
                              loss_weights=dict(LOSS_WEIGHTS, heatmap=1.0), flip=0.5),
    # step 2 of 2, the shipped checkpoint's recipe: small_base's network on 40,000 crops it never saw (data_seed 1),
    # 2 ARE epochs at lr 2e-3 and 1 PLIKS epoch at 1e-4, no stabilisation epoch; ~37 min on 2 CPU cores.
    "small": TrainConfig(name="small", n_train=40_000, data_seed=1,
                         backbone_kw=dict(width=24, stem_width=16, modules=(1, 1), blocks=2, kernel=1, bf16=True,
                                          depth_range=1.0, layout=256),
                         epochs_pre=2, epochs_stab=0, epochs_pliks=1, lr_pre=2e-3, lr_pliks=1e-4,
                         loss_weights=dict(LOSS_WEIGHTS, heatmap=1.0), flip=0.5, init_from="runs/small_base/model.pt"),
    # the paper-scale schedule (20 + 2 + 30 epochs, lr 1e-4 / 5e-5, 224 px, an HRNet-W32-like backbone): for a GPU
    "full": TrainConfig(name="full", image_size=224, n_train=100_000, n_val=1000,
                        backbone_kw=dict(width=32, num_branches=3, modules=(1, 1), blocks=2, kernel=3),
                        epochs_pre=20, epochs_stab=2, epochs_pliks=30, lr_schedule="constant"),
}


def build(cfg: dict, model):
    """The network of a config dict (``asdict(TrainConfig)``) for ``model`` (:func:`.models.build_network`)."""
    from .models import build_network

    return build_network(model, backbone=cfg["backbone"], image_size=cfg["image_size"],
                         per_segment=cfg["per_segment"], num_betas=cfg["num_betas"], **cfg["backbone_kw"])


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _int(lo: int):
    return (lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= lo), f"an int >= {lo}"


def _float(lo: float, hi: float = math.inf, lo_open: bool = False):
    ok = lambda v: _num(v) and math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi  # noqa: E731
    rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]" if hi < math.inf else f"{'>' if lo_open else '>='} {lo:g}"
    return ok, f"a finite number {'in ' if hi < math.inf else ''}{rng}"


def _choice(names):
    return (lambda v: v in names), f"one of {list(names)}"


def _presets():
    from ..synth import PRESETS
    return tuple(PRESETS)


#: field -> (check, what it accepts); val_set's choices are looked up when checked (the synth presets)
_CHECKS = {
    "name": ((lambda v: isinstance(v, str) and v != ""), "a non-empty string"),
    "image_size": ((lambda v: _int(16)[0](v) and v <= 4096), "an int in [16, 4096]"),
    "n_train": _int(1), "n_val": _int(1), "data_seed": _int(0), "val_seed": _int(0), "seed": _int(0),
    "val_set": None,
    "kid_fraction": _float(0.0, 1.0),
    "backbone": _choice(("hrnet", "resnet")),
    "backbone_kw": ((lambda v: isinstance(v, dict)), "a JSON object of backbone options"),
    "per_segment": _int(1), "num_betas": _int(1), "batch_size": _int(1),
    "epochs_pre": _int(0), "epochs_stab": _int(0), "epochs_pliks": _int(0),
    "lr_pre": _float(0.0, lo_open=True), "lr_pliks": _float(0.0, lo_open=True),
    "w_beta_stab": ((lambda v: isinstance(v, (tuple, list)) and len(v) == 2 and all(_float(0.0, lo_open=True)[0](x)
                                                                                     for x in v)),
                    "two finite numbers > 0, [start, end]"),
    "w_pose_stab": _float(0.0), "w_beta": _float(0.0),
    "lr_schedule": _choice(("constant", "cosine")),
    "grad_clip": _float(0.0, lo_open=True),
    "loss_weights": ((lambda v: isinstance(v, dict) and "mesh" in v and set(v) <= set(LOSS_WEIGHTS)
                      and all(_float(0.0)[0](x) for x in v.values())),
                     f"a JSON object of finite weights >= 0 with 'mesh', terms among {sorted(LOSS_WEIGHTS)}"),
    "heatmap_sigma": _float(0.0, lo_open=True),
    "flip": _float(0.0, 1.0),
    "pose_spread": _float(0.0, 2.0),
    "max_heading": _float(0.0, math.pi),
    "init_from": ((lambda v: isinstance(v, str)), "a path (string; \"\" = from scratch)"),
}


def check_field(name: str, value) -> None:
    """Check one :class:`TrainConfig` field's value.

    Raises:
        ValueError: ``name`` is no field, or ``value`` is out of range (the message gives the range / choices).
        TypeError: ``value`` has the wrong type.
    """
    if name not in _CHECKS:
        raise ValueError(f"{name!r} is not a TrainConfig field (the fields: {sorted(_CHECKS)})")
    ok, what = _choice(_presets()) if name == "val_set" else _CHECKS[name]
    if ok(value):
        return
    numeric = "number" in what or "int" in what
    wrong_type = (numeric and not _num(value) and name != "w_beta_stab") or \
        ("int" in what and isinstance(value, float)) or ("string" in what and not isinstance(value, str)) or \
        ("JSON object" in what and not isinstance(value, dict))
    raise (TypeError if wrong_type else ValueError)(f"{name} must be {what}, got {value!r}")


def parse_overrides(items: list[str]) -> dict:
    """``["epochs_pre=2", "backbone_kw={\"width\": 8}"]`` -> TrainConfig overrides (values parsed as JSON, else str).

    Raises:
        ValueError / TypeError: an item is not ``KEY=VALUE`` with KEY a field, or its value is out of that field's
            range (:func:`check_field`).
    """
    import json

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
        check_field(key, out[key])
    return out


#: fields that :class:`TrainConfig` no longer has, at the value that behaves as their absence: a stored config that
#: holds one at this value is the config without it (``git show 70a2131`` has the code that used other values).
RETIRED = {"data_rounds": 1, "w_joint": 0.0}


def fill_defaults(saved: dict) -> dict:
    """A checkpoint's stored config with every :class:`TrainConfig` field it lacks (added after it was written) at
    that field's default, and without the :data:`RETIRED` fields, as plain Python.

    Raises ``ValueError`` when a retired field holds another value (a run this package can no longer train).
    """
    bad = {k: saved[k] for k in RETIRED if k in saved and saved[k] != RETIRED[k]}
    if bad:
        raise ValueError(f"the config uses training options pliks_ref no longer has: {bad} (retired at their "
                         f"defaults {RETIRED}); commit 70a2131 trains it")
    saved = {k: v for k, v in saved.items() if k not in RETIRED}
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

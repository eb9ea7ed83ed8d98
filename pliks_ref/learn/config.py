"""A run's config dict -> its network: what :mod:`.train` builds and :mod:`.evaluate` rebuilds from a checkpoint.

Its own module so that neither of the two imports the other for it (``evaluate`` needs only :func:`build`;
``train`` calls :func:`pliks_ref.learn.evaluate.evaluate` after each epoch). The configs themselves
(:class:`~pliks_ref.learn.recipes.TrainConfig`, :data:`~pliks_ref.learn.recipes.CONFIGS`) are in :mod:`.recipes`.
"""
from __future__ import annotations

__all__ = ["build"]


def build(cfg: dict, model):
    """The network of a config dict (``asdict(TrainConfig)``) for ``model`` (:func:`.models.build_network`)."""
    from .models import build_network

    return build_network(model, backbone=cfg["backbone"], image_size=cfg["image_size"],
                         per_segment=cfg["per_segment"], num_betas=cfg["num_betas"], **cfg["backbone_kw"])

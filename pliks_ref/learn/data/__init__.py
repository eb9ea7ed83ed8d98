"""The synthetic image training set: a numba z-buffer renderer (:mod:`.render`) and the dataset
generator / cache / torch ``Dataset`` (:mod:`.dataset`; what a set folder may hold, its lock and clean-up:
:mod:`.cache`).

.. code-block:: python

    from pliks_ref.learn.data import generate, ImageDataset
    path = generate(n=20000, size=128, seed=0, workers=2)   # cached under $PLIKS_CACHE/data/
    ds = ImageDataset(path)                                  # dict(image [3,128,128], pose, betas, ...)

Command line: ``python -m pliks_ref data --n 20000 --size 128 --seed 0 [--out DIR]``.
"""
from .dataset import (LABEL_KEYS, PRESET_NAMES, VERSION, ImageDataset, OutDirError, collate, crop_jitter,
                      dataset_name, default_root, generate, load_labels)
from .flip import FULL_IMAGE_KEYS, flip_batch
from .render import (augment_image, clothing_colors, random_background, random_light, render_mesh, shade_vertices,
                     vertex_normals)

__all__ = ["generate", "OutDirError", "load_labels", "ImageDataset", "collate", "dataset_name", "default_root", "crop_jitter", "VERSION",
           "PRESET_NAMES", "LABEL_KEYS", "render_mesh", "shade_vertices", "vertex_normals", "clothing_colors",
           "random_background", "random_light", "augment_image", "flip_batch", "FULL_IMAGE_KEYS"]

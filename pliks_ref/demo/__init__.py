"""``make demo`` (``python -m pliks_ref demo``): the body model, ARE + PLIKS on synthetic scenes, then image -> mesh.

The parts, each a module: :mod:`.synthetic` (part 1, the embedded open body model posed and shaped,
``outputs/demo_body_model.png``; part 2, ARE + PLIKS on AGORA-like scenes, ``outputs/demo_pliks.png``) and
:mod:`.network` (part 3, the shipped network checkpoint on the sample images in ``data_samples/``: image ->
ARE -> PLIKS -> mesh, ``outputs/demo_image_to_mesh.png``). :func:`run` runs them in order; with
``figures_dir`` (``make demo``: ``python -m pliks_ref demo --figures docs/figures``) it also copies the figures
there, where the README shows them.
"""
from __future__ import annotations

import shutil
from pathlib import Path

from ..body_model import BodyModel
from .synthetic import body_model_figure, pliks_figure

__all__ = ["run"]


def run(model_path: str | None = None, out_dir: str = "outputs", network: bool = True,
        figures_dir: str | Path | None = None) -> tuple[list[Path], dict]:
    """Run the demo; returns the written figure paths and the error tables (mm).

    ``network``: also run part 3, image -> mesh with the shipped checkpoint (open body model only,
    since the checkpoint was trained with it; its errors are under the ``"image_to_mesh"`` key).
    ``figures_dir``: also copy the figures (same names) into this folder, e.g. ``docs/figures``; only for the
    embedded open model, whose figures the README shows.
    """
    import matplotlib
    matplotlib.use("Agg")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = BodyModel.load(model_path, num_betas=11 if model_path is None else 10)
    paths = [body_model_figure(model, out)]
    path, table = pliks_figure(BodyModel.load(model_path), out)
    paths.append(path)
    if network and model_path is None:
        from . import network as image_to_mesh
        p3, errors = image_to_mesh.run(out_dir=out)
        if p3 is not None:
            paths.append(p3)
            table["image_to_mesh"] = errors
    if figures_dir is not None and model_path is None:
        dest = Path(figures_dir)
        dest.mkdir(parents=True, exist_ok=True)
        for p in paths:
            shutil.copyfile(p, dest / p.name)
        print(f"copied {', '.join(p.name for p in paths)} to {dest}")
    return paths, table

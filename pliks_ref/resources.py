"""The package data (embedded body model, sample images, shipped checkpoint): installed, or in a checkout.

Installed from a wheel, the files of :data:`SHIPPED` are package data under ``pliks_ref/data/`` (``setup.py``'s
``build_py`` copies them there from the repository's ``data_samples/``) and are read through
:mod:`importlib.resources`. In a checkout, and in an editable install (``pip install -e .``), they are read from
``data_samples/`` at the repository root, where they are built and committed. :func:`data_path` looks in that
order: the installed package data first, then the checkout.

.. code-block:: python

    from pliks_ref.resources import checkpoint_path, data_path
    data_path("open_body_model.npz")   # the embedded open body model
    checkpoint_path("small")           # the shipped network checkpoint (its sha256 sidecar beside it)

This module imports nothing from ``pliks_ref``: every other module may use it.
"""
from __future__ import annotations

import atexit
import contextlib
from importlib import resources as _resources
from pathlib import Path

__all__ = ["SHIPPED", "CHECKPOINTS", "data_path", "checkpoint_path", "is_shipped", "installed_dir", "checkout_dir"]

#: the files a wheel carries as package data (``setup.py`` reads this tuple, without importing the package)
SHIPPED = ("open_body_model.npz", "MODEL_CARD.md", "model_card_figures.json", "sample_images.npz", "pliks_small.pt",
           "pliks_small.pt.sha256")
#: shipped checkpoints by name -> file (:func:`checkpoint_path`); the sha256 sidecar is ``<file>.sha256``
CHECKPOINTS = {"small": "pliks_small.pt"}

_PACKAGE = __name__.rpartition(".")[0] or "pliks_ref"
_REPO = Path(__file__).resolve().parent.parent
_EXTRACTED = contextlib.ExitStack()  # files extracted from a zipped install, kept until the interpreter exits
atexit.register(_EXTRACTED.close)


def installed_dir():
    """The installed package data folder, ``pliks_ref/data/`` (an :mod:`importlib.resources` traversable).

    Returns:
        the folder's traversable; it exists only in an install built from a wheel or an sdist.
    """
    return _resources.files(_PACKAGE).joinpath("data")


def checkout_dir() -> Path | None:
    """The checkout's ``data_samples/`` folder: beside the package, in a repository root that holds ``pyproject.toml``.

    Returns:
        its path, or None when the package is not in a checkout (an install into ``site-packages``).
    """
    return _REPO / "data_samples" if (_REPO / "pyproject.toml").is_file() else None


def _check_name(name: str) -> None:
    if name not in SHIPPED:
        raise ValueError(f"{name!r} is not a shipped data file; the shipped files are {', '.join(SHIPPED)}")


def data_path(name: str, required: bool = True) -> Path:
    """The path of a shipped data file: the installed package data when present, else the checkout's ``data_samples/``.

    Args:
        name: a file of :data:`SHIPPED`, e.g. ``"open_body_model.npz"``.
        required: True raises when neither place has the file; False returns where it would be (the checkout's
            path in a checkout, else the installed one), for defaults that are checked with ``.exists()`` later.

    Returns:
        the file's path (a file of a zipped install is extracted once to a temporary file).

    Raises:
        FileNotFoundError: ``required`` and the file is in neither place; the message names both and the fix.
        ValueError: ``name`` is not in :data:`SHIPPED`.
    """
    _check_name(name)
    installed = installed_dir().joinpath(name)
    if installed.is_file():
        if isinstance(installed, Path):
            return installed
        return Path(_EXTRACTED.enter_context(_resources.as_file(installed)))
    checkout = checkout_dir()
    if checkout is not None and (checkout / name).is_file():
        return checkout / name
    if not required:
        return checkout / name if checkout is not None else Path(str(installed))
    where = checkout if checkout is not None else _REPO / "data_samples"
    raise FileNotFoundError(
        f"{name}: not found in the installed package data ({installed}) nor in a checkout's data_samples/ "
        f"({where / name}{'' if checkout is not None else ', not a checkout'}). Reinstall pliks_ref from a wheel or "
        f"sdist built from a checkout that holds data_samples/{name} (pip install .), or work in that checkout "
        f"(pip install -e .).")


def checkpoint_path(name: str = "small") -> Path:
    """The path of a shipped network checkpoint by name (:data:`CHECKPOINTS`), through :func:`data_path`.

    Args:
        name: a key of :data:`CHECKPOINTS` (``"small"``, the default).

    Returns:
        the checkpoint file; its sha256 sidecar is the same path with ``.sha256`` appended.

    Raises:
        FileNotFoundError: the checkpoint is not installed nor in the checkout (the message says where it looked).
        ValueError: an unknown name (the message lists the known ones).
    """
    if name not in CHECKPOINTS:
        raise ValueError(f"no shipped checkpoint named {name!r}; the shipped ones are {', '.join(CHECKPOINTS)}")
    return data_path(CHECKPOINTS[name])


def is_shipped(path, name: str = CHECKPOINTS["small"]) -> bool:
    """Whether ``path`` is the shipped file ``name``, installed or in the checkout (the same file, links resolved).

    Args:
        path: a file path. name: a file of :data:`SHIPPED` (default: the ``small`` checkpoint).

    Returns:
        True when ``path`` resolves to the installed copy or to the checkout's.
    """
    _check_name(name)
    here = Path(path).resolve()
    places = [Path(str(installed_dir().joinpath(name)))]
    if checkout_dir() is not None:
        places.append(checkout_dir() / name)
    return any(here == p.resolve() for p in places)

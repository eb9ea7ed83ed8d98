"""Old import paths of the modules that moved into :mod:`pliks_ref.learn` (issue 14), for code written from notebook 06.

``import pliks_ref.train`` (and ``pliks_ref.evaluate``, ``pliks_ref.pipeline``, ``pliks_ref.models`` with its
submodules) still works: a finder on ``sys.meta_path`` hands back the module from its new home, the very same
module object, with a :class:`DeprecationWarning`. No file is left at the old paths, so a ``git merge`` of work
on the old files follows the renames. ``pliks_ref.data`` is a small package of its own (``python -m pliks_ref.data``
is a documented command). New code imports from :mod:`pliks_ref.learn`.
"""
from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

#: old module -> new module (submodules of an old package follow it).
MOVED = {
    "pliks_ref.train": "pliks_ref.learn.train",
    "pliks_ref.evaluate": "pliks_ref.learn.evaluate",
    "pliks_ref.pipeline": "pliks_ref.learn.pipeline",
    "pliks_ref.models": "pliks_ref.learn.models",
}


def new_name(name: str) -> str | None:
    """The new name of an old module ``name``, or None if it did not move."""
    for old, new in MOVED.items():
        if name == old or name.startswith(old + "."):
            return new + name[len(old):]
    return None


def _warn(message: str) -> None:
    """A DeprecationWarning attributed to the line that imports (the first frame outside importlib and this file)."""
    f, level = sys._getframe(0), 1
    while f is not None and (f.f_code.co_filename == __file__ or f.f_code.co_filename.startswith("<frozen importlib")
                             or f.f_code.co_filename.endswith("importlib/__init__.py")):
        f, level = f.f_back, level + 1
    warnings.warn(message, DeprecationWarning, stacklevel=level)


class _MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds the old names of :data:`MOVED` and loads them as their new modules."""

    def find_spec(self, name, path=None, target=None):
        return importlib.util.spec_from_loader(name, self) if new_name(name) else None

    def create_module(self, spec):
        return None  # a placeholder; exec_module puts the real module in its place in sys.modules

    def exec_module(self, module):
        name = module.__name__
        _warn(f"{name} moved to {new_name(name)} (issue 14); import it from there")
        sys.modules[name] = importlib.import_module(new_name(name))


if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
    sys.meta_path.insert(0, _MovedFinder())  # before the path finder: pliks_ref.models.heads must not load twice

"""Build hook: the wheel's package data ``pliks_ref/data/``, copied at build time from the checkout's ``data_samples/``.

``pyproject.toml`` holds all the metadata; this file only adds a ``build_py`` that copies the shipped files
(:data:`pliks_ref.resources.SHIPPED`, read from ``pliks_ref/resources.py`` without importing the package, which needs
torch) into the build's ``pliks_ref/data/``. Why a build step rather than ``package-data`` in ``pyproject.toml``:
package data must lie inside the package's folder, and the files live (and are rebuilt by ``tools/``) in the
top-level ``data_samples/``, which the checkout's workflow reads; a copy made at build time keeps one copy of
18 MB in the repository and still puts the files in every wheel. An editable install (``pip install -e .``)
copies nothing: the package is read from the checkout, and :func:`pliks_ref.resources.data_path` finds the files
in ``data_samples/``. The sdist carries ``data_samples/`` (``MANIFEST.in``), so a wheel built from it has them too.
"""
from __future__ import annotations

import ast
import os
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent


def shipped() -> tuple[str, ...]:
    """The names in ``SHIPPED`` of ``pliks_ref/resources.py`` (parsed, not imported).

    Returns:
        the data file names, as ``data_samples/`` holds them.
    """
    tree = ast.parse((HERE / "pliks_ref" / "resources.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "SHIPPED" for t in node.targets):
            return tuple(ast.literal_eval(node.value))
    raise RuntimeError("pliks_ref/resources.py defines no SHIPPED tuple")


class BuildPyWithData(build_py):
    """``build_py`` that also copies the shipped files from ``data_samples/`` into ``<build_lib>/pliks_ref/data/``."""

    def _data_mapping(self) -> dict[str, str]:
        """``{build path: source path}`` of the shipped files (empty in an editable build, which copies nothing)."""
        if self.editable_mode:
            return {}
        dest = os.path.join(self.build_lib, "pliks_ref", "data")
        return {os.path.join(dest, name): os.path.join("data_samples", name) for name in shipped()}

    def run(self) -> None:
        """Build the package as setuptools does, then copy the data files (missing ones stop the build)."""
        super().run()
        for target, source in self._data_mapping().items():
            if not os.path.isfile(source):
                raise FileNotFoundError(f"{source}: a shipped data file is missing; the wheel would lack it")
            self.mkpath(os.path.dirname(target))
            self.copy_file(source, target, preserve_mode=False)

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        """The built files, the data files included (setuptools records them in the wheel)."""
        return super().get_outputs(include_bytecode) + list(self._data_mapping())

    def get_output_mapping(self) -> dict[str, str]:
        """``{build path: source path}`` of every built file, the data files included."""
        return {**super().get_output_mapping(), **self._data_mapping()}


setup(cmdclass={"build_py": BuildPyWithData})

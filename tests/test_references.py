"""Every dotted reference to the package (``pliks_ref.x.y``) in the code, docs and notebooks names something that exists.

A docstring that says "see :func:`pliks_ref.solver.thing`" or a README line that runs ``python -m pliks_ref.old`` rots
silently when a module moves; this test resolves each reference: the longest prefix that imports as a module, then
attribute lookups for the rest.
"""
from __future__ import annotations

import importlib
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: Dotted names that are not Python names: the notebook metadata key the executor records.
NOT_PYTHON = {"pliks_ref.source_sha256", "pliks_ref.params"}  # names of a metadata key and a file format
REF = re.compile(r"(?<![\w/.-])pliks_ref(?:\.[A-Za-z_]\w*)+")


def _texts():
    """``(file, text)`` of every place a reader meets a reference: the package, tests, tools, benchmarks, docs."""
    for folder in ("pliks_ref", "tests", "tools", "benchmarks"):
        for p in sorted((ROOT / folder).rglob("*.py")):
            if p != Path(__file__).resolve():  # this file's own examples are meant not to resolve
                yield p, p.read_text()
    for p in [ROOT / "README.md", ROOT / "notebooks" / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        if p.exists():
            yield p, p.read_text()
    for p in sorted((ROOT / "notebooks").rglob("*.ipynb")):
        cells = json.loads(p.read_text())["cells"]
        yield p, "\n".join("".join(c["source"]) for c in cells)  # sources only: outputs are the cells' business


def resolve(ref: str) -> bool:
    """Whether ``ref`` (``pliks_ref.a.b.c``) names a module, or a module's attribute chain."""
    parts = ref.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for name in parts[k:]:
            if not hasattr(obj, name):
                try:  # a submodule not imported by its package
                    obj = importlib.import_module(f"{obj.__name__}.{name}")
                    continue
                except (ImportError, AttributeError):
                    return False
            obj = getattr(obj, name)
        return True
    return False


def test_resolver_tells_a_real_name_from_a_stale_one():
    assert resolve("pliks_ref.pliks.solve") and resolve("pliks_ref.learn.data") and resolve("pliks_ref.mesh")
    assert not resolve("pliks_ref.pliks.no_such_function") and not resolve("pliks_ref.no_such_module.solve")


def test_every_package_reference_resolves():
    refs = {}
    for path, text in _texts():
        for m in REF.finditer(text):
            ref = m.group(0).rstrip(".")
            line = text.count("\n", 0, m.start()) + 1
            refs.setdefault(ref, []).append(f"{path.relative_to(ROOT)}:{line}")
    assert len(refs) > 50  # the scan sees the references (the package cites itself hundreds of times)
    bad = {ref: where for ref, where in sorted(refs.items()) if ref not in NOT_PYTHON and not resolve(ref)}
    assert not bad, "references to names that do not exist:\n" + "\n".join(f"{r}  ({', '.join(w[:3])})"
                                                                            for r, w in bad.items())

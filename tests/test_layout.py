"""The package's layout: no import cycles, ``fast/`` entered by its front door, the README's map true.

Static: every module of ``pliks_ref`` is parsed with ``ast`` (nothing is imported), and every import of a
``pliks_ref`` module is collected, absolute (``pliks_ref.camera``) or relative, at module level or inside a
function (a lazy import still makes a circle: it only hides it until the call).
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "pliks_ref"


def _modules() -> dict[str, Path]:
    """``{"pliks_ref.fast.solver": path, "pliks_ref.fast": .../fast/__init__.py, ...}``."""
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, int]]:
    """``[(imported pliks_ref module, line)]`` of one module: every ``import`` / ``from ... import`` in it.

    ``from X import a``: the module ``X.a`` when that is a module, else ``X`` (``a`` is a name in it).
    """
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names if a.name.split(".")[0] == "pliks_ref"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "pliks_ref":
                continue
            for a in node.names:
                sub = f"{mod}.{a.name}"
                out.append((sub if sub in MODULES else mod, node.lineno))
    return out


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def test_every_import_resolves_to_a_module_of_this_tree():
    """An import of a module that moved away must fail here, not load a stale copy from another install."""
    bad = [f"{MODULES[m].relative_to(ROOT)}:{line}: {t}" for m, edges in GRAPH.items() for t, line in edges
           if t not in MODULES]
    assert not bad, "imports of modules that do not exist:\n" + "\n".join(bad)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module, or with a self-import (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph.get(v, ()):
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    """Module-level and function-level imports both count (pliks <-> structured and train <-> evaluate were circles)."""
    graph = {m: {t for t, _ in edges if t in MODULES} for m, edges in GRAPH.items()}
    cycles = _cycles(graph)
    assert not cycles, "import cycles in pliks_ref:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_cycle_finder_finds_a_lazy_circle():
    """The check above would see the old circle pliks -> structured -> _structured_plan -> pliks."""
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_fast_entered_only_through_its_front_door():
    """Outside ``pliks_ref/fast/`` only ``pliks_ref.fast`` itself is imported, never ``pliks_ref.fast.<module>``."""
    bad = [f"{MODULES[m].relative_to(ROOT)}:{line}: {t}" for m, edges in GRAPH.items() for t, line in edges
           if t.startswith("pliks_ref.fast.") and not (m == "pliks_ref.fast" or m.startswith("pliks_ref.fast."))]
    assert not bad, "imports of fast/'s internals from outside fast/:\n" + "\n".join(bad)


def test_fast_imports_neither_solver_module():
    """``fast/`` shares with the dense solver through the base modules ``system`` and ``checks`` only (no way back
    to ``pliks``)."""
    bad = [(m, t) for m, edges in GRAPH.items() if m.startswith("pliks_ref.fast") for t, _ in edges
           if t in ("pliks_ref.pliks", "pliks_ref.pliks_naive", "pliks_ref")]
    assert not bad


def test_every_module_says_what_it_is_for():
    """Each module and package ``__init__`` opens with a docstring, its first line saying what the room is for."""
    bad = []
    for name, path in MODULES.items():
        doc = ast.get_docstring(ast.parse(path.read_text()))
        if not doc or len(doc.splitlines()[0].strip()) < 20:
            bad.append(name)
    assert not bad, f"modules without a one-line docstring: {bad}"


def test_modules_stay_short():
    long = {name: n for name, path in MODULES.items() if (n := len(path.read_text().splitlines())) > 520}
    assert not long, f"modules over ~500 lines: {long}"


def _readme_layout() -> dict[str, str]:
    """``{"fast/": its description, "pliks.py": ..., ...}`` from the README's layout block, section ``pliks_ref/``."""
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Layout\s*\n```\n(.*?)```", text, flags=re.S)
    assert block, "README.md has no ## Layout code block"
    lines = block.group(1).splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("pliks_ref/"))
    entries, current = {}, None
    for line in lines[start + 1:]:
        if line and not line.startswith(" "):  # the next top-level folder: the package's section ends
            break
        if re.match(r"^  \S", line):  # an entry: names, then (maybe) the start of the description
            tokens = line.split()
            names = []
            while tokens and re.fullmatch(r"[\w]+(\.py|/)", tokens[0]):
                names.append(tokens.pop(0))
            assert names, f"README layout line names no module or folder: {line!r}"
            current = names
            for n in names:
                entries[n] = " ".join(tokens)
        elif current:
            for n in current:
                entries[n] += " " + line.strip()
    return entries


def test_readme_layout_block_matches_the_folders():
    entries = _readme_layout()
    have = {p.name for p in PKG.glob("*.py") if p.name != "__init__.py"}
    have |= {p.name + "/" for p in PKG.iterdir() if (p / "__init__.py").is_file()}
    assert set(entries) == have, (f"README layout block vs pliks_ref/: missing {sorted(have - set(entries))}, "
                                  f"not there {sorted(set(entries) - have)}")
    for room in (n for n in entries if n.endswith("/")):  # each folder's line names what is in it
        folder = PKG / room.rstrip("/")
        inside = {p.stem for p in folder.glob("*.py") if p.stem not in ("__init__", "__main__")}
        inside |= {p.name + "/" for p in folder.iterdir() if (p / "__init__.py").is_file()}
        missing = [m for m in sorted(inside) if not re.search(r"(?<![\w/])" + re.escape(m) + r"(?![\w])",
                                                                 entries[room])]
        assert not missing, f"README layout line of {room} does not name {missing}"


@pytest.mark.parametrize("room", ["fast/", "learn/", "experiments/"])
def test_notebooks_readme_names_the_rooms(room):
    assert f"pliks_ref/{room}" in (ROOT / "notebooks" / "README.md").read_text()


#: The rooms above the base: they may import the base modules, never the other way round.
UPPER = ("pliks_ref.learn", "pliks_ref.experiments", "pliks_ref.demo", "pliks_ref.fit", "pliks_ref.__main__")


def _upper(name: str) -> bool:
    return any(name == u or name.startswith(u + ".") for u in UPPER)


def base_imports_of_upper(graph: dict) -> list[str]:
    """``module:line: target`` for every import of an upper room from a base module (lazy imports included)."""
    return [f"{m}:{line}: {t}" for m, edges in graph.items() if m.startswith("pliks_ref") and not _upper(m)
            for t, line in edges if _upper(t)]


def test_base_modules_never_import_the_rooms_above():
    """The body, camera, solvers and ``fast/`` stand alone: nothing in them imports ``learn/``, ``experiments/``,
    ``demo/`` or the CLI (a function-level import counts: it drags cv2 and the renderer into ``import synth``)."""
    bad = base_imports_of_upper(GRAPH)
    assert not bad, "base modules importing from the rooms above:\n" + "\n".join(bad)


def test_upward_import_check_sees_a_lazy_import():
    """The check above flags a function-level import from ``learn/`` in a base module, and not the reverse."""
    src = "def f():\n    from .learn.data.render import vertex_normals\n"
    edges = []
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.ImportFrom):
            edges.append(("pliks_ref." + node.module, node.lineno))
    assert base_imports_of_upper({"pliks_ref.synth": edges}) == ["pliks_ref.synth:2: pliks_ref.learn.data.render"]
    assert base_imports_of_upper({"pliks_ref.learn.data.dataset": [("pliks_ref.synth", 1)]}) == []

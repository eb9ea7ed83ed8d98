"""The committed notebooks' outputs are clean: what a reader sees is what the code meant to show.

Reads the committed ``.ipynb`` JSON (no execution). For every notebook under ``notebooks/`` (chapters,
``solutions/``, ``appendix/``) it fails on

* a bare repr as a cell's visible output: ``<Figure size ... with N Axes>``, ``Text(...)``, ``<matplotlib....>``,
  ``[<matplotlib.lines.Line2D ...>]`` in an ``execute_result`` / ``display_data`` with no rich twin beside it
  (the ``text/plain`` Jupyter stores next to a PNG is fine). Fix: end the cell with ``plt.show()`` or ``;``,
  build a figure in one cell, ``_ = ax.legend()``;
* anything on stderr, or output text with ``Warning`` / ``warn(`` / ``IProgress`` (a warning reached the reader);
* an absolute path of the machine that executed it (``/work/``, ``/root/``, ``/tmp/``, ``/home/``,
  ``site-packages``);
* a doubly escaped LaTeX command inside ``$...$`` in a markdown cell (``$\\\\lambda$`` in the JSON, i.e. two
  backslashes in the cell's source: MathJax reads ``\\\\`` as a line break, not ``\\lambda``).

Each failure names the notebook, the cell index (0-based, over all cells) and the offending text.
"""
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").rglob("*.ipynb"))
NOTEBOOKS = [p for p in NOTEBOOKS if ".ipynb_checkpoints" not in p.parts]

BARE_REPR = re.compile(
    r"^\s*(?:<Figure size [^>]*>"                       # <Figure size 460.8x345.6 with 0 Axes>
    r"|Text\(.*\)"                                      # Text(0.5, 1.0, 'title')
    r"|\[?<(?:matplotlib|mpl_toolkits)\.[^>]*>.*"       # <matplotlib.legend.Legend at 0x...>, [<matplotlib.lines...>]
    r")\s*$", re.S)
RICH = ("image/png", "image/jpeg", "image/svg+xml", "text/html", "text/markdown", "text/latex")
WARNING = re.compile(r"Warning|warn\(|IProgress")
ABS_PATH = re.compile(r"/work/|/root/|/tmp/|/home/|site-packages")
MATH = re.compile(r"\$\$.+?\$\$|\$[^$\n]+?\$", re.S)
DOUBLE_ESCAPE = re.compile(r"\\\\[A-Za-z]+")


def _text(v) -> str:
    return v if isinstance(v, str) else "".join(v)


def _short(s: str, n: int = 160) -> str:
    s = s.strip()
    return repr(s if len(s) <= n else s[:n] + "...")


def _output_texts(o: dict):
    """The text a reader sees of one output: stream text, every text/* of a rich output, an error's traceback."""
    if o.get("output_type") == "stream":
        yield o.get("name", "stdout"), _text(o.get("text", ""))
    for mime, v in o.get("data", {}).items():
        if mime.startswith("text/"):
            yield mime, _text(v)
    if o.get("output_type") == "error":
        yield "error", "\n".join(o.get("traceback", []))


def defects(path: Path, base: Path = ROOT / "notebooks") -> list[str]:
    """Every defect of one committed notebook, as ``notebook: cell i: what: text`` (named relative to ``base``)."""
    nb = json.loads(path.read_text(encoding="utf-8"))
    name = path.relative_to(base).as_posix()
    found = []
    for i, cell in enumerate(nb["cells"]):
        where = f"{name}: cell {i}"
        if cell["cell_type"] == "markdown":
            src = _text(cell["source"])
            for m in MATH.finditer(src):
                for d in DOUBLE_ESCAPE.finditer(m.group(0)):
                    found.append(f"{where}: doubly escaped LaTeX {d.group(0)!r} in {_short(m.group(0))}")
            continue
        if cell["cell_type"] != "code":
            continue
        for o in cell.get("outputs", []):
            kind = o.get("output_type")
            data = o.get("data", {})
            if kind in ("execute_result", "display_data") and not any(m in data for m in RICH):
                plain = _text(data.get("text/plain", ""))
                if BARE_REPR.match(plain):
                    found.append(f"{where}: bare repr as {kind}: {_short(plain)}")
            if kind == "stream" and o.get("name") == "stderr":
                found.append(f"{where}: stderr output: {_short(_text(o.get('text', '')))}")
            for mime, text in _output_texts(o):
                if kind == "stream" and o.get("name") == "stderr":
                    continue  # reported above
                m = WARNING.search(text)
                if m:
                    found.append(f"{where}: warning in the {mime} output: {_short(text[max(0, m.start() - 80):])}")
                m = ABS_PATH.search(text)
                if m:
                    found.append(f"{where}: absolute path in the {mime} output: "
                                 f"{_short(text[max(0, m.start() - 60):m.end() + 80])}")
    return found


def test_notebooks_are_found():
    names = {p.relative_to(ROOT / "notebooks").parts[0] for p in NOTEBOOKS}
    assert {"solutions", "appendix"} <= names and len(NOTEBOOKS) > 10, NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.relative_to(ROOT / "notebooks").as_posix())
def test_outputs_are_clean(path):
    found = defects(path)
    assert not found, f"{len(found)} output defect(s) (fix the cell, then `make notebooks`):\n" + "\n".join(found)


def test_the_checks_catch_each_kind_of_defect(tmp_path):
    """A synthetic notebook with one of each defect: all are reported, with cell indices; clean outputs pass."""
    def code(*outputs):
        return {"cell_type": "code", "execution_count": 1, "metadata": {}, "source": "x", "outputs": list(outputs)}

    def result(plain, kind="execute_result", **rich):
        return {"output_type": kind, "data": {"text/plain": plain, **rich}, "metadata": {}}

    nb = {"nbformat": 4, "nbformat_minor": 5, "metadata": {}, "cells": [
        code(result("<Figure size 460.8x345.6 with 0 Axes>", "display_data")),                       # 0
        code(result("Text(0.5, 1.0, 'vertices per segment')")),                                     # 1
        code(result("<matplotlib.legend.Legend at 0x...>")),                                         # 2
        code(result("[<matplotlib.lines.Line2D at 0x...>]")),                                        # 3
        code({"output_type": "stream", "name": "stderr", "text": "oops\n"}),                         # 4
        code({"output_type": "stream", "name": "stdout", "text": "UserWarning: careful\n"}),        # 5
        code({"output_type": "stream", "name": "stdout", "text": "saved /tmp/x/model.pt\n"}),       # 6
        {"cell_type": "markdown", "metadata": {}, "source": "prior $\\\\lambda_\\\\beta = 10^5$"},   # 7
        # clean: a figure with its plain-text twin, a Markdown display, a plain print, LaTeX done right
        code(result("<Figure size 100x100 with 1 Axes>", "display_data", **{"image/png": "iVBOR"})),  # 8
        code(result("<IPython.core.display.Markdown object>", "display_data", **{"text/markdown": "*a*"})),
        code({"output_type": "stream", "name": "stdout", "text": "MPJPE 12.3 mm\n"}),
        {"cell_type": "markdown", "metadata": {}, "source": "prior $\\lambda_\\beta$; $$a \\\\ b$$"},
    ]}
    p = tmp_path / "notebooks" / "99_fake.ipynb"
    p.parent.mkdir()
    p.write_text(json.dumps(nb))
    found = defects(p, base=p.parent)
    cells = sorted({int(re.search(r": cell (\d+):", f).group(1)) for f in found})
    assert cells == list(range(8)), found
    assert all(f.startswith("99_fake.ipynb: cell ") for f in found), found
    assert any("\\\\lambda" in f for f in found) and any("/tmp/x/model.pt" in f for f in found), found

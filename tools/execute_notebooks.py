"""Execute the notebooks in place, with their figures, for committing (``make notebooks``).

Each notebook runs top to bottom in a fresh ``python3`` kernel (nbclient), in ``notebooks/`` as its working
directory, ``PYTHONPATH`` starting with this repository (so the kernel imports this checkout's ``pliks_ref``
even when the venv's editable install points to another one), with the **inline** matplotlib backend (the Makefile exports ``MPLBACKEND=Agg``, under which a
notebook shows no figure: the kernel gets ``MPLBACKEND=module://matplotlib_inline.backend_inline``) and
figures as PNG at ``--dpi``. Then the volatile parts are stripped so that a re-run on another machine changes
only what the code printed or drew:

* notebook metadata: the kernel spec is the fixed ``python3`` one, ``language_info`` keeps only the name,
  widget state is dropped;
* cell metadata: nbclient's execution timestamps and front-end state (``collapsed``, ``scrolled``,
  ``ExecuteTime``) are dropped, tags are kept;
* outputs: ``transient`` fields and widget views are dropped, object addresses (``at 0x7f...``) are masked.

The notebook's metadata records ``pliks_ref.source_sha256``, a hash of its cell types and sources (markdown,
code, raw): :func:`check_notebook` (``--check``, and ``tests/test_notebooks_meta.py``) reports a notebook whose
sources changed after its outputs were written as stale. Finally the README figure of each notebook — the first
PNG of the cell tagged ``readme-figure``, else the notebook's first PNG — is written to
``docs/figures/nb_NN.png`` (chapters only: not for ``notebooks/solutions/`` nor ``notebooks/appendix/``).

Usage::

    python tools/execute_notebooks.py                      # every notebook: chapters, solutions, appendix
                                                           # (what `make notebooks` runs)
    python tools/execute_notebooks.py notebooks/03_*.ipynb # some
    python tools/execute_notebooks.py --timeout 900        # seconds per cell (default 600)
    python tools/execute_notebooks.py --check              # no execution: outputs present, fresh, within budget

Needs ``nbformat`` and ``nbclient`` (both pinned in ``environment.txt``) only to execute; ``--check`` and the
functions the tests import use the standard library.
"""
from __future__ import annotations

import argparse
import base64
import hashlib
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
FIGURES = ROOT / "docs" / "figures"
SOLUTIONS = "solutions"  # notebooks/solutions/*.ipynb: executed like the others, but no README figure
APPENDIX = "appendix"    # notebooks/appendix/A<N>_*.ipynb: the same, no README figure either
NO_FIGURE = (SOLUTIONS, APPENDIX)
INLINE = "module://matplotlib_inline.backend_inline"
KERNELSPEC = {"display_name": "Python 3", "language": "python", "name": "python3"}
README_TAG = "readme-figure"
MAX_NOTEBOOK_BYTES = 1_500_000   # per notebook
MAX_TOTAL_BYTES = 8_000_000      # all notebooks together
VOLATILE_CELL_META = ("execution", "ExecuteTime", "collapsed", "scrolled", "jupyter")
PLOTTING = re.compile(r"\bplt\.|\.imshow\(|draw_mesh\(|\.savefig\(|plot_\w+\(")


def default_notebooks() -> list[Path]:
    """Every committed notebook: the chapters, then ``solutions/``, then ``appendix/`` (each sorted by name)."""
    return (sorted(NOTEBOOKS.glob("*.ipynb")) + sorted((NOTEBOOKS / SOLUTIONS).glob("*.ipynb"))
            + sorted((NOTEBOOKS / APPENDIX).glob("*.ipynb")))


def source_sha256(nb: dict) -> str:
    """sha256 over every cell's type and source, in order (what the outputs were computed from)."""
    h = hashlib.sha256()
    for cell in nb["cells"]:
        src = cell["source"] if isinstance(cell["source"], str) else "".join(cell["source"])
        h.update(cell["cell_type"].encode() + b"\x1f" + src.encode("utf-8") + b"\x1e")
    return h.hexdigest()


def recorded_sha256(nb: dict) -> str | None:
    return nb.get("metadata", {}).get("pliks_ref", {}).get("source_sha256")


def is_stale(nb: dict) -> bool:
    """Whether the sources differ from those the recorded outputs were computed from (or nothing is recorded)."""
    return recorded_sha256(nb) != source_sha256(nb)


def _src(cell: dict) -> str:
    return cell["source"] if isinstance(cell["source"], str) else "".join(cell["source"])


def pngs(nb: dict) -> list[tuple[int, str]]:
    """``(cell index, base64 PNG)`` of every PNG output, in order."""
    out = []
    for i, cell in enumerate(nb["cells"]):
        for o in cell.get("outputs", []) if cell["cell_type"] == "code" else []:
            data = o.get("data", {})
            if "image/png" in data:
                png = data["image/png"]
                out.append((i, png if isinstance(png, str) else "".join(png)))
    return out


def readme_png(nb: dict) -> bytes | None:
    """The notebook's README figure: the first PNG of a cell tagged ``readme-figure``, else its first PNG."""
    all_png = pngs(nb)
    tagged = {i for i, c in enumerate(nb["cells"]) if README_TAG in c.get("metadata", {}).get("tags", [])}
    for i, png in all_png:
        if i in tagged:
            return base64.b64decode(png)
    return base64.b64decode(all_png[0][1]) if all_png else None


def check_notebook(path: Path, nb: dict | None = None) -> list[str]:
    """What is wrong with a committed notebook: missing or out-of-order outputs, stale outputs, errors, no
    figure although it plots, over the size budget, volatile metadata. Empty when it is fine."""
    if nb is None:
        raw = path.read_bytes()
        nb = json.loads(raw)
    else:  # an in-memory notebook: its size as it would be written
        raw = (json.dumps(nb, indent=1, ensure_ascii=False) + "\n").encode("utf-8")
    name = path.name
    problems = []
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    ran = [c for c in code if _src(c).strip()]
    counts = [c.get("execution_count") for c in ran]
    if any(n is None for n in counts):
        missing = sum(n is None for n in counts)
        problems.append(f"{name}: {missing} of {len(ran)} code cells have no execution_count (not executed; "
                        f"run `make notebooks`)")
    elif counts != list(range(1, len(ran) + 1)):
        problems.append(f"{name}: execution counts {counts} are not 1..{len(ran)} in order (run `make notebooks`)")
    if recorded_sha256(nb) is None:
        problems.append(f"{name}: no metadata.pliks_ref.source_sha256 (not written by tools/execute_notebooks.py)")
    elif is_stale(nb):
        problems.append(f"{name}: stale outputs: the cell sources changed after the last `make notebooks`")
    for i, c in enumerate(code):
        for o in c.get("outputs", []):
            if o.get("output_type") == "error":
                problems.append(f"{name}: cell {i} has an error output ({o.get('ename')})")
    if any(PLOTTING.search(_src(c)) for c in code) and not pngs(nb):
        problems.append(f"{name}: it plots but holds no PNG figure (executed under MPLBACKEND=Agg?)")
    if len(raw) > MAX_NOTEBOOK_BYTES:
        problems.append(f"{name}: {len(raw) / 1e6:.2f} MB > {MAX_NOTEBOOK_BYTES / 1e6:.1f} MB budget")
    if "widgets" in nb.get("metadata", {}):
        problems.append(f"{name}: widget state in the metadata")
    for i, c in enumerate(nb["cells"]):
        bad = [k for k in VOLATILE_CELL_META if k in c.get("metadata", {})]
        if bad:
            problems.append(f"{name}: cell {i} has volatile metadata {bad}")
    return problems


def check_all(paths: list[Path]) -> list[str]:
    problems = [p for path in paths for p in check_notebook(path)]
    total = sum(p.stat().st_size for p in paths)
    if total > MAX_TOTAL_BYTES:
        problems.append(f"notebooks: {total / 1e6:.2f} MB in all > {MAX_TOTAL_BYTES / 1e6:.0f} MB budget")
    for path in paths:
        if path.parent.name in NO_FIGURE:
            continue
        nb = json.loads(path.read_text(encoding="utf-8"))
        png = readme_png(nb)
        fig = FIGURES / f"nb_{path.name[:2]}.png"
        if png is not None and (not fig.exists() or fig.read_bytes() != png):
            problems.append(f"{fig.relative_to(ROOT)}: missing or not the figure of {path.name} (run `make notebooks`)")
    return problems


def clean(nb: dict) -> dict:
    """Strip what varies between runs and machines, record the source hash (in place; returns ``nb``)."""
    meta = nb.setdefault("metadata", {})
    meta["kernelspec"] = dict(KERNELSPEC)
    meta["language_info"] = {"name": meta.get("language_info", {}).get("name", "python")}
    meta.pop("widgets", None)
    meta["pliks_ref"] = {"source_sha256": source_sha256(nb)}
    addr = re.compile(r"\bat 0x[0-9a-fA-F]{4,}")
    for cell in nb["cells"]:
        for k in VOLATILE_CELL_META:
            cell.get("metadata", {}).pop(k, None)
        if cell["cell_type"] != "code":
            continue
        outputs = []
        for o in cell.get("outputs", []):
            o.pop("transient", None)
            data = o.get("data")
            if data is not None:
                data.pop("application/vnd.jupyter.widget-view+json", None)
                if not data:
                    continue
                for mime, v in list(data.items()):
                    if mime.startswith("text/"):
                        data[mime] = addr.sub("at 0x...", v if isinstance(v, str) else "".join(v))
            if o.get("output_type") == "stream":
                o["text"] = addr.sub("at 0x...", o["text"] if isinstance(o["text"], str) else "".join(o["text"]))
            outputs.append(o)
        cell["outputs"] = outputs
    return nb


def execute(path: Path, timeout: int, dpi: int) -> dict:
    """Run one notebook in a fresh kernel (inline backend, PNG at ``dpi``); returns the cleaned notebook."""
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    with tempfile.TemporaryDirectory() as tmp:
        rc = Path(tmp) / "matplotlibrc"
        rc.write_text(f"figure.dpi: {dpi}\nsavefig.dpi: figure\n")
        env = dict(os.environ, MPLBACKEND=INLINE, MATPLOTLIBRC=str(rc), PYTHONHASHSEED="0")
        # the kernels import this repository's pliks_ref, whichever checkout the venv's editable install points to
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [q for q in [os.environ.get("PYTHONPATH")] if q])
        os.environ["MPLBACKEND"] = INLINE  # for kernel managers that ignore ``env``
        client = NotebookClient(nb, timeout=timeout, kernel_name="python3", record_timing=False,
                                resources={"metadata": {"path": str(path.parent)}})
        client.execute(env=env)
    return clean(json.loads(nbformat.writes(nb)))


def write(path: Path, nb: dict) -> None:
    """Write in the repository's notebook format: indent 1, UTF-8 (not ASCII-escaped), trailing newline."""
    path.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


def write_figure(path: Path, nb: dict) -> Path | None:
    png = readme_png(nb) if path.parent.name not in NO_FIGURE else None
    if png is None:
        return None
    FIGURES.mkdir(parents=True, exist_ok=True)
    fig = FIGURES / f"nb_{path.name[:2]}.png"
    fig.write_bytes(png)
    return fig


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("notebooks", nargs="*",
                    help="notebooks to run (default: notebooks/*.ipynb, then notebooks/solutions/*.ipynb, "
                         "then notebooks/appendix/*.ipynb)")
    ap.add_argument("--check", action="store_true", help="no execution: check outputs, freshness and sizes")
    ap.add_argument("--timeout", type=int, default=600, help="seconds per cell (default 600)")
    ap.add_argument("--dpi", type=int, default=72, help="figure resolution of the inline PNGs (default 72)")
    args = ap.parse_args(argv)
    paths = [Path(p).resolve() for p in args.notebooks] or default_notebooks()
    if args.check:
        problems = check_all(paths)
        print("\n".join(problems) if problems else f"{len(paths)} notebooks: executed, fresh, within budget")
        return 1 if problems else 0
    for path in paths:
        t0 = time.perf_counter()
        print(f"executing {path.relative_to(ROOT)} ...", flush=True)
        nb = execute(path, args.timeout, args.dpi)
        write(path, nb)
        fig = write_figure(path, nb)
        size = path.stat().st_size
        print(f"  {time.perf_counter() - t0:.0f} s, {size / 1e6:.2f} MB, {len(pngs(nb))} figures"
              + (f", README figure {fig.relative_to(ROOT)}" if fig else ""), flush=True)
    problems = check_all(paths)
    for p in problems:
        print(p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())

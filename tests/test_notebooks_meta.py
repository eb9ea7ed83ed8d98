"""Repository hygiene for notebooks: indexed, numbered, structured, and committed **executed** with fresh outputs.

The notebooks are committed with their outputs and figures, written by ``make notebooks``
(``tools/execute_notebooks.py``), so that a reader sees the figures without running anything. A committed
notebook must have run top to bottom (execution counts 1..n), its recorded source hash must match its cells
(editing a cell without re-running makes it stale), a notebook that plots must hold a PNG, and the outputs
must stay within the size budget. After editing a notebook run ``make notebooks`` (or
``make notebooks NOTEBOOKS=notebooks/NN_name.ipynb``) and commit the result.
"""
import base64
import copy
import importlib.util
import json
import re
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
_spec = importlib.util.spec_from_file_location("execute_notebooks", ROOT / "tools" / "execute_notebooks.py")
execute_notebooks = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(execute_notebooks)
# a 1x1 PNG
PNG = ("iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mNk+M9QDwADhgGAWjR9awAAAABJRU5ErkJggg==")


def test_the_index_lists_exactly_the_notebooks_on_disk():
    """notebooks/README.md's chapter links and the chapter files agree both ways, numbered 01, 02, ... without gaps."""
    index = (ROOT / "notebooks" / "README.md").read_text()
    linked = set(re.findall(r"\]\((\d\d_[a-z0-9_]+\.ipynb)\)", index))
    assert linked == {nb.name for nb in NOTEBOOKS}, f"index vs disk: {sorted(linked ^ {nb.name for nb in NOTEBOOKS})}"
    assert [nb.name[:2] for nb in NOTEBOOKS] == [f"{i:02d}" for i in range(1, len(NOTEBOOKS) + 1)]


def test_every_notebook_is_indexed_and_numbered():
    index = (ROOT / "notebooks" / "README.md").read_text()
    for nb in NOTEBOOKS:
        assert re.match(r"^\d\d_[a-z0-9_]+\.ipynb$", nb.name), f"{nb.name}: name must be NN_snake_case.ipynb"
        assert f"({nb.name})" in index, f"{nb.name} is not listed in notebooks/README.md"
    numbers = [nb.name[:2] for nb in NOTEBOOKS]
    assert len(set(numbers)) == len(numbers), "two notebooks share a number"


def test_notebooks_are_structured():
    for nb in NOTEBOOKS:
        data = json.loads(nb.read_text())
        text = "\n".join("".join(c["source"]) for c in data["cells"] if c["cell_type"] == "markdown")
        for section in ("Setup", "Summary", "Exercises"):
            assert section in text, f"{nb.name}: missing a '{section}' section"
        code = "\n".join("".join(c["source"]) for c in data["cells"] if c["cell_type"] == "code")
        assert "assert" in code, f"{nb.name}: notebooks must assert their claims"


def test_notebooks_are_executed_and_fresh():
    """Every committed notebook ran in order, its outputs match its sources, it shows its figures, within budget.

    Fails after any edit of a notebook until ``make notebooks`` has been run and its result committed.
    """
    problems = execute_notebooks.check_all(NOTEBOOKS)
    assert not problems, "\n".join(problems)


SOLUTIONS = sorted((ROOT / "notebooks" / "solutions").glob("*.ipynb"))


def test_solutions_are_executed_fresh_and_belong_to_a_chapter():
    """notebooks/solutions/NN_solutions.ipynb: the exercises of notebook NN, executed, fresh, asserted, indexed."""
    index = (ROOT / "notebooks" / "README.md").read_text()
    numbers = {nb.name[:2]: nb.name for nb in NOTEBOOKS}
    for sol in SOLUTIONS:
        assert re.match(r"^\d\d_solutions\.ipynb$", sol.name), f"{sol.name}: name must be NN_solutions.ipynb"
        assert sol.name[:2] in numbers, f"{sol.name}: no notebook {sol.name[:2]}_*.ipynb"
        data = json.loads(sol.read_text())
        text = "".join("".join(c["source"]) for c in data["cells"])
        assert numbers[sol.name[:2]] in text and "assert" in text, f"{sol.name}: must link its notebook and assert"
        assert f"(solutions/{sol.name})" in index, f"{sol.name} is not listed in notebooks/README.md"
        assert f"(solutions/{sol.name})" in (ROOT / "notebooks" / numbers[sol.name[:2]]).read_text(), \
            f"{numbers[sol.name[:2]]} must link its solutions"
    with_exercises = {n for n, name in numbers.items() if "## Exercises" in (ROOT / "notebooks" / name).read_text()}
    missing = with_exercises - {sol.name[:2] for sol in SOLUTIONS}
    assert not missing, f"chapters with exercises but no executed solutions: {sorted(missing)}"
    problems = execute_notebooks.check_all(SOLUTIONS)
    assert not problems, "\n".join(problems)


APPENDIX = sorted((ROOT / "notebooks" / "appendix").glob("*.ipynb"))


def test_the_default_run_covers_chapters_solutions_and_appendix():
    """``tools/execute_notebooks.py`` without arguments (``make notebooks``, ``--check``) runs every notebook."""
    assert execute_notebooks.default_notebooks() == NOTEBOOKS + SOLUTIONS + APPENDIX


def test_appendix_notebooks_are_named_indexed_executed_and_fresh():
    """notebooks/appendix/A<N>_snake_case.ipynb: numbered without gaps, indexed, asserted, executed and fresh."""
    index = (ROOT / "notebooks" / "README.md").read_text()
    for nb in APPENDIX:
        assert re.match(r"^A\d_[a-z0-9_]+\.ipynb$", nb.name), f"{nb.name}: name must be A<digit>_snake_case.ipynb"
        assert f"(appendix/{nb.name})" in index, f"{nb.name} is not listed in notebooks/README.md"
        code = "\n".join("".join(c["source"]) for c in json.loads(nb.read_text())["cells"] if c["cell_type"] == "code")
        assert "assert" in code, f"{nb.name}: notebooks must assert their claims"
    assert [nb.name[:2] for nb in APPENDIX] == [f"A{i}" for i in range(1, len(APPENDIX) + 1)]
    linked = set(re.findall(r"\]\(appendix/(A\d_[a-z0-9_]+\.ipynb)\)", index))
    assert linked == {nb.name for nb in APPENDIX}, f"index vs disk: {sorted(linked ^ {nb.name for nb in APPENDIX})}"
    problems = execute_notebooks.check_all(APPENDIX)
    assert not problems, "\n".join(problems)


def test_code_cells_are_short():
    """A reader meets code cells of at most 25 lines (chapters, solutions and appendix)."""
    long = {}
    for nb in NOTEBOOKS + SOLUTIONS + APPENDIX:
        for k, cell in enumerate(json.loads(nb.read_text())["cells"]):
            n = len("".join(cell["source"]).strip().splitlines())
            if cell["cell_type"] == "code" and n > 25:
                long[f"{nb.name} cell {k}"] = n
    assert not long, f"code cells over 25 lines (split them): {long}"


def test_notebook_size_budget():
    sizes = {nb.name: nb.stat().st_size for nb in NOTEBOOKS}
    over = {k: v for k, v in sizes.items() if v > execute_notebooks.MAX_NOTEBOOK_BYTES}
    assert not over, f"notebooks over {execute_notebooks.MAX_NOTEBOOK_BYTES} bytes: {over}"
    assert sum(sizes.values()) <= execute_notebooks.MAX_TOTAL_BYTES


# ------------------------------------------------------------------ the checks themselves

def _executed(nb: dict) -> dict:
    """``nb`` as `make notebooks` would leave it, without running anything: counts 1..n, a PNG, the hash."""
    nb = copy.deepcopy(nb)
    k = 0
    for cell in nb["cells"]:
        if cell["cell_type"] == "code" and "".join(cell["source"]).strip():
            k += 1
            cell["execution_count"] = k
            cell["outputs"] = [{"output_type": "display_data", "metadata": {},
                                "data": {"image/png": PNG, "text/plain": "<Figure>"}}]
    return execute_notebooks.clean(nb)


def test_freshness_check_reports_an_edited_cell(tmp_path):
    src = NOTEBOOKS[0]
    path = tmp_path / src.name
    shutil.copyfile(src, path)
    nb = _executed(json.loads(path.read_text(encoding="utf-8")))
    execute_notebooks.write(path, nb)
    assert not execute_notebooks.is_stale(nb)
    assert execute_notebooks.check_notebook(path) == []
    # edit one markdown and one code cell's source, keep the outputs
    nb2 = json.loads(path.read_text(encoding="utf-8"))
    md = next(c for c in nb2["cells"] if c["cell_type"] == "markdown")
    md["source"] = md["source"][:-1] + [md["source"][-1] + " (edited)"]
    execute_notebooks.write(path, nb2)
    assert execute_notebooks.is_stale(nb2)
    assert any("stale" in p for p in execute_notebooks.check_notebook(path))
    nb3 = copy.deepcopy(nb)
    code = next(c for c in nb3["cells"] if c["cell_type"] == "code")
    code["source"] = code["source"] + ["\nx = 1"]
    assert any("stale" in p for p in execute_notebooks.check_notebook(tmp_path / "x.ipynb", nb3))


def test_check_reports_missing_and_disordered_outputs(tmp_path):
    nb = json.loads(NOTEBOOKS[0].read_text(encoding="utf-8"))
    stripped = copy.deepcopy(nb)  # a notebook committed unexecuted: no outputs, no source hash
    stripped["metadata"].pop("pliks_ref", None)
    for c in stripped["cells"]:
        if c["cell_type"] == "code":
            c["outputs"], c["execution_count"] = [], None
    problems = execute_notebooks.check_notebook(tmp_path / "a.ipynb", stripped)
    assert any("no execution_count" in p for p in problems) and any("source_sha256" in p for p in problems)
    done = _executed(nb)
    assert execute_notebooks.check_notebook(tmp_path / "b.ipynb", done) == []
    swapped = copy.deepcopy(done)
    code = [c for c in swapped["cells"] if c["cell_type"] == "code"]
    code[0]["execution_count"], code[1]["execution_count"] = code[1]["execution_count"], code[0]["execution_count"]
    assert any("not 1.." in p for p in execute_notebooks.check_notebook(tmp_path / "c.ipynb", swapped))
    no_fig = copy.deepcopy(done)
    for c in no_fig["cells"]:
        if c["cell_type"] == "code":
            c["outputs"] = []
    assert any("PNG" in p for p in execute_notebooks.check_notebook(tmp_path / "d.ipynb", no_fig))
    timed = copy.deepcopy(done)
    timed["cells"][1]["metadata"]["execution"] = {"iopub.status.busy": "2026-01-01T00:00:00Z"}
    assert any("volatile" in p for p in execute_notebooks.check_notebook(tmp_path / "e.ipynb", timed))
    big = copy.deepcopy(done)
    next(c for c in big["cells"] if c["cell_type"] == "code")["outputs"].append(
        {"output_type": "display_data", "metadata": {}, "data": {"image/png": "A" * 1_600_000}})
    assert any("budget" in p for p in execute_notebooks.check_notebook(tmp_path / "f.ipynb", big))


def test_clean_strips_volatile_metadata():
    nb = _executed(json.loads(NOTEBOOKS[0].read_text(encoding="utf-8")))
    i = next(k for k, c in enumerate(nb["cells"]) if c["cell_type"] == "code")
    nb["metadata"]["language_info"] = {"name": "python", "version": "3.11.7", "mimetype": "text/x-python"}
    nb["metadata"]["widgets"] = {"state": {}}
    nb["cells"][i]["metadata"]["execution"] = {"iopub.execute_input": "2026-01-01"}
    nb["cells"][i]["outputs"].append({"output_type": "execute_result", "execution_count": 1, "metadata": {},
                                      "data": {"text/plain": "<object at 0x7f3a2b1c9d90>"}})
    out = execute_notebooks.clean(nb)
    assert out["metadata"]["language_info"] == {"name": "python"} and "widgets" not in out["metadata"]
    assert "execution" not in out["cells"][i]["metadata"]
    assert out["cells"][i]["outputs"][-1]["data"]["text/plain"] == "<object at 0x...>"
    assert out["metadata"]["pliks_ref"]["source_sha256"] == execute_notebooks.source_sha256(out)


def test_readme_figure_is_the_tagged_cell():
    nb = _executed(json.loads(NOTEBOOKS[0].read_text(encoding="utf-8")))
    for c in nb["cells"]:
        c["metadata"].pop("tags", None)
    code = [i for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code"]
    other = base64.b64encode(b"\x89PNG other").decode()
    nb["cells"][code[-1]]["outputs"][0]["data"]["image/png"] = other
    assert execute_notebooks.readme_png(nb) == base64.b64decode(PNG)  # untagged: the first PNG
    nb["cells"][code[-1]]["metadata"]["tags"] = [execute_notebooks.README_TAG]
    assert execute_notebooks.readme_png(nb) == b"\x89PNG other"


def test_readme_shows_the_figures():
    """The README's figures section links the demo figures (``make demo``) and one per notebook (``make
    notebooks``), and the files exist."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    links = re.findall(r'src="(docs/figures/[^"]+)"|\]\((docs/figures/[^)]+)\)', readme)
    links = {a or b for a, b in links}
    want = {f"docs/figures/{n}" for n in ("demo_body_model.png", "demo_pliks.png", "demo_image_to_mesh.png")}
    want |= {f"docs/figures/nb_{nb.name[:2]}.png" for nb in NOTEBOOKS}
    assert want <= links, f"README lacks {sorted(want - links)}"
    missing = sorted(p for p in want if not (ROOT / p).exists())
    assert not missing, f"missing {missing}: run `make demo` and `make notebooks`, then commit docs/figures/"

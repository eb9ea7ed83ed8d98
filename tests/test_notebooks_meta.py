"""Repository hygiene for notebooks: every notebook is indexed, numbered, and committed without outputs."""
import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert NOTEBOOKS, "no notebooks found"


def test_every_notebook_is_indexed_and_numbered():
    index = (ROOT / "notebooks" / "README.md").read_text()
    for nb in NOTEBOOKS:
        assert re.match(r"^\d\d_[a-z0-9_]+\.ipynb$", nb.name), f"{nb.name}: name must be NN_snake_case.ipynb"
        assert f"({nb.name})" in index, f"{nb.name} is not listed in notebooks/README.md"
    numbers = [nb.name[:2] for nb in NOTEBOOKS]
    assert len(set(numbers)) == len(numbers), "two notebooks share a number"


def test_notebooks_are_stripped_and_structured():
    for nb in NOTEBOOKS:
        data = json.loads(nb.read_text())
        for cell in data["cells"]:
            if cell["cell_type"] == "code":
                assert not cell.get("outputs") and cell.get("execution_count") is None, \
                    f"{nb.name}: commit notebooks without outputs"
        text = "\n".join("".join(c["source"]) for c in data["cells"] if c["cell_type"] == "markdown")
        for section in ("Setup", "Summary", "Exercises"):
            assert section in text, f"{nb.name}: missing a '{section}' section"
        code = "\n".join("".join(c["source"]) for c in data["cells"] if c["cell_type"] == "code")
        assert "assert" in code, f"{nb.name}: notebooks must assert their claims"

"""Each chapter reads as one thread of bounded length, and says up front what it teaches and what it costs.

Reads the committed ``.ipynb`` JSON. Chapters (``notebooks/0*.ipynb``): at most :data:`MAX_WORDS` words of markdown
and :data:`MAX_CODE` non-blank code lines (side-studies go to ``notebooks/appendix/``). Chapters and appendix
notebooks: the first cell states what the reader will learn, what they need, and the reading time.
"""
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CHAPTERS = sorted((ROOT / "notebooks").glob("0*.ipynb"))
APPENDIX = sorted((ROOT / "notebooks" / "appendix").glob("*.ipynb"))
MAX_WORDS, MAX_CODE = 2500, 300


def _src(c) -> str:
    return c["source"] if isinstance(c["source"], str) else "".join(c["source"])


def counts(path: Path) -> tuple[int, int]:
    """``(markdown words, non-blank code lines)`` of a notebook."""
    cells = json.loads(path.read_text())["cells"]
    words = sum(len(re.findall(r"\S+", _src(c))) for c in cells if c["cell_type"] == "markdown")
    code = sum(1 for c in cells if c["cell_type"] == "code" for line in _src(c).splitlines() if line.strip())
    return words, code


def test_there_are_chapters():
    assert len(CHAPTERS) >= 7


@pytest.mark.parametrize("path", CHAPTERS, ids=lambda p: p.name)
def test_chapter_is_within_its_budget(path):
    words, code = counts(path)
    assert words <= MAX_WORDS, f"{path.name}: {words} words of markdown (at most {MAX_WORDS}: move side-studies to " \
                               f"an appendix notebook)"
    assert code <= MAX_CODE, f"{path.name}: {code} code lines (at most {MAX_CODE})"


@pytest.mark.parametrize("path", CHAPTERS + APPENDIX, ids=lambda p: p.name)
def test_first_cell_says_what_you_learn_need_and_how_long(path):
    first = _src(json.loads(path.read_text())["cells"][0]).lower()
    for what in ("learn", "need", "reading time"):
        assert what in first, f"{path.name}: the first cell does not say {what!r}"

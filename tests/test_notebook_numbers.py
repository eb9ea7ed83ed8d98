"""Every number a chapter's prose quotes is one that the same notebook prints.

Reads the committed ``.ipynb`` JSON (no execution). In every markdown cell of the chapters (``notebooks/0*.ipynb``)
and the appendix, a *quoted number* is a decimal (``10.5``, ``0.49``) or an integer followed by a unit or a percent
sign (``20,000 images``, ``600 steps``, ``-32 %``, ``2 px``). Each must be found among the numbers the notebook's
outputs show (stream text, every ``text/*`` of a rich output) or among the literals of its code cells (a setup value
the prose describes: ``15`` in ``R = perturb(R, 15)``), equal to one of them at the prose's precision (``10.5 %``
matches a printed ``10.47``). Not checked:

* code spans and LaTeX (``iters=3``, :math:`10^{-4}`): code and symbols, not claims;
* references, the number right after ``Eq.``, ``Eqs.``, ``Table``, ``Fig.``, ``Figure``, ``Sec.``, ``§``, ``step``,
  ``notebook``, ``chapter``, ``Exercise``, ``appendix``, ``Algorithm`` (section, equation and figure numbers);
* the paper's own numbers, in a sentence that says they are the paper's (``the paper``, ``paper's``, ``the
  authors``, ``Table N`` of the paper, ``published``).

Each failure names the notebook, the cell and the number with its context.
"""
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("0*.ipynb")) + sorted((ROOT / "notebooks" / "appendix").glob("*.ipynb"))

UNITS = (r"mm|cm|m|km|px|pixels?|%|ms|µs|s|sec|seconds?|min|minutes?|h|hours?|steps?|epochs?|images?|samples?|"
         r"crops?|scenes?|bodies|fits/s|GB|MB|kB|GiB|MiB|°|degrees?|deg|×|x|GFLOP/s|MFLOP|words")
NUM = r"[−\-+]?\d{1,3}(?:[,\u2009\u202f ]\d{3})+(?![\d.])(?:\.\d+)?|[−\-+]?\d+(?:\.\d+)?(?:e[−\-+]?\d+)?"
QUOTED = re.compile(rf"(?<![\w.])(?P<num>{NUM})(?P<unit>\s?(?:{UNITS})(?![\w]))?")
CODE = re.compile(r"```.*?```|`[^`\n]*`", re.S)
MATH = re.compile(r"\$\$.+?\$\$|\$[^$\n]+?\$", re.S)
LINK = re.compile(r"\]\([^)]*\)")  # link targets: file names, anchors
REF = re.compile(r"(?:Eqs?\.|Equations?|Tables?|Fig(?:ure)?s?\.?|Sec(?:tion)?s?\.?|§|[Ss]teps?|[Nn]otebooks?|"
                 r"[Cc]hapters?|Exercises?|Ex\.|[Aa]ppendix|Algorithm|Part|Ref\.|and|to|–|-|,)\s*$")
PAPER = re.compile(r"\bpaper\b|\bpaper's\b|\bthe authors\b|\bpublished\b|\bPLIKS \(Table|\(Table \d", re.I)
SENTENCE = re.compile(r"(?<=[.!?:;])\s+(?=[A-Z*(\[|])|\n\s*\n|\n\s*[-*|] ")


def _text(v) -> str:
    return v if isinstance(v, str) else "".join(v)


def _value(s: str) -> float:
    return float(re.sub(r"[,\u2009\u202f ]", "", s).replace("−", "-"))


def _decimals(s: str) -> int:
    m = re.search(r"\.(\d+)", s.split("e")[0])
    return len(m.group(1)) if m else 0


def printed_numbers(nb: dict) -> list[float]:
    """Every number the notebook's outputs show (absolute values: a sign is prose's business)."""
    out = []
    for c in nb["cells"]:
        for o in c.get("outputs", []):
            texts = [_text(o.get("text", ""))] if o.get("output_type") == "stream" else []
            texts += [_text(v) for k, v in o.get("data", {}).items() if k.startswith("text/")]
            for t in texts:
                out += [abs(_value(m.group(0))) for m in re.finditer(NUM, t.replace("−", "-"))
                        if re.search(r"\d", m.group(0))]
    return out


def code_literals(nb: dict) -> list[float]:
    """Every numeric literal in the notebook's code cells (comments included: a value the code states)."""
    return [abs(_value(m.group(0))) for c in nb["cells"] if c["cell_type"] == "code"
            for m in re.finditer(r"(?<![\w.])\d+(?:_\d{3})*(?:\.\d+)?(?:e[-+]?\d+)?", _text(c["source"]).replace("_", ""))]


def quoted_numbers(md: str):
    """``(number, context)`` for every quoted number of a markdown cell's source (module docstring)."""
    md = LINK.sub("]", MATH.sub(" ", CODE.sub(" ", md)))
    for sent in SENTENCE.split(md):
        if PAPER.search(sent) or re.search(r"[Rr]eading time", sent):
            continue  # the paper's numbers; the reading time (a chapter computes and asserts it)
        for m in QUOTED.finditer(sent):
            num, unit = m.group("num"), m.group("unit")
            if not ("." in num or unit):
                continue
            if REF.search(sent[:m.start()][-14:]):
                continue
            if re.match(r"\d+\.\d+\.\d+", sent[m.start():]) or re.match(r"[A-Z]\d", sent[max(0, m.start() - 1):]):
                continue  # version strings, A1-style names
            yield num, sent[max(0, m.start() - 50):m.end() + 30].replace("\n", " ")


def matches(num: str, printed: list[float]) -> bool:
    v, d = abs(_value(num)), _decimals(num)
    tol = 0.5 * 10 ** -d + 1e-12
    return any(abs(p - v) <= tol for p in printed)


def stale(path: Path) -> list[str]:
    nb = json.loads(path.read_text())
    printed = printed_numbers(nb) + code_literals(nb)
    bad = []
    for i, c in enumerate(nb["cells"]):
        if c["cell_type"] != "markdown":
            continue
        for num, ctx in quoted_numbers(_text(c["source"])):
            if not matches(num, printed):
                bad.append(f"{path.relative_to(ROOT)} cell {i}: {num!r} is printed nowhere: …{ctx}…")
    return bad


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_prose_numbers_are_printed(path):
    bad = stale(path)
    assert not bad, "numbers in the prose that no output of the notebook shows:\n" + "\n".join(bad)


def test_the_check_catches_a_stale_number():
    nb = {"cells": [{"cell_type": "markdown", "source": "The run used 20,000 images and gains 10.5 %; Eq. 6 holds."},
                    {"cell_type": "code", "source": "", "outputs": [
                        {"output_type": "stream", "name": "stdout", "text": "margin 10.47 %\n"}]}]}
    printed = printed_numbers(nb)
    found = [n for n, _ in quoted_numbers(nb["cells"][0]["source"])]
    assert found == ["20,000", "10.5"]
    assert [matches(n, printed) for n in found] == [False, True]
    assert list(quoted_numbers("As the paper reports, 76.9 mm on MPI-INF-3DHP.")) == []
    assert list(quoted_numbers("Run `iters=3.5` and $10.5$; see Eq. 6 and Table 2.")) == []
    assert list(quoted_numbers("Sec. 4.1 and Sec. 3.2 hold.")) == []

"""Citations of the paper (``Eq. N``, ``Fig. N``, ``Table N``, ``appendix Eq. N``, ``Sec. N.M``) match its numbering.

The numbering lives in ``docs/paper_refs.json``, derived from the paper's LaTeX text by ``tools/paper_refs.py``
(``--check`` compares the two, ``--lint`` runs what this file runs). Every notebook, every ``.py`` under
``pliks_ref``, ``tools``, ``benchmarks`` and ``tests``, and the Markdown docs are scanned: a cited number must exist,
and where the words around a citation name a known object (the segment figure, the ablation table, Table 2, the
DLT system, the mesh regressor, the back-projection, ...) the citation must carry that object's number.
"""
import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("paper_refs", ROOT / "tools" / "paper_refs.py")
paper_refs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(paper_refs)
REFS = paper_refs.load_map()

FILES = paper_refs.scanned_files()


def _ids(f):
    return str(f.relative_to(ROOT))


def test_map_is_complete():
    """Consecutive numbers from 1, a description for every object, the LaTeX of every equation."""
    for part in ("main", "appendix"):
        for kind in ("equations", "figures", "tables"):
            nums = list(REFS[part][kind])
            assert nums == [str(i) for i in range(1, len(nums) + 1)], (part, kind, nums)
            for n, e in REFS[part][kind].items():
                assert e["description"] and not e["description"].startswith("TODO"), (part, kind, n)
                assert e["line"] > 0
                if kind == "equations":
                    assert e["latex"], (part, n)
    main = REFS["main"]
    assert len(main["equations"]) == 7 and len(main["figures"]) == 4 and len(main["tables"]) == 7
    assert main["figures"]["3"]["label"] == "fig-2" and "segments" in main["figures"]["3"]["caption"]
    assert main["tables"]["7"]["label"] == "tab:abalation" and main["tables"]["2"]["label"] == "tab:pea"
    assert main["equations"]["1"]["label"] == "eq:feat" and main["equations"]["7"]["label"] == "eq_argmin"
    assert REFS["appendix"]["equations"]["1"]["label"] == "eq_obj"


def test_map_matches_the_paper_text():
    paper = paper_refs.find_paper()
    if paper is None:
        pytest.skip("paper text not available (set PLIKS_PAPER_TEXT)")
    derived = paper_refs.derive(paper.read_text(encoding="utf-8"))
    assert paper_refs.compare(derived, REFS) == []


def test_derive_follows_latex_numbering():
    tex = r"""
\begin{document}
\maketitle
\section{One}
\begin{equation*} a \end{equation*}
\begin{equation}\label{e1} b \end{equation}
\begin{align} c &= 1 \\ d &= 2 \nonumber \\ e &= 3 \label{e3} \end{align}
\begin{equation}\begin{aligned} f &= 1\\ g &= 2 \end{aligned}\label{e4}\end{equation}
% \begin{equation} commented out \end{equation}
\subsection{One.one}
\begin{figure*}\begin{subfigure}{1}\caption*{sub}\end{subfigure}\caption{\label{f1}Wide}\end{figure*}
\begin{figure}\caption{Narrow}\label{f2}\end{figure}
\begin{figure}\includegraphics{x}\end{figure}
\begin{table}\caption{T}\end{table}
\section*{Appendix}
\maketitle
\section{Intro}
\begin{equation}\label{a1} h \end{equation}
\begin{figure}\caption{A}\end{figure}
\end{document}
"""
    d = paper_refs.derive(tex)
    eqs = d["main"]["equations"]
    assert list(eqs) == ["1", "2", "3", "4"]
    assert [e["label"] for e in eqs.values()] == ["e1", None, "e3", "e4"]
    assert [e["label"] for e in d["main"]["figures"].values()] == ["f1", "f2"]
    assert list(d["main"]["tables"]) == ["1"] and list(d["main"]["sections"]) == ["1", "1.1"]
    assert len(d["unnumbered"]) == 2  # equation* and the \nonumber row
    assert d["split"]["restart"]
    assert d["appendix"]["equations"]["1"]["label"] == "a1" and d["appendix"]["equations"]["1"]["continuous"] == 5
    assert d["appendix"]["figures"]["1"]["continuous"] == 3 and list(d["appendix"]["sections"]) == ["1"]
    cont = paper_refs.derive(tex, continuous=True)
    assert list(cont["appendix"]["equations"]) == ["5"] and list(cont["appendix"]["sections"]) == ["2"]


@pytest.mark.parametrize("text, part, kind, numbers", [
    ("the DLT system (Eqs. 6–7)", "main", "equations", ["6", "7"]),
    ("see Eqs. (5)-(7) here", "main", "equations", ["5", "6", "7"]),
    ("lift (Eq. 2) with the root at 7 m", "main", "equations", ["2"]),
    ("Eq. 2 with the root at 7 m", "main", "equations", ["2"]),
    ("the loss (appendix Eq. 1)", "appendix", "equations", ["1"]),
    ("the trade-off of the appendix's Fig. 2", "appendix", "figures", ["2"]),
    ("the 24 segments (Figure 3)", "main", "figures", ["3"]),
    ("the Table 2 protocol, n = 64", "main", "tables", ["2"]),
    ("(paper Sec. 3.2)", "main", "sections", ["3.2"]),
])
def test_citation_parser(text, part, kind, numbers):
    (c,) = paper_refs.find_citations(text)
    assert (c["part"], c["kind"], c["numbers"]) == (part, kind, numbers)


def test_notebook_sections_are_not_paper_citations():
    assert paper_refs.find_citations("as in Section 5, §4 and Sec. 4 of this notebook") == []


@pytest.mark.parametrize("text", [
    "the 24-segment split (paper Fig. 2)",          # the segment figure is Fig. 3
    "encoder + mesh regressor (paper Sec. 3.2, Fig. 3)",  # the overview is Fig. 2
    "the ablation (paper Table 6 pattern)",          # the ablation is Table 7
    'the paper\'s Table 4 "running PLIKS twice"',    # that is Table 2
    "the Eq. 2 mesh regressor + GCN",                # the mesh regressor is Eq. 1
    "the DLT rows (Eq. 9) are linear",               # no Eq. 9: the DLT system is Eqs. 6-7
    "Each vertex gives two DLT rows (Eq. 5)",
    "lift the pixels (Eq. 3)",                       # the back-projection is Eq. 2
    "weighted Kabsch (Eq. 4)",                       # ARE's covariance is Eq. 3
    "the loss weights, sum_k over the losses (Eq. 1)",  # the loss is appendix Eq. 1
    "the shape regulariser under noise (Table 1)",   # appendix Table 1
    "appendix Table 2",                              # the appendix has one table
])
def test_known_wrong_citations_are_flagged(text):
    assert paper_refs.lint_text(text, REFS), text


@pytest.mark.parametrize("text", [
    "the 24 segments (paper Fig. 3)", "the framework (paper Sec. 3.2, Fig. 2)", "the ablation (paper Table 7 pattern)",
    'the paper\'s Table 2 "running PLIKS twice"', "the Eq. 1 mesh regressor + GCN", "the DLT rows (Eq. 7) are linear",
    "PLIKS (paper Sec. 3.2, Eqs. 6–7)", "lift the pixels (Eq. 2)", "weighted Kabsch (Eq. 3)",
    "the losses (appendix Eq. 1)", "the shape regulariser under noise (appendix Table 1)",
])
def test_right_citations_pass(text):
    assert paper_refs.lint_text(text, REFS) == [], text


def test_every_notebook_and_module_is_scanned():
    names = {_ids(f) for f in FILES}
    assert {f"notebooks/{p.name}" for p in (ROOT / "notebooks").glob("*.ipynb")} <= names
    assert "pliks_ref/are.py" in names and "docs/results/experiments.md" in names and "notebooks/README.md" in names
    assert "tests/test_paper_refs.py" not in names


@pytest.mark.parametrize("path", FILES, ids=_ids)
def test_citations_match_the_paper(path):
    problems = paper_refs.lint_file(path, REFS)
    assert not problems, "\n".join(problems)


def test_map_file_formatting():
    """The map is written by ``tools/paper_refs.py --write`` (indent 1, UTF-8, trailing newline)."""
    raw = (ROOT / "docs" / "paper_refs.json").read_text(encoding="utf-8")
    assert json.dumps(json.loads(raw), indent=1, ensure_ascii=False) + "\n" == raw

"""Derive the PLIKS paper's equation, figure, table and section numbers from its LaTeX text.

The numbers the repository cites (``Eq. N``, ``Fig. N``, ``Table N``, ``appendix Eq. N``, ...) are the
numbers LaTeX gives the objects of the paper. This script recomputes them from the paper's full text, so
that ``docs/paper_refs.json`` (the map the docstrings, notebooks and ``tests/test_paper_refs.py`` rely on)
is reproducible:

* **equations**: every ``equation``/``multline`` environment without ``\\nonumber``/``\\notag``/``\\tag``,
  and every row of ``align``/``gather``/``eqnarray``/``flalign``/``alignat`` without them (rows split at
  top-level ``\\\\``; an ``aligned``/``split`` block inside an ``equation`` is one number); starred
  environments are unnumbered;
* **figures / tables**: every ``figure``/``figure*`` (``table``/``table*``) with a ``\\caption``, in the
  order of the source (LaTeX numbers a float when its ``\\caption`` runs, so a ``figure*`` placed on the
  next page keeps its source position in the numbering);
* **sections**: ``\\section`` / ``\\subsection`` (unstarred).

The text has two parts: the main paper, then, after the bibliography, ``\\clearpage``,
``\\section*{Appendix}``, a second ``\\maketitle`` and a new ``\\section{Introduction}``. That is the
supplementary material, compiled as its own document: it repeats the title block, restarts its sections at
"Introduction", redefines the main paper's label ``eq_argmin`` (a single document would report a multiply
defined label), and refers to the main paper by hard-coded numbers and words ("(from Sec 4.1)", "As mentioned
in the main paper") instead of ``\\ref``. So its counters restart at 1 and the repository cites its objects as
"appendix Eq. 1", "appendix Fig. 2", "appendix Table 1". The script detects the split (``\\appendix`` or a
starred "Appendix"/"Supplementary" section) and restarts the counters when a ``\\maketitle`` follows it
(``--continuous`` numbers straight through instead, for comparison; each appendix entry also records its
``continuous`` number).

Usage::

    python tools/paper_refs.py                      # print the numbering (paper text found automatically)
    python tools/paper_refs.py --paper PATH         # a given copy of the text
    python tools/paper_refs.py --json               # the derived map as JSON
    python tools/paper_refs.py --check              # exit 1 if docs/paper_refs.json disagrees with the text
    python tools/paper_refs.py --write              # rewrite docs/paper_refs.json (keeps its descriptions)
    python tools/paper_refs.py --lint [FILE ...]    # check the repository's citations against the map

The paper text is looked up as ``$PLIKS_PAPER_TEXT``, then ``../shared/seeds/000_55c0c72ec6613a7d.txt`` and
``shared/seeds/...`` relative to the repository. Standard library only.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MAP_PATH = ROOT / "docs" / "paper_refs.json"
PAPER_NAME = "000_55c0c72ec6613a7d.txt"

EQ_SINGLE = {"equation", "multline"}
EQ_MULTI = {"align", "gather", "eqnarray", "flalign", "alignat"}
FLOATS = {"figure": "figures", "table": "tables"}
NESTED_ROWS = ("aligned", "split", "array", "matrix", "pmatrix", "bmatrix", "vmatrix", "cases", "gathered",
               "alignedat", "tabular", "subarray", "smallmatrix")
KIND_NAMES = {"equations": "Eq.", "figures": "Fig.", "tables": "Table", "sections": "Sec."}


def find_paper(explicit: str | None = None) -> Path | None:
    """The paper text: ``explicit``, ``$PLIKS_PAPER_TEXT`` or the shared seeds folder next to the repository."""
    cands = [explicit, os.environ.get("PLIKS_PAPER_TEXT"),
             ROOT.parent / "shared" / "seeds" / PAPER_NAME, ROOT / "shared" / "seeds" / PAPER_NAME,
             ROOT.parent / "main" / ".." / "shared" / "seeds" / PAPER_NAME]
    for c in cands:
        if c and Path(c).is_file():
            return Path(c)
    return None


def strip_comments(text: str) -> str:
    """Remove ``%`` comments (not ``\\%``), keeping the line structure (line numbers stay valid)."""
    return "\n".join(re.sub(r"(?<!\\)%.*$", "", line) for line in text.split("\n"))


def _brace_arg(text: str, start: int) -> tuple[str, int]:
    """The ``{...}`` group starting at ``text[start] == '{'`` and the index after it."""
    depth, i = 0, start
    while i < len(text):
        if text[i] == "{":
            depth += 1
        elif text[i] == "}":
            depth -= 1
            if depth == 0:
                return text[start + 1:i], i + 1
        i += 1
    return text[start + 1:], len(text)


def _env_end(text: str, name: str, start: int) -> int:
    """Index of the ``\\end{name}`` closing the environment whose body starts at ``start`` (nesting aware)."""
    pat = re.compile(r"\\(begin|end)\{" + re.escape(name) + r"\}")
    depth = 1
    for m in pat.finditer(text, start):
        depth += 1 if m.group(1) == "begin" else -1
        if depth == 0:
            return m.start()
    return len(text)


def _top_level_rows(body: str) -> list[str]:
    """Rows of an align-like body split at ``\\\\`` outside nested row environments."""
    rows, depth, last, i = [], 0, 0, 0
    tok = re.compile(r"\\(begin|end)\{(" + "|".join(NESTED_ROWS) + r")\*?\}|\\\\")
    for m in tok.finditer(body):
        if m.group(1) == "begin":
            depth += 1
        elif m.group(1) == "end":
            depth -= 1
        elif depth == 0:
            rows.append(body[last:m.start()])
            last = m.end()
    rows.append(body[last:])
    if rows and not rows[-1].strip():  # a trailing \\ opens no row
        rows.pop()
    return rows


def _unnumbered(row: str) -> bool:
    return bool(re.search(r"\\(nonumber|notag|tag\*?)\b", row))


def _squash(s: str, n: int) -> str:
    s = re.sub(r"\\label\{[^}]*\}", "", s)
    s = re.sub(r"\s+", " ", s).strip()
    return s if len(s) <= n else s[:n].rstrip() + " ..."


CAPTION = re.compile(r"\\caption\s*(\[[^\]]*\])?\s*\{")  # \caption*{...} is not numbered


def _float_body(body: str) -> str:
    """A float's body without its ``subfigure``/``subtable`` blocks (their captions have their own counter)."""
    return re.sub(r"\\begin\{(sub(?:figure|table))\}.*?\\end\{\1\}", "", body, flags=re.S)


def _caption(body: str) -> str:
    m = CAPTION.search(_float_body(body))
    if m is None:
        return ""
    body, j = _float_body(body), m.end() - 1
    cap, _ = _brace_arg(body, j)
    cap = re.sub(r"\\label\{[^}]*\}", "", cap)
    cap = re.sub(r"\\textbf\{([^}]*)\}", r"\1", cap)
    cap = re.sub(r"~?\\cite\{[^}]*\}", "", cap)
    return _squash(cap, 110)


def derive(text: str, continuous: bool = False) -> dict:
    """The numbering of ``text``: ``{"main": {...}, "appendix": {...}, "unnumbered": [...], "split": {...}}``.

    Each part maps ``equations``/``figures``/``tables``/``sections`` to ``{number: entry}``; an entry has the
    ``label`` (or None), the source ``line``, and ``latex`` (equations: the row's text) or ``caption`` /
    ``title``. Appendix entries also carry ``continuous``, their number if the counters did not restart.
    """
    text = strip_comments(text)
    line_of = _line_index(text)
    token = re.compile(r"\\begin\{(equation|multline|align|gather|eqnarray|flalign|alignat|figure|table)(\*?)\}"
                       r"|\\(section|subsection)(\*?)\{|\\appendix\b|\\maketitle\b|\\end\{document\}")
    parts = {p: {k: {} for k in ("equations", "figures", "tables", "sections")} for p in ("main", "appendix")}
    unnumbered = []
    part = "main"
    count = {"equations": 0, "figures": 0, "tables": 0}
    cont = dict(count)
    sec = [0, 0]
    split = {"line": None, "restart": False, "reason": ""}
    pending_split = False
    pos = 0
    while True:
        m = token.search(text, pos)
        if m is None:
            break
        pos = m.end()
        s = m.group(0)
        if s.startswith(r"\end{document}"):
            break
        if s.startswith(r"\maketitle"):
            if pending_split and not continuous:
                count = {k: 0 for k in count}
                sec = [0, 0]
                split["restart"] = True
                split["reason"] = ("a second \\maketitle follows the split: the supplementary is its own document, "
                                   "its counters restart")
            pending_split = False
            continue
        if s.startswith(r"\appendix") or (m.group(3) == "section" and m.group(4) == "*"):
            title = "" if s.startswith(r"\appendix") else _brace_arg(text, m.end() - 1)[0]
            if s.startswith(r"\appendix") or re.match(r"\s*(appendix|supplementary)", title, re.I):
                if part == "main":
                    part, pending_split = "appendix", True
                    split["line"] = line_of(m.start())
            continue
        if m.group(3):  # \section / \subsection
            if m.group(4) == "*":
                continue
            pending_split = False
            title, after = _brace_arg(text, m.end() - 1)
            lab = re.match(r"\s*\\label\{([^}]*)\}", text[after:after + 200])
            if m.group(3) == "section":
                sec = [sec[0] + 1, 0]
                num = str(sec[0])
            else:
                sec[1] += 1
                num = f"{sec[0]}.{sec[1]}"
            parts[part]["sections"][num] = {"label": lab.group(1) if lab else None, "line": line_of(m.start()),
                                            "title": _squash(title, 80)}
            continue
        name, star = m.group(1), m.group(2)
        body_start = m.end()
        end = _env_end(text, name + star, body_start)
        body = text[body_start:end]
        pos = end
        labels = re.findall(r"\\label\{([^}]*)\}", body)
        # a \label right after \end{...} belongs to the environment too
        tail = re.match(r"\s*\\end\{" + re.escape(name + star) + r"\}\s*\\label\{([^}]*)\}", text[end:end + 200])
        if tail:
            labels.append(tail.group(1))
        if name in FLOATS:
            kind = FLOATS[name]
            if CAPTION.search(_float_body(body)) is None:
                continue
            count[kind] += 1
            cont[kind] += 1
            entry = {"label": labels[0] if labels else None, "line": line_of(m.start()), "env": name + star,
                     "caption": _caption(body)}
            if part == "appendix":
                entry["continuous"] = cont[kind]
            parts[part][kind][str(count[kind])] = entry
            continue
        rows = [body] if name in EQ_SINGLE else _top_level_rows(body)
        for r_i, row in enumerate(rows):
            if star or _unnumbered(row):
                unnumbered.append({"part": part, "line": line_of(m.start()), "env": name + star,
                                   "after": count["equations"], "latex": _squash(row, 90)})
                continue
            count["equations"] += 1
            cont["equations"] += 1
            lab = re.findall(r"\\label\{([^}]*)\}", row) or (labels if len(rows) == 1 else [])
            entry = {"label": lab[0] if lab else None, "line": line_of(m.start()), "env": name + star,
                     "latex": _squash(row, 90)}
            if part == "appendix":
                entry["continuous"] = cont["equations"]
            parts[part]["equations"][str(count["equations"])] = entry
    return {**parts, "unnumbered": unnumbered, "split": split}


def _line_index(text: str):
    starts = [0] + [i + 1 for i, c in enumerate(text) if c == "\n"]

    def line_of(pos: int) -> int:
        lo, hi = 0, len(starts) - 1
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if starts[mid] <= pos:
                lo = mid
            else:
                hi = mid - 1
        return lo + 1

    return line_of


def merge(derived: dict, old: dict | None, paper: Path, text: str) -> dict:
    """The map file's content: the derived numbering plus the curated ``description`` of each object.

    Descriptions are carried over from ``old`` by (part, kind, label) when the object has a label, else by
    (part, kind, number).
    """
    old = old or {}
    out = {k: v for k, v in old.items() if k not in ("main", "appendix", "unnumbered", "source")}
    out["source"] = {"file": f"shared/seeds/{paper.name}", "sha256": hashlib.sha256(text.encode()).hexdigest(),
                     "split_line": derived["split"]["line"], "appendix_restarts": derived["split"]["restart"]}
    for part in ("main", "appendix"):
        out[part] = {}
        for kind, entries in derived[part].items():
            prev = old.get(part, {}).get(kind, {})
            by_label = {e.get("label"): e for e in prev.values() if e.get("label")}
            out[part][kind] = {}
            for num, e in entries.items():
                p = by_label.get(e["label"]) if e["label"] else prev.get(num)
                desc = (p or {}).get("description", "TODO: describe")
                out[part][kind][num] = {"description": desc, **e}
    prev_u = old.get("unnumbered", [])
    out["unnumbered"] = []
    for i, u in enumerate(derived["unnumbered"]):
        desc = prev_u[i].get("description", "TODO: describe") if i < len(prev_u) else "TODO: describe"
        out["unnumbered"].append({"description": desc, **u})
    return out


def compare(derived: dict, mapped: dict) -> list[str]:
    """Differences between the derived numbering and the map (numbers, labels, lines, LaTeX, captions)."""
    diffs = []
    for part in ("main", "appendix"):
        for kind, entries in derived[part].items():
            have = mapped.get(part, {}).get(kind, {})
            if set(entries) != set(have):
                diffs.append(f"{part} {kind}: derived numbers {sorted(entries)} != map {sorted(have)}")
            for num, e in entries.items():
                h = have.get(num)
                if h is None:
                    continue
                for key in ("label", "line", "latex", "caption", "title", "continuous"):
                    if e.get(key) != h.get(key):
                        diffs.append(f"{part} {KIND_NAMES[kind]} {num}: {key} derived {e.get(key)!r} != map "
                                     f"{h.get(key)!r}")
                if not h.get("description") or h["description"].startswith("TODO"):
                    diffs.append(f"{part} {KIND_NAMES[kind]} {num}: no description in the map")
    du, mu = derived["unnumbered"], mapped.get("unnumbered", [])
    if [(u["line"], u["latex"]) for u in du] != [(u.get("line"), u.get("latex")) for u in mu]:
        diffs.append("unnumbered displays differ")
    return diffs


def format_map(m: dict) -> str:
    """A plain-text listing of a derived map or of the map file."""
    lines = []
    for part in ("main", "appendix"):
        pre = "" if part == "main" else "appendix "
        lines.append(f"== {part} ==")
        for kind in ("sections", "equations", "figures", "tables"):
            for num, e in m[part][kind].items():
                what = e.get("description") or e.get("latex") or e.get("caption") or e.get("title") or ""
                extra = f" [continuous {e['continuous']}]" if "continuous" in e else ""
                lab = f" {{{e['label']}}}" if e.get("label") else ""
                lines.append(f"  {pre}{KIND_NAMES[kind]} {num:<4}{lab} line {e['line']}{extra}: {what}")
                if kind == "equations" and e.get("description"):
                    lines.append(f"        {e['latex']}")
    lines.append("== unnumbered displays ==")
    for u in m["unnumbered"]:
        where = f"after {u['part']} Eq. {u['after']}" if u["after"] else f"before {u['part']} Eq. 1"
        lines.append(f"  line {u['line']} ({u['env']}, {where}): {u.get('description') or u['latex']}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------------------------
# Citations in the repository: find them, resolve them against the map, flag the ones that cannot be right.

#: ``Eq. 6``, ``Eqs. 6–7``, ``Eq. (6)``, ``Fig. 3``, ``Figure 3``, ``Table 7``, ``Tab. 7``, ``Sec. 3.2``, optionally
#: preceded by ``appendix`` / ``the appendix's`` / ``supplementary`` (then the appendix numbering applies).
#: ``Section N`` and ``§N`` are the notebooks' own sections and are not read as paper citations.
CITE_RE = re.compile(
    r"(?P<app>\b(?:[Aa]ppendix|[Ss]upplementary(?: material)?|[Ss]upp\.)(?:'s)?\s*\(?\s*)?"
    r"(?<![A-Za-z])(?P<kind>Eqs?\.|Equations?|Figs?\.|Figures?|Tables?|Tabs?\.|Secs?\.?)[~\s]*"
    r"(?P<nums>(?:\(\d+(?:\.\d+)?\)|\d+(?:\.\d+)?)"
    r"(?:\s*(?:,|and|&|–|—|-|to)\s*(?:\(\d+(?:\.\d+)?\)|\d+(?:\.\d+)?)(?![\d.]*\s*(?:mm|m|px|°)\b))*)"
    r"(?![\w.]*\d)")
KIND_OF = {"eq": "equations", "equation": "equations", "fig": "figures", "figure": "figures", "table": "tables",
           "tab": "tables", "sec": "sections"}
#: Objects whose citations are checked against the words around them: ``(part, kind, allowed numbers, what,
#: pattern, cross)``. A citation of that kind whose nearest context word (within its clause; case-insensitive,
#: not inside a file or identifier name) belongs to an object must cite one of that object's numbers. ``cross``:
#: the pattern is specific enough to flag a citation of the other part too (a main-paper equation cited next to
#: "loss" must be the appendix's loss equation); generic patterns ("network") only judge citations of their own part.
CURATED = [
    ("main", "equations", {"1"}, "the mesh regressor (Eq. 1)",
     r"mesh regressor|\bheads?\b|1D conv|\\mathbf P\^|P\^u|soft-argmax|heatmap|logits|\bGCN\b", False),
    ("main", "equations", {"2"}, "the back-projection / lift (Eq. 2)",
     r"back-?project|\blift|K_f\b|K\^\{-1\}|fixed focal|focal (?:length )?(?:of )?1000|camera-frame points|"
     r"root-relative depth|K_hat", False),
    ("main", "equations", {"3"}, "ARE's weighted covariance / Kabsch (Eq. 3)",
     r"Kabsch|covariance|\bSVD\b|Rotation Estimator|(?-i:\(ARE, )", False),
    ("main", "equations", {"4"}, "world -> relative rotations (Eq. 4)",
     r"relative rotations?|world[ _]?(?:->|→|to)[ _]?relative|relative[ _]to[ _]world|world <-> relative", False),
    ("main", "equations", {"5"}, "the projected simplified SMPL (Eq. 5)", r"(?<![-\w])projected|simplified SMPL",
     False),
    ("main", "equations", {"6"}, "the linear model (Eq. 6)", r"linear model|read literally|x_r|B_r|W_r", False),
    ("main", "equations", {"6", "7"}, "the DLT system / least squares (Eqs. 6-7)",
     r"\bDLT\b|least[- ]squares|argmin|objective|A x = b", False),
    ("appendix", "equations", {"1"}, "the training loss (appendix Eq. 1)",
     r"\blosse?s?\b|L_\\theta|L_M\b|\\omega_k L_k|\\lambda_k L_k", True),
    ("main", "figures", {"2"}, "the framework overview (Fig. 2)",
     r"overview|architecture|framework|pipeline|encoder|regressor|network|end to end|end-to-end", False),
    ("main", "figures", {"3"}, "the 24 segments (Fig. 3)", r"segment", False),
    ("main", "tables", {"2"}, "ARE vs PLIKS on ground truth (Table 2)",
     r"protocol|ARE alone|ARE vs|twice|closed-form|\b7 m\b|ground[- ]truth (?:vertex )?projections|error analysis",
     False),
    ("main", "tables", {"6"}, "occlusion (Table 6)", r"occlu", False),
    ("main", "tables", {"7"}, "the ablation (Table 7)", r"ablation", True),
    ("appendix", "tables", {"1"}, "the shape regulariser under noise (appendix Table 1)",
     r"regularis|regulariz|vertex noise|under noise", True),
    ("appendix", "figures", {"1"}, "focal length (appendix Fig. 1)", r"focal", False),
    ("appendix", "figures", {"2"}, "the shape regulariser in training (appendix Fig. 2)",
     r"beta_vary|regularis|regulariz|identity", False),
]
_CURATED = [(p, k, allowed, what, re.compile(r"(?<![\w/])(?:" + pat + ")", re.I), cross)
            for p, k, allowed, what, pat, cross in CURATED]
_CLAUSE_END = re.compile(r"\n\s*\n|\n\s*(?:\d+\.\s|[*-]\s|#)|\||\\\\|(?<=[a-z)\]`*])\.\s+(?=[A-Z*`$])")
WINDOW_BEFORE, WINDOW_AFTER = 110, 60


def _numbers(s: str) -> list[str]:
    """``"6–7"`` -> ``["6", "7"]``, ``"3, 4 and 5"`` -> ``["3", "4", "5"]``, ``"(6)-(8)"`` -> 6, 7, 8."""
    toks = re.findall(r"\d+(?:\.\d+)?|–|—|-|to", s)
    out, i = [], 0
    while i < len(toks):
        t = toks[i]
        if t in ("–", "—", "-", "to") and out and i + 1 < len(toks) and "." not in out[-1] + toks[i + 1]:
            out.extend(str(n) for n in range(int(out[-1]) + 1, int(toks[i + 1]) + 1))
            i += 2
            continue
        if t not in ("–", "—", "-", "to"):
            out.append(t)
        i += 1
    return out


def find_citations(text: str) -> list[dict]:
    """Paper citations in ``text``: ``{"start", "end", "raw", "part", "kind", "numbers"}`` in order."""
    cites = []
    for m in CITE_RE.finditer(text):
        kind = KIND_OF[re.sub(r"(s|ures?|uations?|les?|s\.)$|\.$", "", m.group("kind")).rstrip(".").lower()
                       .replace("figur", "fig").replace("equat", "eq").replace("tabl", "table")]
        if kind == "sections" and "." not in m.group("nums") and not re.search(r"paper(?:'s)?\s*$",
                                                                               text[max(0, m.start() - 12):m.start()]):
            continue  # "Sec. 4" without "paper": too often a notebook's own section; dotted "Sec. 3.2" always counts
        cites.append({"start": m.start(), "end": m.end(), "raw": m.group(0).strip(),
                      "part": "appendix" if m.group("app") else "main", "kind": kind,
                      "numbers": _numbers(m.group("nums"))})
    return cites


def _clause(text: str, cites: list[dict], i: int) -> tuple[str, int]:
    """The words around citation ``i`` (clipped at clause ends and at neighbouring citations of the same kind),
    and the citation's offset in that string."""
    c = cites[i]
    lo, hi = max(0, c["start"] - WINDOW_BEFORE), min(len(text), c["end"] + WINDOW_AFTER)
    for j, d in enumerate(cites):
        if j != i and d["kind"] == c["kind"]:
            if d["end"] <= c["start"]:
                lo = max(lo, d["end"])
            elif d["start"] >= c["end"]:
                hi = min(hi, d["start"])
    before, after = text[lo:c["start"]], text[c["end"]:hi]
    ends = list(_CLAUSE_END.finditer(before))
    if ends:
        before = before[ends[-1].end():]
    m = _CLAUSE_END.search(after) or re.search(r"[,;]", after)
    m2 = re.search(r"[,;]", after)  # what follows a citation describes it up to the next comma
    cut = min([x.start() for x in (m, m2) if x] or [len(after)])
    after = after[:cut]
    return before + c["raw"] + after, len(before)


def lint_text(text: str, refs: dict) -> list[tuple[int, str, str]]:
    """Problems of the citations in ``text`` against the map ``refs``: ``(line, citation, message)``."""
    problems = []
    cites = find_citations(text)
    for i, c in enumerate(cites):
        line = text.count("\n", 0, c["start"]) + 1
        have = refs[c["part"]][c["kind"]]
        missing = [n for n in c["numbers"] if n not in have]
        if missing:
            pre = "appendix " if c["part"] == "appendix" else ""
            problems.append((line, c["raw"], f"{pre}{KIND_NAMES[c['kind']]} {', '.join(missing)} does not exist in "
                                             f"the paper (docs/paper_refs.json)"))
            continue
        clause, at = _clause(text, cites, i)
        best = None
        for part, kind, allowed, what, pat, cross in _CURATED:
            if kind != c["kind"] or (part != c["part"] and not cross):
                continue
            for m in pat.finditer(clause):
                dist = at - m.end() if m.end() <= at else m.start() - (at + len(c["raw"]))
                dist = max(dist, 0)
                if best is None or dist < best[0]:
                    best = (dist, part, allowed, what, m.group(0))
        if best is not None:
            _, part, allowed, what, word = best
            if part != c["part"] or not allowed & set(c["numbers"]):
                problems.append((line, c["raw"], f"cited next to {word!r}, which is {what}"))
    return problems


def scanned_files(root: Path = ROOT) -> list[Path]:
    """The files whose citations are checked: notebooks, the package, tools, benchmarks, tests, the Markdown docs."""
    files = sorted((root / "notebooks").glob("*.ipynb"))
    for pat in ("pliks_ref/**/*.py", "tools/**/*.py", "benchmarks/**/*.py", "tests/*.py",
                "docs/**/*.md", "notebooks/*.md", "tools/*.md", "benchmarks/*.md", "*.md"):
        files += sorted(root.glob(pat))
    skip = {root / "tests" / "test_paper_refs.py"}  # holds wrong citations on purpose
    return [f for f in dict.fromkeys(files) if f not in skip]


def lint_file(path: Path, refs: dict, root: Path = ROOT) -> list[str]:
    """``"path:where: citation: message"`` for each problem in a file (notebooks: per cell)."""
    rel = path.relative_to(root) if path.is_relative_to(root) else path
    if path.suffix == ".ipynb":
        nb = json.loads(path.read_text(encoding="utf-8"))
        out = []
        for k, cell in enumerate(nb["cells"]):
            src = "".join(cell["source"])
            out += [f"{rel}:cell {k} line {ln}: {raw}: {msg}" for ln, raw, msg in lint_text(src, refs)]
        return out
    return [f"{rel}:{ln}: {raw}: {msg}" for ln, raw, msg in lint_text(path.read_text(encoding="utf-8"), refs)]


def load_map(path: Path = MAP_PATH) -> dict:
    return json.loads(Path(path).read_text(encoding="utf-8"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--paper", help="the paper's LaTeX text (default: found automatically)")
    ap.add_argument("--map", default=str(MAP_PATH), help="the map file (default docs/paper_refs.json)")
    ap.add_argument("--json", action="store_true", help="print the derived numbering as JSON")
    ap.add_argument("--check", action="store_true", help="compare with the map file; exit 1 on a difference")
    ap.add_argument("--write", action="store_true", help="rewrite the map file (keeping its descriptions)")
    ap.add_argument("--continuous", action="store_true", help="do not restart the counters in the appendix")
    ap.add_argument("--lint", nargs="*", metavar="FILE",
                    help="check the citations in FILEs (default: every scanned file) against the map; exit 1 on a "
                         "problem (what tests/test_paper_refs.py runs)")
    ap.add_argument("--root", default=str(ROOT), help="repository root whose files --lint scans (default: this one)")
    args = ap.parse_args(argv)
    if args.lint is not None:
        refs = load_map(Path(args.map))
        root = Path(args.root).resolve()
        files = [Path(f).resolve() for f in args.lint] or scanned_files(root)
        problems = [p for f in files for p in lint_file(f, refs, root)]
        print("\n".join(problems) if problems else f"{len(files)} files: every citation exists and fits its context")
        return 1 if problems else 0
    paper = find_paper(args.paper)
    if paper is None:
        print("paper text not found: pass --paper or set PLIKS_PAPER_TEXT", file=sys.stderr)
        return 2
    text = paper.read_text(encoding="utf-8")
    derived = derive(text, continuous=args.continuous)
    map_path = Path(args.map)
    old = json.loads(map_path.read_text(encoding="utf-8")) if map_path.exists() else None
    if args.check:
        if old is None:
            print(f"{map_path}: missing", file=sys.stderr)
            return 1
        diffs = compare(derived, old)
        for d in diffs:
            print(d)
        print(f"{map_path}: {'OK' if not diffs else f'{len(diffs)} difference(s)'} against {paper}")
        return 1 if diffs else 0
    if args.write:
        if args.continuous:
            print("--write uses the restarted (document) numbering; drop --continuous", file=sys.stderr)
            return 2
        new = merge(derived, old, paper, text)
        map_path.write_text(json.dumps(new, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
        print(f"wrote {map_path}")
        return 0
    if args.json:
        print(json.dumps(derived, indent=1, ensure_ascii=False))
        return 0
    print(f"paper: {paper}")
    sp = derived["split"]
    print(f"appendix starts at line {sp['line']}; counters restart: {sp['restart']} ({sp['reason'] or 'continuous'})")
    print(format_map(merge(derived, old, paper, text) if old and not args.continuous else derived))
    return 0


if __name__ == "__main__":
    sys.exit(main())

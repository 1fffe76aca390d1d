"""Compiled numbers of the paper's labels (`thm:threshold` -> "Theorem 1"), counted from the LaTeX source.

ieeeconf declares each \\newtheorem with its own counter, so Assumptions, Lemmas, Theorems,
Definitions and Remarks are numbered separately; equations count every unstarred equation
environment; tables are numbered in Roman numerals (IEEE style, "TABLE I"), and so are the sections
(:func:`section_number`, "Sec. V").
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["numbering", "section_number", "label_number", "paper_text", "PAPER_PATH", "ENVIRONMENTS"]

#: the copy of the paper the proofs layer reads (identical to ../shared/paper.tex)
PAPER_PATH = Path(__file__).parent / "data" / "paper.tex"

#: environment -> name in the compiled paper (each has its own counter in ieeeconf)
ENVIRONMENTS = {"assumption": "Assumption", "lemma": "Lemma", "theorem": "Theorem", "definition": "Definition",
                "remark": "Remark", "equation": "eq.", "table": "Table", "figure": "Fig."}

_ROMAN = ["", "I", "II", "III", "IV", "V", "VI", "VII", "VIII", "IX", "X"]
_BEGIN = re.compile(r"\\begin\{(" + "|".join(ENVIRONMENTS) + r")\}")
_END = re.compile(r"\\end\{(" + "|".join(ENVIRONMENTS) + r")\}")
_LABEL = re.compile(r"\\label\{([^}]*)\}")


def paper_text(path: str | Path | None = None) -> str:
    """The LaTeX source of the paper (default: proofs/data/paper.tex)."""
    return Path(path or PAPER_PATH).read_text(encoding="utf-8")


def _strip_comments(tex: str) -> str:
    return re.sub(r"(?<!\\)%.*", "", tex)


def numbering(tex: str) -> dict[str, str]:
    """{label: compiled number} for every label inside a numbered environment.

    Examples
    --------
    >>> numbering(r"\\begin{lemma}\\label{a}x\\end{lemma}\\begin{lemma}\\label{b}\\end{lemma}")
    {'a': 'Lemma 1', 'b': 'Lemma 2'}
    """
    tex = _strip_comments(tex)
    counters = {k: 0 for k in ENVIRONMENTS}
    out: dict[str, str] = {}
    events = sorted([(m.start(), "begin", m.group(1)) for m in _BEGIN.finditer(tex)]
                    + [(m.start(), "end", m.group(1)) for m in _END.finditer(tex)]
                    + [(m.start(), "label", m.group(1)) for m in _LABEL.finditer(tex)])
    current = None
    for _, kind, val in events:
        if kind == "begin":
            counters[val] += 1
            current = val
        elif kind == "end":
            current = None
        elif current is not None and val not in out:
            n = counters[current]
            num = _ROMAN[n] if current == "table" and n < len(_ROMAN) else str(n)
            out[val] = f"{ENVIRONMENTS[current]} ({num})" if current == "equation" else f"{ENVIRONMENTS[current]} {num}"
            current = None
    return out


def section_number(tex: str, label: str) -> str:
    """'Sec. V' for the label of the fifth \\section (the compiled IEEE numbering), '?' if absent.

    Examples
    --------
    >>> section_number(r"\\section{A}\\label{a}\\section{B}\\label{b}", "b")
    'Sec. II'
    """
    pos = tex.find(r"\label{" + label + "}")
    if pos < 0:
        return "?"
    n = len(re.findall(r"\\section\{", tex[:pos]))
    return f"Sec. {_ROMAN[n]}" if 0 < n < len(_ROMAN) else "?"


def label_number(tex: str, label: str, numbers: dict[str, str] | None = None) -> str:
    """The compiled number of any label: a numbered environment (:func:`numbering`, or ``numbers`` when given)
    or a section (:func:`section_number`); '?' when the paper has no such label.

    Examples
    --------
    >>> label_number(r"\\section{A}\\label{sec:a}\\begin{lemma}\\label{lem:b}\\end{lemma}", "lem:b")
    'Lemma 1'
    >>> label_number(r"\\section{A}\\label{sec:a}", "sec:a")
    'Sec. I'
    """
    numbers = numbering(tex) if numbers is None else numbers
    return numbers[label] if label in numbers else section_number(tex, label)

"""House rule: the code's texts describe the code as it is; the project's history lives in CHANGELOG.md only.

Scanned: the docstrings and comments of fdi_symbolic/, tests/, bench/ and the notebook builder (read with ast and
tokenize, so code and ordinary string constants are not), and as plain text the documentation pages (docs/, not
docs/_build), the README and the Makefile's comments.  Flagged: references to numbered tracker items and the phrases
of a narrated change of behaviour (see ``PATTERNS``), each reported as file:line.
"""

from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: what a text may not say, with the reason shown in the failure
PATTERNS: list[tuple[re.Pattern[str], str]] = [
    (re.compile(r"\b[Ii]ssues? #?\d+"), "a tracker reference"),
    (re.compile(r"\bno longer\b", re.IGNORECASE), "narrates a change"),
    # "X is used to compute Y" describes the code; only the habitual form (what the code once did) is flagged
    (re.compile(r"(?<!\bis )(?<!\bare )(?<!\bbe )(?<!\bbeen )(?<!\bbeing )(?<!\bwas )(?<!\bwere )\bused to\b",
                re.IGNORECASE), "narrates a change"),
    (re.compile(r"\bearlier name\b", re.IGNORECASE), "narrates a rename"),
    (re.compile(r"\bas before\b", re.IGNORECASE), "narrates a change"),
]

#: (path relative to the root, text on the line) -> why the match is legitimate; keep it tiny
ALLOWED: dict[tuple[str, str], str] = {}


def text_hits(text: str, where: str, first_line: int = 1) -> list[str]:
    """``where:line: match (reason)`` for every pattern match in *text*, whose first line is *first_line*.

    >>> [hit.split(": ")[0] for hit in text_hits("a filter\\nthat no " + "longer bridges gaps", "x.md")]
    ['x.md:2']
    >>> text_hits("the quantile is used to set the threshold", "x.md")
    []
    """
    out = []
    for k, line in enumerate(text.splitlines()):
        for pattern, why in PATTERNS:
            for m in pattern.finditer(line):
                if (where, line.strip()) not in ALLOWED:
                    out.append(f"{where}:{first_line + k}: {m.group(0)} ({why})")
    return out


def python_hits(source: str, where: str) -> list[str]:
    """The matches of :func:`text_hits` in the comments and docstrings (module, class, function) of *source*."""
    tree = ast.parse(source)
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
                docstrings.add((first.value.lineno, first.value.col_offset))
    out = []
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT or (tok.type == tokenize.STRING and tok.start in docstrings):
            out += text_hits(tok.string, where, tok.start[0])
    return out


def makefile_hits(text: str, where: str) -> list[str]:
    """The matches of :func:`text_hits` in the comments (from ``#`` to the end of a line) of a Makefile."""
    out = []
    for k, line in enumerate(text.splitlines()):
        if "#" in line:
            out += text_hits(line[line.index("#"):], where, k + 1)
    return out


def _python_files() -> list[Path]:
    files = [*sorted((ROOT / "fdi_symbolic").rglob("*.py")), *sorted((ROOT / "tests").glob("*.py")),
             *sorted((ROOT / "bench").glob("*.py")), ROOT / "notebooks" / "build_notebooks.py"]
    return [p for p in files if p.exists()]


def _text_files() -> list[Path]:
    docs = [p for p in sorted((ROOT / "docs").rglob("*")) if p.suffix in (".md", ".rst") and "_build" not in p.parts]
    return [*docs, ROOT / "README.md"]


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def test_the_scanners_find_planted_narration():
    """Each pattern is found where it is planted (comment, docstring, page, Makefile comment) and named by
    file:line; code, ordinary strings and present-tense uses of the same words are not flagged."""
    planted = ('"""Module.\n\nSee issue 12."""\n'
               "x = 'no longer, in a string constant: code, not text'\n"
               "def f():\n"
               "    '''Returns 1, as before.'''\n"
               "    return 1  # the earlier name of f\n"
               "# this used to return 2\n"
               "# a quantile is used to set it; issue numbers and issued warnings are fine\n")
    assert python_hits(planted, "p.py") == [
        "p.py:3: issue 12 (a tracker reference)",
        "p.py:6: as before (narrates a change)",
        "p.py:7: earlier name (narrates a rename)",
        "p.py:8: used to (narrates a change)",
    ]
    assert text_hits("# Page\n\nIssues 4 and 5 are done.\nIt No Longer hangs.\n", "d.md") == [
        "d.md:3: Issues 4 (a tracker reference)", "d.md:4: No Longer (narrates a change)"]
    assert makefile_hits("test:  # as before\n\techo issue 3\n", "Makefile") == ["Makefile:1: as before (narrates a change)"]


@pytest.mark.parametrize("path", _python_files(), ids=_rel)
def test_docstrings_and_comments_do_not_narrate_history(path):
    hits = python_hits(path.read_text(encoding="utf-8"), _rel(path))
    assert not hits, "history belongs in CHANGELOG.md; describe the code as it is:\n" + "\n".join(hits)


def test_documentation_pages_do_not_narrate_history():
    hits = [h for p in _text_files() for h in text_hits(p.read_text(encoding="utf-8"), _rel(p))]
    hits += makefile_hits((ROOT / "Makefile").read_text(encoding="utf-8"), "Makefile")
    assert not hits, "history belongs in CHANGELOG.md; describe the code as it is:\n" + "\n".join(hits)

"""The code map of docs/architecture.md, generated from the modules themselves: one table row per
module of ``uavswarm/``, ``agents/`` and ``scenarios/``, per script of ``benchmarks/`` and
``examples/`` and for ``bootstrap.py``, each with the first sentence of its docstring.

    python tests/_codemap.py           # print the section
    python tests/_codemap.py --write   # replace docs/architecture.md's section with it

The section lies between the lines ``<!-- codemap -->`` and ``<!-- /codemap -->`` of
docs/architecture.md (the README links it);
``tests/test_codemap.py`` fails when it differs from what this module generates, so the map
changes with the code.  The docstrings are read with ``ast`` (nothing is imported).  Choice: a
module's first sentence (its first paragraph up to a full stop followed by a capital letter)
rather than its literal first line, which the docstrings wrap mid-sentence; reST markup (double
backquotes, roles such as ``:func:``) becomes markdown code.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
README = REPO / "docs" / "architecture.md"
"""The document that holds the map."""
BEGIN, END = "<!-- codemap -->", "<!-- /codemap -->"
PACKAGES = ("uavswarm", "agents", "scenarios")
SCRIPTS = ("benchmarks", "examples")
INTRO = ("Generated from each module's docstring by `python tests/_codemap.py --write` "
         "(`tests/test_codemap.py` checks that it is current).")


def modules() -> list[Path]:
    """Every module the map lists, relative to the repository, in the map's order."""
    found = [p for pkg in PACKAGES for p in sorted((REPO / pkg).rglob("*.py"))]
    found += [p for d in SCRIPTS for p in sorted((REPO / d).glob("*.py"))]
    found.append(REPO / "bootstrap.py")
    return [p.relative_to(REPO) for p in found]


def summary(docstring: str) -> str:
    """The first sentence of ``docstring``'s first paragraph, on one line, as markdown."""
    para = " ".join(docstring.strip().split("\n\n", 1)[0].split())
    m = re.search(r"(?<!\be\.g)(?<!\bi\.e)(?<!\bFigs)(?<!\bFig)(?<!\beqs)(?<!\beq)"
                  r"(?<!\bal)[.!?](?=\s+[A-Z(]|$)", para)
    text = para[:m.end()] if m else para
    text = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", text)  # :func:`x` -> `x`
    text = text.replace("``", "`")
    return text.replace("|", "\\|")


def docstring_of(path: Path) -> str | None:
    return ast.get_docstring(ast.parse((REPO / path).read_text(), str(path)))


def codemap() -> str:
    """The section (without its marker lines): an intro line and the table."""
    rows = []
    for path in modules():
        doc = docstring_of(path)
        if not doc:
            raise ValueError(f"{path} has no module docstring: the code map needs one")
        rows.append(f"| `{path.as_posix()}` | {summary(doc)} |")
    return "\n".join([INTRO, "", "| module | what it is |", "|---|---|", *rows])


def readme_section(text: str) -> str:
    """What the document holds between the markers (an error naming them when missing)."""
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise ValueError(f"{README.name} must hold one {BEGIN} line and one {END} line after it")
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip("\n")


def write() -> Path:
    """Replace the document's section with :func:`codemap`."""
    text = README.read_text()
    readme_section(text)  # the markers are there
    head, rest = text.split(BEGIN, 1)
    README.write_text(f"{head}{BEGIN}\n{codemap()}\n{END}{rest.split(END, 1)[1]}")
    return README


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:
        print(f"wrote {write()}")
    elif not sys.argv[1:]:
        print(codemap())
    else:
        sys.exit("usage: python tests/_codemap.py [--write]")

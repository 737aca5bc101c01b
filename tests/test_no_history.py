"""The repository describes the product, not how it was made.

Every tracked text file except ``CHANGELOG.md`` (where the changes between versions are told,
for users) and this one (its patterns' examples) is read line by line for the words of a lab
notebook: work periods and batches of work ("session", "wave"), the people or roles of the
making ("helper", code "review"), issue and pull-request numbers, commit hashes, and
before/after narratives ("used to be", "this change", "moved the numbers", "now ... instead
of", ...).  A hit fails naming ``file:line`` and the words.  The file names are ``git
ls-files``'; binary files (a NUL byte in their first 8 KiB) are skipped.  Where a word has a
legitimate sense here, the pattern is narrowed to the notebook's sense, and the narrowing is
explained beside it.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
EXEMPT = {"CHANGELOG.md", "tests/test_no_history.py"}
"""The one place where the changes between versions are told, and this file, which holds the
patterns and the lines they are tested on."""

WORDS = "|".join([
    r"[Ww]aves?",
    r"[Rr]eview(?:s|ed|er|ers|ing)?",
    r"[Hh]elpers?",
])
PATTERNS = [
    ("work periods, roles or reviews", re.compile(rf"\b(?:{WORDS})\b")),
    # a work period; a "Ray session" (Ray's own word for one ray.init's processes and temp
    # folder, recorded in .ray-session.json) is the sweep's, and SESSION is its file's constant
    ("a work period", re.compile(r"(?<!Ray )(?<!Ray's )(?<!ray-)\b[Ss]essions?\b")),
    ("an issue or pull-request number",
     re.compile(r"\b(?:issues?|PRs?|pull requests?|tickets?)\s*#?\d+\b", re.I)),
    ("a #number reference", re.compile(r"(?<![\w&/#'\"])#\d{1,5}\b(?![-\w])")),
    ("a commit hash",
     re.compile(r"(?<![\w.+/-])(?=[0-9a-f]*\d)(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}(?![\w.+-])")),
    ("a before/after narrative", re.compile(
        r"\b(?:(?:it|they|we|this|that|which|what|one|who)\s+used\s+to"
        r"|used\s+to\s+be"
        r"|this\s+(?:change|branch|commit|refactor|fix|rewrite|PR)"
        r"|the\s+(?:previous|earlier|last|next|old)\s+(?:change|branch|commit|refactor|version"
        r"|code)"
        r"|as\s+before|before\s+the\s+(?:rule|head|change|fix|rename|refactor)"
        r"|(?:it|they|that|which)\s+replaced|measured\s+again"
        r"|(?:default|repeated)\s+since"
        r"|moved\s+(?:the\s+)?(?:numbers|digits)"
        r"|predates?|postdates?"
        r"|re-?recorded|recorded\s+again"
        r"|not\s+committed|was\s+committed|were\s+committed"
        r"|(?:branch|branches)\s+w\d|w\d-\w+"
        r"|the\s+issue(?:'s)?"
        r"|the\s+lead"
        r"|formerly|previously"
        r")\b", re.I)),
    ("a before/after narrative (now ... instead of)",
     re.compile(r"\bnow\b[^.;:\n]{0,60}\binstead\s+of\b", re.I)),
]


def tracked_text_files() -> list[tuple[str, str]]:
    """``(path, text)`` of every tracked text file but :data:`EXEMPT`."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True,
                             check=True).stdout.decode()
    except (OSError, subprocess.CalledProcessError) as e:
        raise AssertionError(f"this check reads `git ls-files` in {REPO}: {e}") from e
    files = []
    for path in sorted(p for p in out.split("\0") if p and p not in EXEMPT):
        file = REPO / path
        if not file.is_file():
            continue
        data = file.read_bytes()
        if b"\0" not in data[:8192]:
            files.append((path, data.decode("utf-8", errors="replace")))
    return files


def hits(path: str, body: str) -> list[str]:
    """``"path:line: what: the words"`` for every pattern found in ``body``."""
    out = []
    for n, line in enumerate(body.splitlines(), 1):
        for what, pattern in PATTERNS:
            out += [f"{path}:{n}: {what}: {m.group(0)!r}" for m in pattern.finditer(line)]
    return out


FILES = tracked_text_files()


@pytest.mark.parametrize("path,body", FILES, ids=[p for p, _ in FILES])
def test_no_history_in_the_product(path, body):
    found = hits(path, body)
    assert not found, ("words of how the project was made (history goes to CHANGELOG.md):\n"
                       + "\n".join(found))


def unmasked(line: str) -> str:
    """An example line as the detector sees it: the examples are written with ``~`` inside
    their key word so that this file itself reads as no notebook."""
    return line.replace("~", "")


@pytest.mark.parametrize("line", [
    "measured in ses~sion 6", "the second wa~ve", "a revi~ew measured 4.8e-7",
    "the clients hel~per", "iss~ue 9", "GitHub iss~ue #~13", "see #~254 upstream",
    "at commit `33a59d1`", "main 36fbe93's kernels", "it used to raise", "before this change",
    "The loss over the flown slots moved the numbers", "these runs predate the rule",
    "the golden tables were re-recorded", "the script was not committed",
    "measured on branch w5-core", "what the issue warned of",
    "the network now runs on the flown slots instead of the padded batch",
    "the same dict as before the head existed", "bit-identical to the numpy core they replaced",
    "which is the scenario's default since", "a local session ends",
])
def test_a_notebook_line_is_found(line):
    assert hits("x", unmasked(line)), line
    assert "~" not in line or not hits("x", line)  # masked, the line passes


@pytest.mark.parametrize("line", [
    "Ray's SESSION file", "the seed used to draw the tasks", "were not used to choose it",
    "a 3.4028234663852886e38 bound", "colour #1f77b4", "[model §7](model.md#7-decisions)",
    "a checkpoint.pt.x9.tmp name", "the decision sequence", "its pid no longer runs",
    "sha256 of the task's JSON", "the old file or the new one", "one sweep's Ray session",
    "recorded in OUT/.ray-session.json", "the next run removes it",
    "a file that is no longer the one", "WORLDS changed since the recording: re-record",
])
def test_a_product_line_passes(line):
    assert not hits("x", line), line

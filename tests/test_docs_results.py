"""``docs/results`` holds only what the documents cite, and every citation resolves.

The committed results (``git ls-files docs/results``) stay within 85 files and 4.2 MB, hold no
logs, locks, scripts or trend files, and each of them is cited: by its path or by a folder
above it (a folder cited as such, e.g. ``docs/results/paper_avoid/``, cites what it holds),
from the README, ``docs/*.md``, ``scenarios/*.toml``, ``tests/``, ``benchmarks/`` or
``examples/``, or by a markdown link of a cited results page (a report links its figures).
A path is cited by its text ``docs/results/...`` anywhere in those files (brace lists such as
``s{0,1,2}`` expanded) or by a relative markdown link of a page under ``docs/`` or the README.
The other way round, every such citation names a committed file or folder, and every relative
markdown link of the README and of ``docs/`` resolves, so that a removed file cannot leave a
document pointing at nothing.
"""

from __future__ import annotations

import itertools
import posixpath
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
RESULTS = "docs/results"
MAX_FILES = 85
MAX_BYTES = 4_200_000
FORBIDDEN_SUFFIXES = (".log", ".lock", ".py", ".pyc", ".tmp", ".trend.txt", ".ipynb", ".sh")
"""Logs, locks, scripts (an experiment worth keeping is a scenario, a preset or a benchmark
with its command), temp files of interrupted writers, trend dumps, notebooks."""

PATH_CHARS = r"[\w.\-/{},]"
CITED_PATH = re.compile(r"(?<![\w./-])docs/results(?:/" + PATH_CHARS + r"*)?")
MD_LINK = re.compile(r"\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def tracked() -> list[str]:
    """The repository's tracked files that exist in the working tree."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True,
                             check=True).stdout.decode()
    except (OSError, subprocess.CalledProcessError) as e:
        raise AssertionError(f"these checks read `git ls-files` in {REPO}: {e}") from e
    return sorted(p for p in out.split("\0") if p and (REPO / p).is_file())


FILES = tracked()
RESULT_FILES = [p for p in FILES if p.startswith(RESULTS + "/")]
TRACKED = set(FILES)
FOLDERS = {posixpath.dirname(p) for p in FILES}
FOLDERS |= {f for d in list(FOLDERS) for f in itertools.accumulate(d.split("/"), "{}/{}".format)}


def is_source(path: str) -> bool:
    """Whether ``path`` is one of the files whose citations count (see the module docstring)."""
    top = path.split("/", 1)[0]
    return (path == "README.md"
            or (path.startswith("docs/") and path.count("/") == 1 and path.endswith(".md"))
            or (path.startswith("scenarios/") and path.endswith(".toml"))
            or top in ("tests", "benchmarks", "examples"))


def text(path: str) -> str | None:
    """A tracked file's text, or None for a binary file."""
    data = (REPO / path).read_bytes()
    if b"\0" in data[:8192]:
        return None
    return data.decode("utf-8", errors="replace")


def expand(token: str) -> list[str]:
    """``a/s{0,1}/b`` as ``a/s0/b``, ``a/s1/b``; trailing punctuation of prose dropped."""
    token = token.rstrip(".,:;")
    m = re.search(r"\{([^{}]*)\}", token)
    if not m:
        return [token.replace("{", "").replace("}", "")]
    return [x for part in m.group(1).split(",")
            for x in expand(token[:m.start()] + part + token[m.end():])]


def citations(path: str, body: str) -> list[tuple[int, str]]:
    """``(line, repository path)`` of every citation in ``body`` (a file at ``path``):
    ``docs/results/...`` texts, and relative markdown links of a markdown file."""
    out = []
    for n, line in enumerate(body.splitlines(), 1):
        for m in CITED_PATH.finditer(line):
            out += [(n, posixpath.normpath(t)) for t in expand(m.group(0))]
        if path.endswith(".md"):
            for m in MD_LINK.finditer(line):
                target = m.group(1).split("#", 1)[0]
                if not target or re.match(r"[a-z][a-z0-9+.-]*:", target):
                    continue  # an anchor on the same page, a URL
                out.append((n, posixpath.normpath(
                    posixpath.join(posixpath.dirname(path), target))))
    return out


def cited_results() -> tuple[set[str], list[str]]:
    """The results files cited (the closure through cited results pages) and every dangling
    citation as ``"file:line: target"``."""
    sources = [p for p in FILES if is_source(p) and p != "tests/test_docs_results.py"]
    docs_pages = [p for p in FILES if p.endswith(".md") and p.startswith("docs/")
                  and not p.startswith(RESULTS + "/")]
    todo = list(dict.fromkeys(sources + docs_pages))
    seen, cited, dangling = set(todo), set(), []
    while todo:
        path = todo.pop()
        body = text(path)
        if body is None:
            continue
        for line, target in citations(path, body):
            if target in TRACKED or target in FOLDERS:
                if not target.startswith(RESULTS + "/"):
                    continue
                inside = ({target} if target in TRACKED else
                          {p for p in RESULT_FILES if p.startswith(target + "/")})
                cited |= inside
                pages = sorted(p for p in inside if p.endswith(".md") and p not in seen)
                seen.update(pages)
                todo += pages
            elif target.startswith(RESULTS) or path.endswith(".md"):
                dangling.append(f"{path}:{line}: {target}")
    return cited, dangling


def test_results_stay_within_the_bounds():
    size = sum((REPO / p).stat().st_size for p in RESULT_FILES)
    assert RESULT_FILES, f"no tracked file under {RESULTS}"
    assert len(RESULT_FILES) <= MAX_FILES, (
        f"{len(RESULT_FILES)} files under {RESULTS}, at most {MAX_FILES}")
    assert size <= MAX_BYTES, f"{size:,} bytes under {RESULTS}, at most {MAX_BYTES:,}"


def test_results_hold_no_logs_locks_or_scripts():
    bad = [p for p in RESULT_FILES if p.endswith(FORBIDDEN_SUFFIXES)
           or posixpath.basename(p).startswith(".")]
    assert not bad, "not results (logs, locks, scripts, temp or hidden files): " + ", ".join(bad)


def test_every_result_is_cited():
    cited, _ = cited_results()
    uncited = [p for p in RESULT_FILES if p not in cited]
    assert not uncited, ("results that no document, scenario, test, benchmark or example cites "
                         "(cite them or remove them): " + ", ".join(uncited))


def test_every_citation_resolves():
    _, dangling = cited_results()
    assert not dangling, "citations of files that are not in the repository:\n" + "\n".join(
        dangling)


@pytest.mark.parametrize("token,paths", [
    ("docs/results/a/s{0,1}/c.pt.", ["docs/results/a/s0/c.pt", "docs/results/a/s1/c.pt"]),
    ("docs/results/paper,", ["docs/results/paper"]),
])
def test_citations_are_read_as_meant(token, paths):
    """The reader of citations expands brace lists and drops the prose's punctuation, and
    reads a markdown link relative to its page."""
    assert [t for _, t in citations("x.toml", f"see {token} here")] == paths
    assert citations("docs/x.md", "[r](results/a.md#top) [u](https://x.org/y)") == [
        (1, "docs/results/a.md")]

"""docs/architecture.md's code map is the one ``tests/_codemap.py`` generates from the modules'
docstrings: every module is listed, with its docstring's first sentence, and a module without a
docstring or a document without the section's markers is refused by name."""

from __future__ import annotations

import pytest

from tests import _codemap


def test_readme_code_map_is_generated_from_the_modules():
    section = _codemap.readme_section(_codemap.README.read_text())
    assert section == _codemap.codemap(), (
        "docs/architecture.md's code map is stale: run `python tests/_codemap.py --write`")


def test_every_module_is_in_the_map():
    table = _codemap.codemap()
    for path in _codemap.modules():
        assert f"| `{path.as_posix()}` | " in table
    for name in ("uavswarm/core.py", "agents/learners/fomaml.py", "scenarios/warmup.py",
                 "benchmarks/check_golden.py", "examples/torchrl_mappo.py", "bootstrap.py"):
        assert f"| `{name}` | " in table, name


def test_summary_is_the_first_sentence_as_markdown():
    doc = ("The ``Core`` (:class:`uavswarm.core.Core`) steps, eqs. (1)–(4), e.g. Fig. 2\n"
           "wrapped | here.  Second sentence.\n\nSecond paragraph.")
    assert _codemap.summary(doc) == ("The `Core` (`uavswarm.core.Core`) steps, eqs. (1)–(4), "
                                     "e.g. Fig. 2 wrapped \\| here.")
    assert _codemap.summary("No full stop\nat all") == "No full stop at all"


def test_missing_docstring_and_markers_are_named(tmp_path, monkeypatch):
    (tmp_path / "uavswarm").mkdir()
    (tmp_path / "uavswarm" / "bare.py").write_text("x = 1\n")
    monkeypatch.setattr(_codemap, "REPO", tmp_path)
    monkeypatch.setattr(_codemap, "PACKAGES", ("uavswarm",))
    monkeypatch.setattr(_codemap, "SCRIPTS", ())
    (tmp_path / "bootstrap.py").write_text('"""Set up."""\n')
    with pytest.raises(ValueError, match="uavswarm/bare.py has no module docstring"):
        _codemap.codemap()
    with pytest.raises(ValueError, match="<!-- codemap -->"):
        _codemap.readme_section("# no map here\n")

"""Every ``uavswarm`` command that the sweep documents show parses, and every sweep among them
passes the sweep's own up-front checks (``scenarios.sweep.check_spec``: the cells' command
lines parse) and loads the scenario of every one of its grid points (stricter than the sweep,
which runs the points that load); nothing is trained and Ray is not needed.

The documents: ``docs/sweeps.md``, ``docs/results/experiments/README.md``, the README's
``uavswarm sweep`` lines and the examples of ``uavswarm sweep --help``.  A command is taken
from a fenced code block (a line starting with ``uavswarm``, ``\\`` continuations joined) or
from inline code; inline ones that are bare (``uavswarm study``) or hold a placeholder (an
upper-case word such as ``SCENARIO`` or ``S``) are prose, not commands, and are skipped.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from scenarios import sweep
from scenarios.cli import build_parser, parse_cell
from scenarios.scenario import load_scenario

REPO = Path(__file__).resolve().parent.parent
DOCS = ["docs/sweeps.md", "docs/results/experiments/README.md"]
PLACEHOLDER = re.compile(r"^[A-Z]+$")


def block_commands(text: str) -> list[str]:
    """The ``uavswarm ...`` lines of the fenced code blocks (continuations joined, a trailing
    ``# comment`` and what follows two spaces of padding dropped)."""
    out, fenced, cur = [], False, ""
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if not fenced:
            continue
        stripped = line.strip()
        if cur:
            cur += " " + stripped
        elif re.match(r"uavswarm [a-z]+(\s|$)", stripped):  # not "uavswarm sweep: error"
            cur = stripped
        else:
            continue
        if cur.endswith("\\"):
            cur = cur[:-1].rstrip()
            continue
        out.append(re.split(r"\s{2,}(?:\(|#)|\s#\s", cur)[0].strip())
        cur = ""
    return out


def inline_commands(text: str) -> list[str]:
    """The ``uavswarm ...`` inline code spans outside fenced blocks that are whole commands."""
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    found = [" ".join(m.split()) for m in re.findall(r"`(uavswarm [^`]+)`", prose)]
    return [c for c in found if len(c.split()) > 2
            and not any(PLACEHOLDER.match(t) for t in shlex.split(c))]


def documented() -> list[tuple[str, str]]:
    """``(where, command)`` for every command of the documents (see the module docstring)."""
    cmds = []
    for doc in DOCS:
        text = (REPO / doc).read_text()
        cmds += [(doc, c) for c in block_commands(text) + inline_commands(text)]
    readme = (REPO / "README.md").read_text()
    cmds += [("README.md", c) for c in block_commands(readme)
             if c.startswith("uavswarm sweep ")]
    help_lines = [ln.strip() for ln in sweep.EPILOG.replace("\\\n", " ").splitlines()]
    cmds += [("uavswarm sweep --help", re.split(r"\s{2,}\(", ln)[0])
             for ln in help_lines if ln.startswith("uavswarm ")]
    return cmds


COMMANDS = documented()


def test_the_documents_hold_the_commands_they_should():
    """The extraction finds the commands it is meant to (a guard against a parser of the
    documents that silently finds nothing)."""
    where = {w for w, _ in COMMANDS}
    assert {"docs/sweeps.md", "uavswarm sweep --help",
            "docs/results/experiments/README.md"} <= where
    cmds = [c for _, c in COMMANDS]
    assert ("uavswarm sweep paper_adapt --seeds 0-4 --grid train.loss.entropy_coef=5.0,10.0"
            in cmds)
    assert any("--cell-args" in c and "{seed}" in c for c in cmds)
    assert len([c for c in cmds if c.startswith("uavswarm sweep ")]) >= 10


@pytest.mark.parametrize("where,command", COMMANDS, ids=[f"{w}: {c}" for w, c in COMMANDS])
def test_a_documented_command_parses_and_its_sweep_can_run(where, command, capsys):
    argv = shlex.split(command)[1:]
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:
        if e.code == 0:  # --help
            return
        pytest.fail(f"{where}: `{command}` does not parse (exit {e.code}): "
                    f"{capsys.readouterr().err.strip()}")
    if args.command == "sweep":  # every grid point loads, not only one (check_spec's rule)
        spec = sweep.spec_from_args(args)
        sweep.check_spec(spec, parse_cell)
        for point in spec.grid_points():
            load_scenario(spec.scenario, [*spec.sets, *point], spec.preset)


def test_a_sweep_of_an_unknown_key_is_refused_before_it_starts(tmp_path):
    """What the old example ``--grid train.entropy_coef=...`` would have met: no cell of it
    could run, so the sweep ends at once naming the key's real table; a bad --cell-args too.
    A grid point that fails alone is left to fail as a cell (the others run)."""
    def spec(*argv):
        args = build_parser().parse_args(["sweep", "paper", "--out", str(tmp_path), *argv])
        return sweep.spec_from_args(args)

    with pytest.raises(sweep.SweepError, match=r"no cell of this sweep can run: .*"
                                               r"train\.loss\.entropy_coef"):
        sweep.check_spec(spec("--seeds", "0", "--grid", "train.entropy_coef=5.0,10.0"),
                         parse_cell)
    with pytest.raises(sweep.SweepError, match="--bogus"):
        sweep.check_spec(spec("--seeds", "0", "--cell-args", "--bogus 3"), parse_cell)
    sweep.check_spec(spec("--seeds", "0", "--grid", "world.intruders=-1,3"), parse_cell)
    assert not (tmp_path / "cells").exists()  # checked, nothing written

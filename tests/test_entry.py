"""The `uavswarm` entry point (``scenarios.__main__``): a SIGINT while the command's modules are
imported ends it with 130 and one line, before the command runs; otherwise the command runs with
its arguments, and the caller's SIGINT handler is back afterwards."""

from __future__ import annotations

import os
import re
import signal
import sys
from pathlib import Path

import pytest

import scenarios.__main__ as entry

COMMAND = """\
import os, signal
calls = []
if {kill}:
    os.kill(os.getpid(), signal.SIGINT)  # a Ctrl-C that lands while this module is imported
def main(argv):
    calls.append(argv)
    return 7
"""


@pytest.fixture
def command(tmp_path, monkeypatch):
    def make(kill: bool) -> str:
        name = f"fake_command_{int(kill)}"
        (tmp_path / f"{name}.py").write_text(COMMAND.format(kill=kill))
        monkeypatch.syspath_prepend(str(tmp_path))
        monkeypatch.setattr(entry, "COMMAND", name)
        sys.modules.pop(name, None)
        return name
    return make


def test_sigint_while_starting_exits_130_with_one_line(command, capsys):
    name = command(kill=True)
    before = signal.getsignal(signal.SIGINT)
    assert entry.run(["train", "paper"]) == 130
    assert sys.modules[name].calls == []  # the command never ran
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted while starting" in err
    assert signal.getsignal(signal.SIGINT) is before


def test_the_command_runs_with_its_arguments(command):
    name = command(kill=False)
    before = signal.getsignal(signal.SIGINT)
    assert entry.run(["evaluate", "x.pt"]) == 7
    assert sys.modules[name].calls == [["evaluate", "x.pt"]]
    assert signal.getsignal(signal.SIGINT) is before


def test_the_console_script_is_this_entry_point():
    text = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    assert re.search(r'^uavswarm = "scenarios\.__main__:run"$', text, re.M)
    assert os.path.basename(entry.__file__) == "__main__.py"

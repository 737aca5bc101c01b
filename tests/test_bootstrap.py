"""``bootstrap.py``: its main job is the quick ``paper_adapt`` reproduction that its help and
the kernels' warm-up name, and an install is redone only when the project or the extras changed,
the warm-up only when the kernels' sources did (the commands it would run are recorded, not
run)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from scenarios import warmup
from scenarios.cli import build_parser

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def bootstrap():
    spec = importlib.util.spec_from_file_location("bootstrap", REPO / "bootstrap.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_main_job_is_the_quick_paper_adapt_reproduction(bootstrap):
    args = build_parser().parse_args(list(bootstrap.MAIN_JOB))
    assert (args.command, args.scenario, args.preset) == ("reproduce", "paper_adapt", "quick")
    assert (warmup.SCENARIO, warmup.PRESET) == (args.scenario, args.preset)
    assert f"uavswarm {' '.join(bootstrap.MAIN_JOB)}" in bootstrap.__doc__


def test_a_bad_command_prints_the_usage(bootstrap, capsys):
    assert bootstrap.main(["reproduse"]) == 2
    err = capsys.readouterr().err
    assert "usage: python3 bootstrap.py {reproduce,install,test}" in err
    assert "the main job: paper_adapt, quick preset" in err
    assert "uavswarm reproduce paper --preset quick" in err  # the paper's settings, named


def test_install_and_warm_up_are_redone_only_when_stale(bootstrap, tmp_path, monkeypatch):
    root = tmp_path / "repo"
    for name in ("pyproject.toml", *bootstrap.KERNELS):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(f"# {name}\n")
    venv = root / ".venv"
    py = venv / "bin" / "python"
    py.parent.mkdir(parents=True)
    py.write_text("")  # the venv exists: no new one is created
    calls = []
    monkeypatch.setattr(bootstrap, "ROOT", root)
    monkeypatch.setattr(bootstrap, "PY", py)
    monkeypatch.setattr(bootstrap, "STAMP", venv / ".uavswarm-install")
    monkeypatch.setattr(bootstrap, "run", lambda *cmd: calls.append([str(c) for c in cmd]))

    def installs(extras):
        calls.clear()
        bootstrap.install(extras)
        return [c[2:4] if c[1:3] == ["-m", "pip"] else c[1:] for c in calls]

    warm = ["-m", "scenarios.warmup"]
    first = installs("")
    assert first[-1] == warm and ["pip", "install"] in first and len(first) == 4
    assert installs("") == []  # nothing changed
    assert installs("dev")[-1] == warm  # more extras: installed, then warmed up again
    assert json.loads(bootstrap.STAMP.read_text())["extras"] == ["dev"]
    assert installs("") == []  # fewer extras than installed: nothing to do
    (root / bootstrap.KERNELS[1]).write_text("# changed\n")
    assert installs("dev") == [warm]  # the kernels changed: only the warm-up
    assert installs("dev") == []
    (root / "pyproject.toml").write_text("# changed\n")
    assert installs("dev")[-1] == warm  # the project changed: installed and warmed up
    assert installs("dev") == []

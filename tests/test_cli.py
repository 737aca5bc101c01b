"""The ``uavswarm`` command: every subcommand with tiny settings, resume, Ctrl-C, errors."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from agents.checkpoint import load_checkpoint, save_checkpoint
from agents.policy import PolicySpec, init_params
from scenarios.cli import main
from tests._harness import timeout, wait_rows
from tests._tiny import tiny_scenario
from uavswarm import WorldConfig

TINY = tiny_scenario("""
collision_check = ["swept", "endpoint"]
intruder_policy = ["random_walk", "pursuer", "learned"]
seeds = [0, 1]
""")
UAVSWARM = Path(sys.executable).with_name("uavswarm")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scenario") / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def trained(tiny, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    assert main(["train", str(tiny), "--algo", "fomaml", "--out", str(out), "--quiet"]) == 0
    return out


def _rows(path: Path) -> list[dict]:
    with open(path) as fh:
        return list(csv.DictReader(fh))


def _finite(x) -> bool:
    return math.isfinite(float(x))


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    return err.splitlines()[-1]


# ------------------------------------------------------------------------------ help
def test_help(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for cmd in ("train", "adapt", "evaluate", "reproduce", "study", "render"):
        assert cmd in out
    for cmd in ("train", "adapt", "evaluate", "reproduce", "study", "render"):
        assert main([cmd, "--help"]) == 0
        text = capsys.readouterr().out
        for opt in ("--seed", "--out", "--set", "--preset", "--quiet"):
            assert opt in text, (cmd, opt)
        assert "--device" not in text  # everything runs on the CPU


# ------------------------------------------------------------------------------ train
def test_train_writes_everything(trained):
    for name in ("checkpoint.pt", "metrics.jsonl", "metrics.csv", "scenario.toml",
                 "tasks_train.json", "tasks_validation.json", "tasks_eval.json",
                 "tasks_figure.json", "training.png"):
        assert (trained / name).is_file(), name
    rows = [json.loads(line) for line in open(trained / "metrics.jsonl")]
    assert [r["iteration"] for r in rows] == [0, 1, 2, 3, 4]
    assert [r["iteration"] for r in rows if "val_reward" in r] == [0, 2, 4]
    for r in rows[1:]:
        assert 0 <= r["success_rate"] <= 1 and _finite(r["reward"]) and _finite(r["entropy"])
    csv_rows = _rows(trained / "metrics.csv")
    assert len(csv_rows) == 5 and "reward" in csv_rows[0] and "val_reward" in csv_rows[0]
    ck = load_checkpoint(trained / "checkpoint.pt")
    assert ck.meta["algo"] == "fomaml" and ck.meta["iteration"] == 4
    assert ck.learner_state["iteration"] == 4 and ck.scenario["name"] == "tiny"
    assert ck.cfg.horizon == 10


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in ("seconds", "wall")} for r in rows]


def test_resume_is_bit_exact(tiny, trained, tmp_path, capsys):
    out = tmp_path / "resumed"
    base = ["train", str(tiny), "--algo", "fomaml", "--out", str(out), "--quiet"]
    assert main(base + ["--iterations", "2"]) == 0
    assert main(base) == 2  # a checkpoint is there: refuse to overwrite it
    assert "--resume" in _error_line(capsys)
    assert main(base + ["--resume"]) == 0
    a, b = load_checkpoint(trained / "checkpoint.pt"), load_checkpoint(out / "checkpoint.pt")
    assert all(torch.equal(a.params[k], b.params[k]) for k in a.params)
    ra = [json.loads(line) for line in open(trained / "metrics.jsonl")]
    rb = [json.loads(line) for line in open(out / "metrics.jsonl")]
    assert _strip(ra) == _strip(rb)
    assert main(["train", str(tiny), "--algo", "joint", "--out", str(out), "--resume",
                 "--quiet"]) == 2
    assert "fomaml" in _error_line(capsys)
    assert main(base + ["--resume", "--set", "world.intruders=5"]) == 2
    assert "[world] (differs in intruders)" in _error_line(capsys)
    assert main(base + ["--resume", "--seed", "9"]) == 2
    assert "[train] configuration" in _error_line(capsys)
    assert main(["train", str(tiny), "--algo", "fomaml", "--out", str(tmp_path / "none"),
                 "--resume"]) == 2
    assert "no checkpoint" in _error_line(capsys)


def test_a_run_made_before_an_option_existed_resumes(tiny, tmp_path):
    """A checkpoint whose stored [world]/[tasks]/[train] tables lack a key (an option added
    after the run started) resumes: the missing key is its default, the behaviour it ran with."""
    out = tmp_path / "old"
    base = ["train", str(tiny), "--algo", "fomaml", "--out", str(out), "--quiet"]
    assert main(base + ["--iterations", "2"]) == 0
    ck = load_checkpoint(out / "checkpoint.pt")
    world = {k: v for k, v in ck.scenario["world"].items() if k != "intruder_paths"}
    train = {k: v for k, v in ck.meta["train_config"].items() if k != "train_collision_scale"}
    save_checkpoint(out / "checkpoint.pt", spec=ck.spec, cfg=ck.cfg, params=ck.params,
                    learner_state=ck.learner_state, scenario={**ck.scenario, "world": world},
                    meta={**ck.meta, "train_config": train})
    assert main(base + ["--resume"]) == 0
    assert load_checkpoint(out / "checkpoint.pt").meta["iteration"] == 4
    assert main(base + ["--resume", "--set", "world.intruder_paths='per_task'"]) == 2


def test_ctrl_c_saves_and_resumes(tiny, trained, tmp_path, monkeypatch, capsys):
    import agents.learners

    real = agents.learners.make_learner
    calls = {"n": 0}

    def make(*a, **k):
        learner = real(*a, **k)
        step = learner.step

        def interrupted_step():
            calls["n"] += 1
            if calls["n"] == 3:
                raise KeyboardInterrupt
            return step()

        learner.step = interrupted_step
        return learner

    monkeypatch.setattr(agents.learners, "make_learner", make)
    out = tmp_path / "ctrlc"
    args = ["train", str(tiny), "--algo", "fomaml", "--out", str(out), "--quiet"]
    assert main(args) == 130
    err = capsys.readouterr().err
    assert "interrupted at iteration 2" in err and "--resume" in err and "Traceback" not in err
    assert load_checkpoint(out / "checkpoint.pt").meta["iteration"] == 2
    monkeypatch.setattr(agents.learners, "make_learner", real)
    assert main(args + ["--resume"]) == 0
    a, b = load_checkpoint(trained / "checkpoint.pt"), load_checkpoint(out / "checkpoint.pt")
    assert all(torch.equal(a.params[k], b.params[k]) for k in a.params)


def test_sigint_in_a_real_process(tiny, tmp_path):
    out = tmp_path / "sigint"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([str(UAVSWARM), "train", str(tiny), "--algo", "joint", "--out",
                             str(out), "--iterations", "100000", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    wait_rows(out, 3, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=timeout(600))
    assert proc.returncode == 130, err
    assert "checkpoint saved" in err and "Traceback" not in err
    ck = load_checkpoint(out / "checkpoint.pt")
    assert ck.meta["iteration"] >= 2


def test_every_algo_trains(tiny, tmp_path):
    for algo in ("joint", "joint-center", "vanilla", "maml", "reptile"):
        out = tmp_path / algo
        assert main(["train", str(tiny), "--algo", algo, "--out", str(out), "--quiet",
                     "--iterations", "1", "--set", "train.validation_updates=0"]) == 0
        ck = load_checkpoint(out / "checkpoint.pt")
        assert ck.meta["algo"] == algo
        assert ck.cfg.knows_center == (algo == "joint-center")
    # pursuit: collector and intruders learn together; the intruders' policy is saved apart
    out = tmp_path / "pursuit"
    args = ["train", str(tiny), "--algo", "pursuit", "--out", str(out), "--quiet",
            "--set", "world.intruder_reward='pursue'", "--set", "train.validation_updates=0"]
    assert main(args + ["--iterations", "1"]) == 0
    assert main(args + ["--iterations", "2", "--resume"]) == 0
    intr = load_checkpoint(out / "intruders.pt")
    assert intr.spec.layout.startswith("intruder") and intr.meta["iteration"] == 2
    assert main(["train", str(tiny), "--algo", "pursuit", "--out", str(tmp_path / "p2"),
                 "--quiet"]) == 2  # the paper's intruders have no reward to learn from


# ------------------------------------------------------------------------------ evaluate
def test_evaluate_table(trained, tmp_path, capsys):
    out = tmp_path / "ev"
    assert main(["evaluate", str(trained / "checkpoint.pt"), "--tasks", "3", "--updates", "1",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "data collected" in text and "success" in text and "reward" in text
    (row,) = _rows(out / "evaluate.csv")
    assert row["n_tasks"] == "3"
    assert 0 <= float(row["success_rate"]) <= 1
    for k in ("data_collected", "reward"):
        assert _finite(row[k])
    doc = json.loads((out / "evaluate.json").read_text())
    assert doc["settings"]["updates"] == 1 and len(doc["per_task"]["reward"]) == 3
    assert len(_rows(out / "evaluate_tasks.csv")) == 3
    # no update, on another scenario (same observation layout)
    assert main(["evaluate", str(trained / "checkpoint.pt"), "--scenario", "dense_traffic",
                 "--set", "world.horizon=10", "--tasks", "2", "--updates", "0",
                 "--eval-episodes", "1", "--out", str(out)]) == 0
    assert "(no update)" in _rows(out / "evaluate.csv")[0]["method"]


def test_adapt_curve(trained, tmp_path):
    out = tmp_path / "ad"
    assert main(["adapt", str(trained / "checkpoint.pt"), "--updates", "2", "--episodes", "2",
                 "--out", str(out)]) == 0
    rows = _rows(out / "adapt_curve.csv")
    assert len(rows) == 3 * 2  # (updates + 1) × Task I, Task II
    assert {r["task"] for r in rows} == {"Task I", "Task II"}
    assert all(0 <= float(r["success_rate"]) <= 1 and _finite(r["reward"]) for r in rows)
    assert (out / "adapt.png").is_file()
    assert load_checkpoint(out / "adapted.pt").params["w1"].shape[0] == 2


def test_render_png_and_gif(trained, tmp_path):
    from PIL import Image

    out = tmp_path / "r"
    ckpt = str(trained / "checkpoint.pt")
    assert main(["render", ckpt, "--out", str(out), "--task", "II"]) == 0
    assert main(["render", ckpt, "--out", str(out), "--task-seed", "3", "--updates", "1",
                 "--episodes", "2", "--gif"]) == 0
    # without --updates, render adapts with [eval] updates, as its help says
    (png,) = out.glob("render_taskII_adapt*.png")
    gif = out / "render_task-seed3_adapt1.gif"
    assert Image.open(png).size[0] > 100
    im = Image.open(gif)
    assert im.n_frames >= 2


# ------------------------------------------------------------------------------ study
def test_study_baseline_and_checkpoints(tiny, trained, tmp_path, capsys):
    out = tmp_path / "st"
    assert main(["study", str(tiny), "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "straight" in text and "'learned' skipped" in text
    rows = _rows(out / "study.csv")
    factors = [r["factor"] for r in rows if r["collector"] == "straight"]
    assert factors.count("intruders") == 2 and factors.count("collision_check") == 2
    assert "learned" not in [r["value"] for r in rows]
    for r in rows:
        assert r["n"] == "4"  # 2 tasks × 2 seeds
        for k in ("collision_rate", "success_rate", "lost_rate", "deadline_rate"):
            assert 0 <= float(r[k]) <= 1
        assert _finite(r["data_collected"]) and _finite(r["reward"])
    zero = next(r for r in rows if r["factor"] == "intruders" and r["value"] == "0")
    assert float(zero["collision_rate"]) == 0.0
    assert (out / "study.md").read_text().count("|") > 20 and (out / "study.png").is_file()
    # a learned collector and a learned intruder policy
    cfg = WorldConfig(horizon=10)
    spec = PolicySpec.for_intruder(cfg)
    intr = tmp_path / "intruder.pt"
    save_checkpoint(intr, spec=spec, cfg=cfg, params=init_params(spec, 1, seed=0))
    out2 = tmp_path / "st2"
    assert main(["study", str(tiny), "--out", str(out2), "--checkpoint",
                 str(trained / "checkpoint.pt"), "--intruder-checkpoint", str(intr),
                 "--seed", "5", "--quiet"]) == 0
    rows = _rows(out2 / "study.csv")
    assert "learned" in [r["value"] for r in rows]
    assert all(r["n"] == "2" for r in rows)  # one seed
    assert "checkpoint" in (out2 / "study.md").read_text()
    # a collector checkpoint is not an intruder policy
    assert main(["study", str(tiny), "--out", str(out2), "--intruder-checkpoint",
                 str(trained / "checkpoint.pt"), "--quiet"]) == 2
    assert "intruder policy" in _error_line(capsys)


# ------------------------------------------------------------------------------ reproduce
def test_reproduce_tiny(tiny, tmp_path, capsys):
    out = tmp_path / "rep"
    sets = ["--set", "train.iterations=2", "--set", "train.vanilla_iterations=2"]
    # a method already trained in DIR/<algo> is resumed (here: already complete), not redone
    assert main(["train", str(tiny), "--algo", "fomaml", "--out", str(out / "fomaml"),
                 "--quiet", *sets]) == 0
    capsys.readouterr()
    assert main(["reproduce", str(tiny), "--out", str(out), "--quiet", *sets]) == 0
    printed = capsys.readouterr().out
    assert "resuming fomaml from iteration 2 of 2" in printed
    # the command ends with Table II read in one line, which the report repeats
    last = printed.rstrip().splitlines()[-1]
    assert last.startswith("Table II (data collected per episode, success): meta-DRL adapted ")
    for name in ("fig2_validation.png", "fig3_task1.png", "fig4_task2.png", "report.md",
                 "table2.csv", "report.json"):
        assert (out / name).is_file(), name
    for algo in ("fomaml", "joint", "joint-center", "vanilla"):
        assert (out / algo / "checkpoint.pt").is_file()
    with open(out / "table2.csv") as fh:
        reader = csv.DictReader(fh)
        assert reader.fieldnames == ["method", "data_collected", "success_rate", "reward"]
        rows = list(reader)
    methods = [r["method"] for r in rows]
    assert len(rows) == 6
    assert methods[0].startswith("meta-DRL") and "no update" in methods[1]
    assert "knows cluster centre" in methods[3] and methods[4].startswith("vanilla")
    assert methods[5].startswith("from scratch")
    for r in rows:
        assert 0 <= float(r["success_rate"]) <= 1
        assert _finite(r["data_collected"]) and _finite(r["reward"])
    report = (out / "report.md").read_text()
    assert "173.36" in report and "83.60" in report  # the paper's numbers beside ours
    assert "wall time" in report and "torch" in report and "from scratch" in report
    assert f"\n{last}.\n" in report


# ------------------------------------------------------------------------------ errors
@pytest.mark.parametrize("argv,words", [
    (["train", "no_such_scenario", "--algo", "fomaml"], ["unknown scenario"]),
    (["train", "/nonexistent/s.toml", "--algo", "fomaml"], ["not found"]),
    (["train", "paper", "--algo", "fomaml", "--set", "world.intruderz=1"],
     ["intruderz", "known keys"]),
    (["train", "paper", "--algo", "fomaml", "--set", "world.sensing_range=-3"],
     ["sensing_range", "-3"]),
    (["train", "paper", "--algo", "fomaml", "--preset", "nope"], ["preset", "quick"]),
    (["evaluate", "/nonexistent/checkpoint.pt"], ["no checkpoint file"]),
    (["study", "paper", "--checkpoint", "/nonexistent/c.pt"], ["no checkpoint file"]),
])
def test_bad_input_is_one_line_exit_2(argv, words, capsys, tmp_path):
    assert main(argv + ["--out", str(tmp_path / "o"), "--quiet"]) == 2
    line = _error_line(capsys)
    assert line.startswith(f"uavswarm {argv[0]}: error:")
    for w in words:
        assert w in line, (w, line)


def test_usage_errors_exit_2(capsys):
    assert main(["train", "paper", "--algo", "sgd"]) == 2
    assert "invalid choice" in capsys.readouterr().err
    assert main(["train", "paper", "--algo", "fomaml", "--iterations", "-1"]) == 2
    assert main(["frobnicate"]) == 2


def test_corrupt_checkpoint(tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["evaluate", str(bad), "--scenario", "paper"]) == 2
    assert "not a readable checkpoint" in _error_line(capsys)


def test_layout_mismatch_is_refused(trained, capsys, tmp_path):
    assert main(["evaluate", str(trained / "checkpoint.pt"), "--scenario", "paper",
                 "--set", "world.id_bits=4", "--out", str(tmp_path)]) == 2
    assert "observation layout" in _error_line(capsys)


def test_console_script_bad_value(tmp_path):
    r = subprocess.run([str(UAVSWARM), "train", "paper", "--algo", "fomaml", "--out",
                        str(tmp_path), "--set", "world.intruders=five"],
                       capture_output=True, text=True, timeout=timeout(600))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    assert "intruders must be an integer, got 'five'" in r.stderr


def test_render_shows_an_episode_of_the_measurement_stream(trained, tmp_path, monkeypatch):
    """After adaptation, render's shown episode draws from the measurement's stream
    (``protocol_streams(seed)[1]``, as Figs. 3-4), not adaptation episode 0's seed again."""
    import copy

    import scenarios.render
    from agents.adapt import protocol_streams
    from scenarios.scenario import EvalConfig
    seen, real = [], scenarios.render.rollout

    def spy(*args, **kw):
        seen.append(copy.deepcopy(args[4]))
        return real(*args, **kw)

    monkeypatch.setattr(scenarios.render, "rollout", spy)
    ckpt = str(trained / "checkpoint.pt")
    assert main(["render", ckpt, "--out", str(tmp_path), "--task-seed", "3", "--updates", "1",
                 "--episodes", "2"]) == 0
    want = protocol_streams(EvalConfig().seed)[1]
    assert len(seen) == 1 and seen[0].integers(2 ** 62) == want.integers(2 ** 62)

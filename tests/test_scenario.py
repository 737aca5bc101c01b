"""Scenario files: loading, presets, overrides, errors, task sets."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.learners import TrainConfig
from scenarios.scenario import (
    EvalConfig,
    RunConfig,
    ScenarioError,
    TasksConfig,
    dump_toml,
    load_scenario,
    packaged_scenarios,
    parse_override,
)
from tests._harness import timeout
from uavswarm import ConfigError, WorldConfig


def test_packaged_scenarios_all_load():
    names = packaged_scenarios()
    assert {"paper", "dense_traffic", "large_area", "varying_channel",
            "pursuing_intruders", "paper_fixed_intruders"} <= set(names)
    for n in names:
        s = load_scenario(n)
        assert s.name == n
        assert s.train_config("fomaml").algo == "fomaml"
        assert "quick" in s.presets


def test_paper_is_the_spec_defaults():
    s = load_scenario("paper")
    assert s.world == WorldConfig()
    assert s.train_config("fomaml") == TrainConfig()
    assert s.tasks == TasksConfig() == TasksConfig(n_train=100, n_validation=50, n_eval=200)
    assert s.eval == EvalConfig()
    assert s.run == RunConfig()
    assert s.run.validate_every == 100 and s.run.validation_updates == 20


def test_variants_differ_where_they_say():
    paper = load_scenario("paper").world
    dense = load_scenario("dense_traffic").world
    assert dense.intruders > paper.intruders and dense.intruder_step > paper.intruder_step
    assert load_scenario("large_area").world.area_size > paper.area_size
    assert load_scenario("pursuing_intruders").world.intruder_reward == "pursue"
    fixed, adapt = load_scenario("paper_fixed_intruders"), load_scenario("paper_adapt")
    assert fixed.world.intruder_paths == "per_task" and adapt.world.intruder_paths == "per_episode"
    assert fixed.world.replace(intruder_paths="per_episode") == adapt.world
    vc = load_scenario("varying_channel")
    assert vc.world.tx_power_range and vc.world.noise_power_range
    assert vc.world.path_loss_exponent_range and vc.world.altitude_range
    powers = {t.tx_power for t in vc.task_set("train", 5)}
    assert len(powers) == 5  # every task draws its own channel
    # paper_adapt: the paper's world and protocol sizes, its own training loss and meta-step,
    # and every adaptation with eq. (6) as written at 0.005
    pa, p = load_scenario("paper_adapt"), load_scenario("paper")
    assert pa.world == p.world and pa.tasks == p.tasks
    assert pa.eval.lr == pa.run.validation_lr == 0.005 and pa.eval.adapt_loss == "paper"
    assert pa.loss_config() == p.loss_config()
    tc = pa.train_config("fomaml")
    assert (tc.meta_gradient, tc.meta_steps, tc.loss.entropy_coef) == ("first+last", "per_task",
                                                                   10.0)
    assert (tc.meta_batch, tc.inner_updates, tc.episodes) == (20, 20, 20)


def test_preset_and_overrides_order():
    s = load_scenario("paper", ["train.iterations=7", "world.intruders=5"], preset="quick")
    assert s.run.iterations == 7  # --set wins over the preset
    assert s.tasks.n_train == 20  # from the preset
    assert s.world.intruders == 5 and s.preset == "quick"
    s = load_scenario("paper", ["reproduce.quick.train.iterations=3"], preset="quick")
    assert s.run.iterations == 3  # a --set into the preset is seen by it


@pytest.mark.parametrize("text,value", [
    ("world.intruders=5", 5), ("world.area_size=2.5", 2.5), ("eval.greedy=false", False),
    ("study.seeds=[1, 2]", [1, 2]), ("world.collision_check=endpoint", "endpoint"),
    ('world.collision_check="swept"', "swept")])
def test_override_values_are_toml_literals(text, value):
    assert parse_override(text)[1] == value


@pytest.mark.parametrize("overrides,words", [
    (["world.intruderz=5"], ["intruderz", "known keys", "intruders"]),
    (["train.bogus=1"], ["bogus", "[train]", "meta_batch", "iterations"]),
    (["tasks.n_tran=1"], ["n_tran", "n_train"]),
    (["nope.x=1"], ["[nope]", "world, tasks"]),
    (["world.intruders=five"], ["[world]", "intruders", "'five'"]),
    (["world.intruders=-1"], ["intruders", "-1"]),
    (["train.loss.gamma=2.0"], ["[train.loss]", "gamma", "2.0"]),
    (["train.loss.gama=0.5"], ["gama", "gamma", "entropy_coef"]),
    (["train.loss=0.5"], ["loss", "table", "0.5"]),
    (["train.gamma=0.5"], ["gamma", "[train.loss]", "train.loss.gamma", "0.5"]),
    (["tasks.n_eval=0"], ["n_eval", "0"]),
    (["study.collision_check=['sideways']"], ["collision_check", "sideways"]),
    (["train.algo='joint'"], ["--algo"]),
    (["world.intruders"], ["TABLE.KEY=VALUE"]),
    (["intruders=3"], ["TABLE.KEY=VALUE"]),
])
def test_bad_keys_and_values_name_themselves(overrides, words):
    with pytest.raises(ScenarioError) as e:
        load_scenario("paper", overrides)
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_unknown_scenario_and_preset():
    with pytest.raises(ScenarioError, match="packaged scenarios: .*paper"):
        load_scenario("no_such_scenario")
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario("/nonexistent/x.toml")
    with pytest.raises(ScenarioError, match="known presets: quick"):
        load_scenario("paper", preset="slow")


def test_files_extends_unknown_tables_bad_toml(tmp_path):
    child = tmp_path / "child.toml"
    child.write_text('extends = "paper"\nname = "child"\n[world]\nintruders = 4\n')
    s = load_scenario(child)
    assert s.world.intruders == 4 and s.world.horizon == 50 and s.name == "child"
    grand = tmp_path / "grand.toml"
    grand.write_text('extends = "child.toml"\n[tasks]\nn_train = 7\n')
    s = load_scenario(str(grand))
    assert s.world.intruders == 4 and s.tasks.n_train == 7
    assert s.name == "grand"  # its own file's name, not the parent's "child"
    (tmp_path / "a.toml").write_text('extends = "b.toml"\n')
    (tmp_path / "b.toml").write_text('extends = "a.toml"\n')
    with pytest.raises(ScenarioError, match="cycle"):
        load_scenario(tmp_path / "a.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[world\nintruders = 3\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)
    odd = tmp_path / "odd.toml"
    odd.write_text("[wrld]\nintruders = 3\n")
    with pytest.raises(ScenarioError, match=r"wrld.*known keys.*world"):
        load_scenario(odd)
    top = tmp_path / "top.toml"
    top.write_text("world = 3\n")
    with pytest.raises(ScenarioError, match="must be a table"):
        load_scenario(top)


def test_a_file_that_is_not_utf8_is_named_with_its_line(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(b'name = "x"\n[world]\nintruders = 3  # caf\xe9\n')
    with pytest.raises(ScenarioError, match=r"^scenario .*latin1\.toml is not UTF-8 text: "
                                            r"byte 0xe9 on line 3$"):
        load_scenario(bad)
    child = tmp_path / "child.toml"
    child.write_text('extends = "latin1.toml"\n')
    with pytest.raises(ScenarioError, match=r"latin1\.toml is not UTF-8"):
        load_scenario(child)  # the file at fault, not the one that was asked for
    with pytest.raises(ConfigError, match=r"latin1\.toml is not UTF-8 text"):
        WorldConfig.from_toml(bad)


@pytest.mark.parametrize("name", ["/elsewhere/x", "../../x", "..", "a/b", "a\\b", ".hidden",
                                  "", "x..y", "-x", "a b", "x" * 101])
def test_a_name_that_is_no_safe_folder_is_refused(name, tmp_path):
    # the name is the default run folder runs/<name>/<algo>: it must stay inside runs/
    path = tmp_path / "s.toml"
    path.write_text(dump_toml({"extends": "paper", "name": name}))
    with pytest.raises(ScenarioError, match="name must be letters, digits") as e:
        load_scenario(path)
    assert repr(name) in str(e.value)


def test_safe_names_and_names_from_file_names(tmp_path):
    for name in ("paper_v2", "dense-traffic.1", "A", "x" * 100):
        path = tmp_path / "s.toml"
        path.write_text(dump_toml({"extends": "paper", "name": name}))
        assert load_scenario(path).name == name
    # without a name the file's name is used, made safe
    for stem, name in (("my scenario", "my_scenario"), ("..x", "x"), ("a..b", "a__b"),
                       (".hidden", "hidden"), ("ünï", "n_"), ("--", "scenario")):
        path = tmp_path / f"{stem}.toml"
        path.write_text("[world]\nintruders = 2\n")
        assert load_scenario(path).name == name


def test_train_without_out_stays_inside_runs(tmp_path, monkeypatch, capsys):
    from scenarios.cli import main
    monkeypatch.chdir(tmp_path)
    (tmp_path / "evil.toml").write_text('extends = "paper"\nname = "../../x"\n')
    assert main(["train", "evil.toml", "--algo", "fomaml", "--quiet"]) == 2
    assert "name must be letters" in capsys.readouterr().err
    assert os.listdir(tmp_path) == ["evil.toml"]


@pytest.mark.parametrize("name", ["paper", "paper_adapt", "varying_channel"])
def test_dump_roundtrip(tmp_path, name):
    """What ``uavswarm train`` writes as ``scenario.toml`` loads back to the same scenario."""
    s = load_scenario(name, ["world.intruders=2", "train.loss.entropy_coef=5"], preset="quick")
    path = tmp_path / "s.toml"
    path.write_text(dump_toml(s.to_dict()))
    again = load_scenario(path)
    assert again == s.replace(source=str(path), presets={}, preset=None)
    assert again.to_dict() == s.to_dict()
    assert again.train_config("fomaml") == s.train_config("fomaml")
    assert again.train_config("fomaml").loss.entropy_coef == 5.0


def test_task_sets_are_reproducible_and_distinct():
    s = load_scenario("paper", preset="quick")
    a, b = s.task_sets(), s.task_sets()
    assert all(a[k] == b[k] for k in a)
    assert {k: len(v) for k, v in a.items()} == {"train": 20, "validation": 10, "eval": 30,
                                                 "figure": 2}
    assert a["train"][0] != a["validation"][0] != a["eval"][0]
    t1, t2 = a["figure"]
    assert t1.n_gns != t2.n_gns
    assert np.linalg.norm(t1.cluster_center - t2.cluster_center) >= 80 / 3
    assert s.task_set("eval", 40)[:30] == a["eval"]  # a larger set extends the smaller
    other = dataclasses.replace(s, tasks=dataclasses.replace(s.tasks, seed=1))
    assert other.task_sets()["train"][0] != a["train"][0]


def test_scenario_errors_are_caught_as_config_errors():
    # the CLI catches ConfigError for every bad input; a scenario's errors are among them and
    # name the table, the field and the value
    with pytest.raises(ConfigError, match="unknown scenario 'no_such_scenario'"):
        load_scenario("no_such_scenario")
    with pytest.raises(ConfigError, match=r"^scenario 'paper': \[world\] horizon must be >= 1, "
                                          "got 0$"):
        load_scenario("paper", ["world.horizon=0"])


def test_claims_mark_only_differences_beyond_the_confidence_intervals():
    from scenarios.reproduce import claims

    def row(key, reward, data, success, ci=1.0):
        return {"key": key, "reward": reward, "reward_ci": ci, "data_collected": data,
                "data_collected_ci": 0.01, "success_rate": success, "success_rate_ci": 0.01}

    table = [row("meta-DRL", 170.0, 2.1, 0.80), row("joint (no update)", 170.5, 1.1, 0.95),
             row("joint (adapt)", 140.0, 1.8, 0.80),
             row("joint knows centre (no update)", 175.0, 2.1, 0.9),
             row("vanilla", 0.0, 0.8, 0.2), row("scratch", 100.0, 1.0, 0.5)]
    marks = {text: mark for text, mark, _ in claims(table)}
    assert marks["meta-DRL earns more reward than joint learning without update"] == "≈"
    assert marks["meta-DRL collects more data than joint learning without update"] == "✓"
    assert marks["joint learning without update succeeds more often than meta-DRL"] == "✓"
    assert marks["adapting the joint model beats using it directly"] == "✗"
    assert marks["vanilla DRL is worse than meta-DRL"] == "✓"


def test_reading_a_scenario_imports_no_torch():
    code = ("import sys; from scenarios.scenario import load_scenario; "
            "s = load_scenario('paper_adapt'); s.train_config('pursuit'); s.loss_config(); "
            "assert 'torch' not in sys.modules, sorted(m for m in sys.modules if 'torch' in m)")
    root = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=root, timeout=timeout(600))
    assert r.returncode == 0, r.stderr


def test_train_config_accepts_every_algo_of_the_cli():
    from agents.config import ALGOS
    s = load_scenario("paper")
    assert "pursuit" in ALGOS and {"fomaml", "joint", "vanilla", "maml", "reptile"} <= set(ALGOS)
    assert [s.train_config(a).algo for a in ALGOS] == list(ALGOS)
    with pytest.raises(ConfigError, match="algo must be one of .*'pursuit'.*got 'ppo'"):
        s.train_config("ppo")


def test_adapt_loss_chooses_the_loss_of_every_adaptation():
    from agents.loss import LossConfig
    loss = ["train.loss.entropy_coef=5.0", "train.loss.baseline=true", "train.loss.gamma=0.99"]
    s = load_scenario("paper", overrides=loss)
    assert s.loss_config() == LossConfig(gamma=0.99, baseline=True, entropy_coef=5.0)
    p = load_scenario("paper", overrides=[*loss, 'eval.adapt_loss="paper"'])
    assert p.loss_config() == LossConfig()  # eq. (6) as written, whatever [train] says
    assert p.train_config("joint").loss.entropy_coef == 5.0  # training keeps its own loss
    with pytest.raises(ConfigError, match="adapt_loss.*'sometimes'"):
        load_scenario("paper", overrides=['eval.adapt_loss="sometimes"'])


def test_claims_test_paired_differences_when_rows_hold_per_task_values():
    """Same tasks for both rows: a small but consistent difference is beyond the paired
    interval though far inside the unpaired one; a difference of mixed signs is not."""
    from scenarios.reproduce import claims
    rng = np.random.default_rng(0)
    base = rng.normal(100.0, 40.0, 200)  # task-to-task spread dominates the unpaired CI

    def row(key, reward):
        return {"key": key, "reward": float(np.mean(reward)), "reward_ci": 5.6,
                "data_collected": 1.0, "data_collected_ci": 0.1, "success_rate": 0.9,
                "success_rate_ci": 0.05, "per_task": {"reward": list(reward)}}

    table = [row("meta-DRL", base + 3.0), row("joint (no update)", base),
             row("joint (adapt)", base + rng.normal(0.0, 10.0, 200)),
             row("joint knows centre (no update)", base), row("vanilla", base - 50.0)]
    got = {text: (mark, detail) for text, mark, detail in claims(table)}
    mark, detail = got["meta-DRL earns more reward than joint learning without update"]
    assert mark == "✓" and "paired" in detail and "+3.0 ± 0.0" in detail
    assert got["adapting the joint model beats using it directly"][0] == "≈"
    # without per-task values the same means fall back to the unpaired test: ≈ (3 < 7.9)
    for r in table:
        del r["per_task"]
    mark, detail = {t: (m, d) for t, m, d in claims(table)}[
        "meta-DRL earns more reward than joint learning without update"]
    assert mark == "≈" and "unpaired" in detail

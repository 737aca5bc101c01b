"""The avoidance scenario `paper_avoid`: its presets load and differ from the default design
only where they say; a preset that does not exist, and the names of the designs that became
presets, are one-line errors naming them; `uavswarm evaluate` of a checkpoint with a collision
head writes the head's calibration and plays the scenario's mask."""

import json

import pytest

from scenarios.cli import main
from scenarios.scenario import ScenarioError, load_scenario, read_raw
from tests._harness import FAST, TEST_THREADS, train_argv


def flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def test_presets_differ_only_where_they_say():
    presets = read_raw("paper_avoid")["reproduce"]
    assert {"relative", "ego", "cpa", "quick"} <= set(presets)
    base = flat(load_scenario("paper_avoid").to_dict())
    for name, table in presets.items():
        got = flat(load_scenario("paper_avoid", preset=name).to_dict())
        said = flat(table)
        differ = {k for k in base.keys() | got.keys() if base.get(k) != got.get(k)}
        assert differ <= set(said), (name, differ - set(said))
        assert all(got[k] == v for k, v in said.items()), name
        if name != "quick":  # a design preset changes the design, never a size
            assert differ and not any(k.startswith(("tasks.", "eval.")) for k in differ)


def test_the_designs():
    base = load_scenario("paper_avoid")
    tc = base.train_config("fomaml")
    assert base.world.sensed_frame == "ego" and base.world.intruders == 3
    assert (tc.collision_hidden, tc.collision_beta, tc.loss.collision_coef) == (64, 50.0, 1.0)
    assert tc.train_proximity_penalty == 20.0 and base.world.proximity_penalty == 0
    for name, frame in (("relative", "relative"), ("ego", "ego"), ("cpa", "ego_cpa")):
        scn = load_scenario("paper_avoid", preset=name)
        assert scn.world.sensed_frame == frame and scn.train_config("fomaml").collision_hidden == 0
    quick = load_scenario("paper_avoid", preset="quick")
    assert quick.train_config("fomaml").collision_hidden == 64 and quick.run.iterations == 100


def test_bad_presets_and_old_names_are_one_line_errors():
    with pytest.raises(ScenarioError, match=r"scenario 'paper_avoid' has no preset 'safest'; "
                                            r"known presets: cpa, ego, quick, relative"):
        load_scenario("paper_avoid", preset="safest")
    with pytest.raises(ScenarioError, match=r"unknown scenario 'paper_avoid_ego': its design is "
                                            r"now `paper_avoid --preset ego`"):
        load_scenario("paper_avoid_ego")
    with pytest.raises(ScenarioError, match=r"\[train\] collision_beta must be in \[0, 1e\+06\], "
                                            r"got -1.0"):
        load_scenario("paper_avoid", ["train.collision_beta=-1.0"])
    with pytest.raises(ScenarioError, match=r"\[train\] collision_hidden = 64 needs intruders "
                                            r"in the training world \(intruders = 0"):
        load_scenario("paper_avoid", ["world.intruders=0"])
    with pytest.raises(ScenarioError, match=r"\[eval\] collision_mask must be in \[0, 1\], "
                                            r"got 1.5"):
        load_scenario("paper_avoid", ["eval.collision_mask=1.5"])


HEAD = ["--set", "train.collision_hidden=8", "--set", "train.collision_beta=5.0",
        "--set", "train.loss.collision_coef=1.0"]


def test_evaluate_writes_the_heads_calibration_and_plays_the_mask(tmp_path):
    scn = tmp_path / "fast.toml"
    scn.write_text(FAST)
    run = tmp_path / "run"
    assert main(train_argv(scn, run, *HEAD)) == 0
    out = tmp_path / "eval"
    assert main(["evaluate", str(run / "checkpoint.pt"), "--out", str(out), "--quiet",
                 "--threads", str(TEST_THREADS), "--set", "eval.collision_mask=0.5"]) == 0
    doc = json.loads((out / "evaluate.json").read_text())
    assert doc["settings"]["collision_mask"] == 0.5
    cal = json.loads((out / "calibration.json").read_text())
    assert cal["label"] == "collision" and cal["episodes"] == "sampled"
    assert 0 <= cal["ece"] <= 1 and 0 <= cal["brier"] <= 1
    assert doc["calibration"] == {"ece": cal["ece"], "brier": cal["brier"], "label": "collision"}
    assert (out / "reliability.png").stat().st_size > 0
    plain = tmp_path / "plain"  # a checkpoint without a head: no calibration, no mask
    assert main(train_argv(scn, plain)) == 0
    assert main(["evaluate", str(plain / "checkpoint.pt"), "--out", str(tmp_path / "pe"),
                 "--quiet", "--threads", str(TEST_THREADS),
                 "--set", "eval.collision_mask=0.5"]) == 0
    doc = json.loads((tmp_path / "pe" / "evaluate.json").read_text())
    assert "collision_mask" not in doc["settings"] and "calibration" not in doc
    assert not (tmp_path / "pe" / "calibration.json").exists()

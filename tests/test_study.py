"""The collision study (``scenarios.study``): the built-in collectors as baselines in one table,
the blind sensing range, and collisions per encounter."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from scenarios.scenario import ScenarioError, load_scenario
from scenarios.study import COLUMNS, per_encounter, run_study

SMALL = ["study.intruders=[0, 8]", "study.intruder_step=[5.0]",
         "study.sensing_range=[0.0, 10.0, 20.0]", "study.collision_check=['swept']",
         "study.intruder_policy=['random_walk']", "study.seeds=[0, 1]", "study.tasks=6",
         "study.episodes=8", "study.collector='straight'",
         "study.baselines=['straight', 'avoider', 'oracle']", "world.intruders=8"]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    rows = run_study(load_scenario("paper", SMALL), out, log=lambda *a: None)
    return out, rows


def cell(rows, factor, value, collector):
    (r,) = [r for r in rows if (r["factor"], r["value"], r["collector"])
            == (factor, value, collector)]
    return r


def test_every_cell_has_a_row_per_collector(study):
    out, rows = study
    assert len(rows) == 3 * (2 + 1 + 3 + 1 + 1)  # straight is not repeated as a baseline
    for f, v in {(r["factor"], r["value"]) for r in rows}:
        assert [r["collector"] for r in rows if (r["factor"], r["value"]) == (f, v)] \
            == ["straight", "avoider", "oracle"]
    with open(out / "study.csv") as fh:
        table = list(csv.DictReader(fh))
    assert tuple(table[0]) == COLUMNS and len(table) == len(rows)
    md = (out / "study.md").read_text()
    assert "collisions per encounter (%)" in md and "collector avoider" in md
    assert (out / "study.png").stat().st_size > 1000
    assert all(r["n"] == 12 for r in rows)  # 6 tasks × 2 seeds


def test_blind_and_sensing_collectors(study):
    _, rows = study
    straight = [cell(rows, "sensing_range", v, "straight") for v in (0.0, 10.0, 20.0)]
    avoider = [cell(rows, "sensing_range", v, "avoider") for v in (0.0, 10.0, 20.0)]
    # blind (0 m): no encounter, no collisions per encounter, and the avoider flies straight
    for r in (straight[0], avoider[0]):
        assert r["encounters"] == 0 and math.isnan(r["collisions_per_encounter"])
    assert avoider[0]["collision_rate"] == straight[0]["collision_rate"] > 0.1
    # the straight flight senses more with range but does not use it
    assert straight[0]["collision_rate"] == straight[1]["collision_rate"] \
        == straight[2]["collision_rate"]
    assert straight[1]["encounters"] < straight[2]["encounters"]
    # the avoider does: fewer collisions with range, and fewer per encounter than straight
    assert avoider[2]["collision_rate"] < avoider[1]["collision_rate"] \
        < avoider[0]["collision_rate"]
    for s, a in zip(straight[1:], avoider[1:]):
        assert a["collisions_per_encounter"] < s["collisions_per_encounter"]
    # blind, every collision is unsensed; the sensed ones are the rest, and the avoider
    # avoids what it senses far better than the straight flight
    for r in (straight[0], avoider[0]):
        assert r["unsensed_collision_rate"] == r["collision_rate"]
        assert math.isnan(r["sensed_collisions_per_encounter"])
    for s, a in zip(straight[1:], avoider[1:]):
        for r in (s, a):
            assert 0 <= r["unsensed_collision_rate"] <= r["collision_rate"]
        assert a["sensed_collisions_per_encounter"] < s["sensed_collisions_per_encounter"]
    # at 20 m nothing that can hit within a slot (≤ 5 + 10 + 1 m away) is out of range
    assert straight[2]["unsensed_collision_rate"] == avoider[2]["unsensed_collision_rate"] == 0
    # without intruders nothing collides or is encountered
    for name in ("straight", "avoider", "oracle"):
        r = cell(rows, "intruders", 0, name)
        assert r["collision_rate"] == 0 and r["encounters"] == 0
    # the privileged oracle collects more than the straight flight
    assert cell(rows, "intruders", 0, "oracle")["data_collected"] \
        > cell(rows, "intruders", 0, "straight")["data_collected"] + 0.5


def test_collisions_per_encounter_by_hand():
    per_task = {"cause_collision": np.array([0.5, 0.0, 0.25, 0.1]),
                "encounters": np.array([2.0, 3.0, 0.0, 0.5])}
    np.testing.assert_allclose(per_encounter(per_task), [0.25, 0.0, np.nan, 0.2])


def test_study_settings_are_checked():
    with pytest.raises(ScenarioError, match="baselines.*'nope'"):
        load_scenario("paper", ["study.baselines=['nope']"])
    with pytest.raises(ScenarioError, match="sensing_range.*-1"):
        load_scenario("paper", ["study.sensing_range=[-1.0]"])
    assert load_scenario("paper", ["world.sensing_range=0.0"]).world.sensing_range == 0.0

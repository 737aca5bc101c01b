"""``uavswarm sweep`` of a several-collector scenario (``two_collectors``): its cells'
``table.csv`` rows (a team row and a row per collector for every method) gathered across seeds,
without Ray (the cells executed here, as a trial runs them); and the sweep that cannot gather
its cells' results (``pursuing_intruders_meta``) refused up front, naming the scenario."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from agents.adapt import ci95
from scenarios import sweep
from scenarios.cli import build_parser, main, parse_cell
from scenarios.sweep_cells import cell_config, execute_cell
from scenarios.sweep_results import table2_rows

TINY = [f"--set={kv}" for kv in (
    "train.iterations=2", "train.checkpoint_every=2", "train.validate_every=2",
    "train.meta_batch=2", "train.inner_updates=2", "train.episodes=2",
    "train.validation_updates=1", "train.validation_episodes=2", "tasks.n_train=4",
    "tasks.n_validation=2", "tasks.n_eval=3", "eval.updates=1", "eval.episodes=2",
    "eval.eval_episodes=2", "world.horizon=12")]
"""``two_collectors --preset quick`` made tiny: a cell takes a few seconds."""


def _spec(out, scenario, *argv):
    args = build_parser().parse_args(["sweep", scenario, "--out", str(out), *argv])
    return sweep.spec_from_args(args)


def test_a_two_collector_sweep_gathers_its_table_across_seeds(tmp_path, monkeypatch):
    import torch
    monkeypatch.setattr(torch, "set_num_threads", lambda n: None)  # leave the test process be
    spec = _spec(tmp_path, "two_collectors", "--seeds", "0-1", "--preset", "quick", *TINY)
    sweep.check_spec(spec, parse_cell)
    for c in spec.cells():
        assert execute_cell(cell_config(spec, c, 1), main)["status"] == "done"
    assert sweep.finish(spec, spec.cells(), {}, 1.0, None, [], lambda s: None) == 0
    with open(tmp_path / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    keys = [r["key"] for r in rows]
    agents = ("team", "datacollector_0", "datacollector_1")
    methods = ("agents", "agents (no update)", "fomaml", "joint", "single", "mappo",
               "mappo (no update)", "ippo", "ippo (no update)")
    assert keys == [f"{m}/{a}" for m in methods for a in agents[:2 if m == "single" else 3]]
    assert all(r["n_seeds"] == "2" and r["seeds"] == "0 1" for r in rows)
    per_seed = [next(r for r in table2_rows(tmp_path / "cells" / c.id) if r["key"] ==
                     "agents/team") for c in spec.cells()]
    team = rows[0]
    assert team["method"].endswith(": team")
    for m in ("data_collected", "reward"):
        vals = np.array([r[m] for r in per_seed])
        assert float(team[m]) == pytest.approx(vals.mean())
        assert float(team[m + "_ci"]) == pytest.approx(ci95(vals))
    table = [r for r in csv.DictReader(open(tmp_path / "cells" / "s0" / "table.csv"))]
    assert float(per_seed[0]["data_collected"]) == pytest.approx(
        float(table[0]["data_collected"]))  # the cell's own table.csv row
    md = (tmp_path / "sweep.md").read_text()
    assert "Several collectors across seeds" in md and "Table II across seeds" not in md
    assert not (tmp_path / "sweep_claims.csv").exists()
    assert (tmp_path / "sweep_table2.png").stat().st_size > 0
    doc = json.loads((tmp_path / "cells" / "s0" / "report.json").read_text())
    assert "table" in doc and "table2" not in doc


def test_a_sweep_that_cannot_gather_is_refused_naming_the_scenario(tmp_path):
    spec = _spec(tmp_path, "pursuing_intruders_meta", "--seeds", "0-1")
    with pytest.raises(sweep.SweepError, match="'pursuing_intruders_meta'.*per seed"):
        sweep.check_spec(spec, parse_cell)
    (tmp_path / "report.json").write_text(json.dumps({"scenario": "x"}))
    with pytest.raises(KeyError, match="neither Table II"):
        table2_rows(tmp_path)


def test_a_two_collector_train_sweep_gives_team_and_collector_rows_with_endings(tmp_path,
                                                                                monkeypatch):
    import torch
    monkeypatch.setattr(torch, "set_num_threads", lambda n: None)
    spec = _spec(tmp_path, "two_collectors", "--seeds", "0-1", "--preset", "quick",
                 "--command", "train", "--algo", "agents", *TINY)
    sweep.check_spec(spec, parse_cell)
    for c in spec.cells():
        assert execute_cell(cell_config(spec, c, 1), main)["status"] == "done"
    assert sweep.finish(spec, spec.cells(), {}, 1.0, None, [], lambda s: None) == 0
    rows = list(csv.DictReader(open(tmp_path / "sweep.csv")))
    assert [r["key"] for r in rows] == ["agents/team", "agents/datacollector_0",
                                        "agents/datacollector_1"]
    seeds = list(csv.DictReader(open(tmp_path / "sweep_seeds.csv")))
    for c in spec.cells():
        doc = json.loads((tmp_path / "cells" / c.id / "evaluate" / "evaluate.json").read_text())
        per = doc["per_agent"]
        mine = {r["key"]: r for r in seeds if r["cell"] == c.id}
        # team data: the collectors' data summed per task, then the mean over tasks
        team = np.add(per["datacollector_0"]["data_collected"],
                      per["datacollector_1"]["data_collected"]).mean()
        assert float(mine["agents/team"]["data_collected"]) == pytest.approx(team)
        assert float(mine["agents/team"]["success_rate"]) == pytest.approx(
            doc["summary"]["success_rate"])
        counts = {e: sum(np.sum(per[a][f"cause_{e}"]) for a in per)
                  for e in ("goal", "collision_collector", "collision_intruder", "lost",
                            "deadline")}
        n = sum(counts.values())
        assert n == 3 * 2 * 2  # every collector-episode ends one way: 3 tasks x 2 x 2 episodes
        assert float(mine["agents/team"]["lost_rate"]) == pytest.approx(counts["lost"] / n)
        assert float(mine["agents/team"]["collector_collision_rate"]) == pytest.approx(
            counts["collision_collector"] / n)
        one = per["datacollector_1"]
        n1 = sum(np.sum(one[f"cause_{e}"]) for e in counts)
        assert float(mine["agents/datacollector_1"]["intruder_collision_rate"]) == \
            pytest.approx(np.sum(one["cause_collision_intruder"]) / n1)
    md = (tmp_path / "sweep.md").read_text()
    assert "Several collectors across seeds" in md and "lost (%)" in md

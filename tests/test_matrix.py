"""``uavswarm matrix``: collectors (rows, several members) × intruder policies (columns:
scripted names, checkpoints, import paths) × one factor, on the same tasks; the paired
differences against the baseline column; the table's errors."""

import csv

import numpy as np
import pytest

from agents.checkpoint import save_checkpoint
from agents.policy import PolicySpec, init_params
from scenarios.cli import main
from scenarios.reproduce_intruder_meta import REPO_ROOT
from scenarios.scenario import ScenarioError, load_scenario
from scenarios.sections import parse_matrix
from tests._harness import TEST_THREADS
from uavswarm import ConfigError, WorldConfig

FOMAML = REPO_ROOT / "docs/results/paper_adapt/fomaml/checkpoint.pt"
JOINT = REPO_ROOT / "docs/results/paper_adapt/joint/checkpoint.pt"


def write(tmp_path, intruder_ckpt: str, extra: str = "") -> str:
    path = tmp_path / "m.toml"
    path.write_text(f'''extends = "pursuing_intruders"
name = "m"
[world]
horizon = 12
[matrix]
factor = "sensing_range"
values = [5.0, 15.0]
tasks = 3
episodes = 2
seeds = [0, 1]
{extra}
[matrix.collectors]
"learned" = ["{FOMAML}", "{JOINT}"]
"straight" = ["straight"]
[matrix.intruder_policies]
"random walk" = ["random_walk"]
"pursuer" = ["pursuer"]
"learned" = ["{intruder_ckpt}", "{intruder_ckpt}"]
''')
    return str(path)


def intruder_checkpoint(tmp_path) -> str:
    cfg = WorldConfig(intruders=4, intruder_step=7.0, sensing_range=15.0)
    spec = PolicySpec.for_intruder(cfg)
    path = tmp_path / "intruders.pt"
    save_checkpoint(path, spec=spec, cfg=cfg, params=init_params(spec, 1, seed=0))
    return str(path)


def test_matrix_plays_every_cell_pairs_against_the_baseline_and_draws(tmp_path):
    out = tmp_path / "out"
    assert main(["matrix", write(tmp_path, intruder_checkpoint(tmp_path)), "--out", str(out),
                 "--quiet", "--threads", str(TEST_THREADS)]) == 0
    rows = list(csv.DictReader(open(out / "matrix.csv")))
    assert len(rows) == 2 * 3 * 2 * 3  # rows x columns x values x metrics
    cell = {(r["collector"], r["intruders"], r["value"], r["metric"]): r for r in rows}
    learned = cell[("learned", "learned", "15.0", "collision_rate")]
    assert learned["n"] == str(2 * 2 * 3 * 2) and learned["members"] == "2x2"
    assert learned["seed_ci"] != "" and learned["diff"] != ""
    assert cell[("straight", "random walk", "5.0", "collision_rate")]["diff"] == ""
    # the pursuer's paired difference is its mean less the random walk's (same samples)
    p, w = (cell[("straight", c, "15.0", "data_collected")] for c in ("pursuer", "random walk"))
    np.testing.assert_allclose(float(p["diff"]), float(p["mean"]) - float(w["mean"]), atol=1e-9)
    md = (out / "matrix.md").read_text()
    assert "## Collision rate (%)" in md and "| learned | 15.0 |" in md
    assert (out / "matrix.png").stat().st_size > 1000


@pytest.mark.parametrize("table, match", [
    ({}, "has no \\[matrix\\] table"),
    ({"factor": "speed", "values": [1]}, "factor must be one of"),
    ({"factor": "intruders", "values": [-1], "collectors": {"a": ["straight"]},
      "intruder_policies": {"random walk": ["random_walk"]}}, "intruders = -1"),
    ({"factor": "intruders", "values": [2], "collectors": {"a": []},
      "intruder_policies": {"random walk": ["random_walk"]}}, "a list of entries"),
    ({"factor": "intruders", "values": [2], "collectors": {"a": ["straight"]},
      "intruder_policies": {"walk": ["random_walk"]}}, "baseline = 'random walk' is not a column"),
    ({"factor": "intruders", "values": [2], "tasks": 0}, "tasks must be a positive integer"),
    ({"factor": "intruders", "values": [2], "colour": 1}, "unknown key"),
])
def test_matrix_table_errors_are_named(table, match):
    with pytest.raises(ConfigError, match=match):
        parse_matrix(table)


def test_a_misfit_member_is_one_line(tmp_path, capsys):
    scn = write(tmp_path, str(FOMAML))  # a collector's checkpoint as an intruder policy
    assert main(["matrix", scn, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "is a collector's checkpoint" in capsys.readouterr().err
    with pytest.raises(ScenarioError, match=r"\[matrix\] unknown key"):
        load_scenario(write(tmp_path, "x.pt", "colour = 1"))


def test_the_old_table_name_is_refused_naming_the_new_one(tmp_path, capsys):
    """``[matrix.intruders]`` (the intruder policies' table under the count's word) is refused
    in a scenario file with one line naming ``[matrix.intruder_policies]``."""
    path = tmp_path / "m.toml"
    path.write_text(open(write(tmp_path, "x.pt")).read().replace(
        "[matrix.intruder_policies]", "[matrix.intruders]"))
    assert main(["matrix", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert "[matrix.intruders] is now called [matrix.intruder_policies]" in err
    with pytest.raises(ScenarioError, match=r"now called \[matrix\.intruder_policies\]"):
        load_scenario(str(path))
    assert not (tmp_path / "o").exists()


def test_a_stored_scenario_with_the_old_table_name_still_loads(tmp_path):
    """A checkpoint's stored scenario keeps the table name it was written with: it reads under
    ``intruder_policies`` (``scenarios.scenario.upgrade_stored``)."""
    from scenarios.checkpoints import checkpoint_scenario
    scn = load_scenario(write(tmp_path, intruder_checkpoint(tmp_path)))
    stored = scn.to_dict()
    stored["matrix"]["intruders"] = stored["matrix"].pop("intruder_policies")
    cfg = WorldConfig(horizon=12)
    spec = PolicySpec.for_collector(cfg)
    path = tmp_path / "old.pt"
    save_checkpoint(path, spec=spec, cfg=cfg, params=init_params(spec, 1, seed=0),
                    scenario=stored)
    back = checkpoint_scenario(path, None, [], None)
    assert parse_matrix(back.matrix).intruder_policies == parse_matrix(scn.matrix).intruder_policies
    assert list(parse_matrix(back.matrix).intruder_policies) == ["random walk", "pursuer",
                                                                 "learned"]

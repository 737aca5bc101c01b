"""Several collectors: collisions between collectors counted apart from those with intruders
(core, rollout, Table II), per-group checkpoints loaded by ``uavswarm evaluate``/``adapt``,
the ``two_collectors``/``four_collectors`` scenarios and their ``reproduce`` comparison."""

import csv
import json

import numpy as np
import pytest
import torch

from agents.adapt import evaluate
from agents.policy import PolicySpec, init_params
from agents.rollout import rollout
from scenarios.adapt import adapt_checkpoint
from scenarios.checkpoints import load_for
from scenarios.evaluate import evaluate_checkpoint
from scenarios.reproduce_collectors import (
    METHODS,
    NO_UPDATE,
    NO_UPDATE_SUFFIX,
    reproduce_collectors,
    variants,
)
from scenarios.scenario import load_scenario
from scenarios.train import train
from uavswarm import ConfigError, Core, TaskSampler, WorldConfig

STRAIGHT = 2  # the middle of the 5 turns: no turn


def one_step(cfg, collectors, headings, intruders=None, intruder_actions=None):
    core = Core(cfg, 1)
    core.reset(TaskSampler(cfg).sample(1, seed=0), seed=0,
               collector_positions=np.array([collectors], float),
               collector_headings=np.array([headings], float),
               intruder_positions=None if intruders is None else np.array([intruders], float),
               intruder_actions=None if intruder_actions is None else
               np.array([intruder_actions]))
    ia = None if intruder_actions is None else np.array([intruder_actions])
    core.step(np.full((1, cfg.collectors), STRAIGHT), ia)
    return core.cause[0], core.collided_with_collector[0]


def test_a_collision_between_collectors_is_flagged_apart():
    cfg = WorldConfig(collectors=3, intruders=1)
    far = [70.0, 10.0]
    # collectors 0 and 1 fly head-on and meet mid-slot; collector 2 and the intruder are far
    cause, flag = one_step(cfg, [[10, 40], [20, 40], [40, 70]], [0, np.pi, 0], [far], [2])
    assert list(cause) == [2, 2, 0] and list(flag) == [True, True, False]
    # collector 0 crosses the intruder only: a collision, not with a collector
    cause, flag = one_step(cfg, [[10, 40], [40, 10], [40, 70]], [0, 0, 0], [[15, 40]], [4])
    assert list(cause) == [2, 0, 0] and list(flag) == [False, False, False]
    # the intruder and collector 1 in the same slot: counted with the collectors
    cause, flag = one_step(cfg, [[10, 40], [20, 40], [40, 70]], [0, np.pi, 0], [[15, 40]], [4])
    assert cause[0] == 2 and flag[0]


def test_the_flag_is_reset_with_the_row_and_endpoint_checks_alike():
    cfg = WorldConfig(collectors=2, intruders=0, collision_check="endpoint")
    core = Core(cfg, 1)
    tasks = TaskSampler(cfg).sample(1, seed=0)
    core.reset(tasks, seed=0, collector_positions=np.array([[[10, 40], [30, 40]]], float),
               collector_headings=np.array([[0, np.pi]]))
    core.step(np.full((1, 2), STRAIGHT))  # both end at (20, 40)
    assert core.collided_with_collector.all() and (core.cause == 2).all()
    core.reset(tasks, seed=0)
    assert not core.collided_with_collector.any()


def test_the_flag_is_cleared_by_an_autoreset():
    cfg = WorldConfig(collectors=2, intruders=0, collision_check="endpoint")
    core = Core(cfg, 2)
    core.reset(TaskSampler(cfg).sample(2, seed=0), seed=0,
               collector_positions=np.array([[[10, 40], [30, 40]], [[10, 40], [30, 70]]], float),
               collector_headings=np.array([[0, np.pi], [0, np.pi]]))
    res = core.step(np.full((2, 2), STRAIGHT), autoreset=True)
    assert list(res.done) == [True, False]  # row 0's collectors collided and start again
    assert not core.collided_with_collector.any() and (core.cause == 0).all()


def test_evaluate_splits_the_collisions_per_collector():
    cfg = WorldConfig(collectors=2, intruders=3, collector_spacing=0.5, horizon=10)
    tasks = TaskSampler(cfg).sample(3, seed=0)
    phi = init_params(PolicySpec.for_collector(cfg, (8, 6)), 1, seed=0)
    batch = rollout(cfg, tasks, phi, 4, 0)
    assert batch.collector_collision.shape == (3, 8)
    assert batch.subset(rows=slice(0, None, 2)).collector_collision.shape == (3, 4)
    res = evaluate(cfg, tasks, phi, updates=1, episodes=2, eval_episodes=4)
    s = res.summary()
    for p in ("", "datacollector_0_", "datacollector_1_"):
        assert s[p + "cause_collision_collector"] + s[p + "cause_collision_intruder"] == \
            s[p + "cause_collision"]
    # 0.5 m apart (< 2 r_u) and flying the same first move: every collector hits the other
    assert s["cause_collision_collector"] == s["cause_collision"] == 24
    one = evaluate(cfg.replace(collectors=1), tasks, phi, updates=0, eval_episodes=2)
    assert "cause_collision_collector" not in one.per_task  # one collector: no such key


TINY = ["tasks.n_train=4", "tasks.n_validation=2", "tasks.n_eval=3", "train.meta_batch=2",
        "train.inner_updates=2", "train.episodes=2", "train.hidden=[8, 6]",
        "train.validate_every=2", "train.validation_updates=1", "train.validation_episodes=2",
        "train.checkpoint_every=2", "eval.updates=1", "eval.episodes=2", "eval.eval_episodes=2",
        "world.horizon=12", "train.ppo_envs=8", "train.ppo_steps=12", "train.ppo_epochs=1",
        "train.ppo_minibatch=48"]


def scenario(name="two_collectors", *extra):
    return load_scenario(name, TINY + list(extra))


@pytest.fixture(scope="module")
def agents_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("agents")
    scn = scenario()
    train(scn, "agents", out, iterations=2, progress=False, log=lambda *a: None)
    return scn, out


def test_evaluate_and_adapt_load_every_groups_checkpoint(agents_run, tmp_path):
    from agents.checkpoint import load_checkpoint
    scn, out = agents_run
    ld = load_for(out / "checkpoint.pt", scn)
    other = load_checkpoint(out / "agent_datacollector_1.pt").params
    assert ld.agents[0] is ld.phi and all(torch.equal(ld.agents[1][n], other[n]) for n in other)
    assert not all(torch.equal(ld.phi[n], other[n]) for n in other)
    lines = []
    row = evaluate_checkpoint(out / "checkpoint.pt", scn, tmp_path, updates=None, n_tasks=None,
                              lr=None, episodes=None, eval_episodes=None, seed=None,
                              greedy=None, log=lines.append)
    with open(tmp_path / "evaluate.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["method"] for r in rows] == [row["method"], f"{row['method']}: datacollector_0",
                                           f"{row['method']}: datacollector_1"]
    assert "cause_collision_collector" in rows[0] and "with collectors" in lines[-2]
    doc = json.loads((tmp_path / "evaluate.json").read_text())
    assert set(doc["per_agent"]) == {"datacollector_0", "datacollector_1"}
    assert len(doc["groups"]) == 2
    adapt_checkpoint(out / "checkpoint.pt", scn, tmp_path / "a", updates=1, n_tasks=2, lr=None,
                     episodes=2, seed=0, log=lambda *a: None)
    assert (tmp_path / "a" / "adapted.pt").is_file()
    assert (tmp_path / "a" / "adapted_agent_datacollector_1.pt").is_file()
    # the adapted files are read back as a per-agent run: each collector its own adapted φ
    back = load_for(tmp_path / "a" / "adapted.pt", scn)
    mine = load_checkpoint(tmp_path / "a" / "adapted_agent_datacollector_1.pt").params
    assert len(back.groups) == 2 and all(torch.equal(back.agents[1][n], mine[n][:1])
                                         for n in mine)
    assert not all(torch.equal(back.agents[1][n], other[n]) for n in other)


def test_group_files_of_another_iteration_are_refused(agents_run, tmp_path):
    import shutil

    from agents.checkpoint import load_checkpoint, save_checkpoint
    scn, out = agents_run
    run = tmp_path / "run"
    shutil.copytree(out, run)
    f = run / "agent_datacollector_1.pt"
    ck = load_checkpoint(f)
    save_checkpoint(f, spec=ck.spec, cfg=ck.cfg, params=ck.params, learner_state=ck.learner_state,
                    scenario=ck.scenario, meta={**ck.meta, "iteration": 1})
    with pytest.raises(ConfigError, match=r"agent_datacollector_1.pt is of iteration 1, .*"
                                          r"checkpoint.pt of iteration 2"):
        load_for(run / "checkpoint.pt", scn)


def test_a_groups_checkpoint_is_refused_in_a_world_of_other_collectors(agents_run):
    scn, out = agents_run
    with pytest.raises(ConfigError, match=r"per-agent groups for collectors \[0, 1\]; the "
                                          r"scenario's world has 4 collector"):
        load_for(out / "checkpoint.pt", scenario("four_collectors"))


def test_scenarios_and_their_variants():
    two, four = scenario(), scenario("four_collectors")
    assert (two.world.collectors, four.world.collectors) == (2, 4)
    assert two.world.collector_spacing == four.world.collector_spacing == 3.0
    # every start flying the straight diagonal ends in the final area (the spacing's reason)
    cfg = four.world.replace(intruders=0, horizon=50)
    core = Core(cfg, 1)
    core.reset(TaskSampler(cfg).sample(1, seed=0), seed=0)
    for _ in range(12):
        core.step(np.full((1, 4), STRAIGHT))
    assert core.success.all()
    v = variants(two.replace(agents={}))
    assert set(v) == set(METHODS) and v["agents"][0].agent_groups()[1]["indices"] == [1]
    assert v["single"][0].world.collectors == 1 and v["single"][0].agents == {}


def test_reproduce_with_several_collectors_writes_the_comparison(tmp_path):
    scn = scenario("two_collectors", "train.iterations=2")
    doc = reproduce_collectors(scn, tmp_path, progress=False, log=lambda *a: None)
    rows = list(csv.DictReader(open(tmp_path / "table.csv")))
    labels = [m + s for k, m in METHODS.items()
              for s in (("", NO_UPDATE_SUFFIX) if k in NO_UPDATE else ("",))]
    assert [(r["method"], r["agent"]) for r in rows if r["agent"] == "team"] == \
        [(m, "team") for m in labels]
    assert len(rows) == 3 * (len(labels) - 1) + 2  # team + 2 collectors each; single: 1
    from agents.checkpoint import load_checkpoint
    steps = load_checkpoint(tmp_path / "agents" / "checkpoint.pt").learner_state["env_steps"]
    for key in ("mappo", "ippo"):  # the same budget of row-slots, in whole PPO iterations
        ck = load_checkpoint(tmp_path / key / "checkpoint.pt")
        assert steps <= ck.learner_state["env_steps"] < steps + 8 * 12
    for key in METHODS:
        team = [r for r in doc["table"] if r["method"] == METHODS[key]]
        assert team[0]["data_collected"] == pytest.approx(sum(r["data_collected"]
                                                              for r in team[1:]))
    md = (tmp_path / "report.md").read_text()
    assert "hit collector" in md and (tmp_path / "fig_trajectories.png").stat().st_size > 1000


def test_the_study_refuses_a_per_agent_run(agents_run, tmp_path):
    """The study plays one policy for every collector: a run whose collectors have their own
    φ is refused by name instead of playing its first group's φ for all of them."""
    from scenarios.study import run_study
    scn, out = agents_run
    with pytest.raises(ConfigError, match=r"checkpoint.pt is a per-agent run with 2 collector "
                                          r"groups; .*uavswarm evaluate"):
        run_study(scn, tmp_path / "s", checkpoint=str(out / "checkpoint.pt"), log=lambda *a: None)
    assert not (tmp_path / "s" / "study.csv").exists()

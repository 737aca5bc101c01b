"""Per-agent learners (``--algo agents``, ``agents.learners.groups``) and the ``[agents]`` table:
decentralisation (actions, gradients, updates from one's own rows only), the one-group case
equal to today's learners, per-group checkpoints, and every ``[agents]`` error."""

import numpy as np
import pytest
import torch

from agents.adapt import adapt, evaluate
from agents.checkpoint import load_checkpoint, save_checkpoint
from agents.learners import FOMAML, GroupLearners, TrainConfig, make_learner
from agents.learners.base import drive
from agents.loss import reinforce_loss
from agents.policy import PolicySpec, init_params, leaf
from agents.rollout import _collector_actions, rollout
from scenarios.scenario import Scenario, ScenarioError, load_scenario
from scenarios.sections import parse_agents
from uavswarm import ConfigError, TaskSampler, WorldConfig

CFG = WorldConfig(horizon=15, collectors=2, intruders=2, intruder_reward="pursue")
TASKS = TaskSampler(CFG).sample(6, seed=0)
TINY = dict(meta_batch=3, inner_updates=3, episodes=4, hidden=(8, 6), seed=3)


def group(name, algo, role, *idx):
    return {"name": name, "algo": algo, "role": role, "indices": list(idx)}


TWO = [group("datacollector_0", "fomaml", "collector", 0), group("datacollector_1", "reptile",
                                                            "collector", 1),
       group("intruders", "fomaml", "intruder", 0, 1)]


def agents(groups=TWO, **tc):
    return make_learner(CFG, TASKS, TrainConfig(algo="agents", **{**TINY, **tc}), groups=groups)


def same(p, q):
    return all(torch.equal(p[n], q[n]) for n in p)


# ------------------------------------------------------------------------------ one group
@pytest.mark.parametrize("algo", ["fomaml", "reptile", "maml", "joint", "joint-center",
                                  "vanilla"])
def test_one_group_is_todays_learner(algo):
    """Every collector in one group: the same φ after 3 iterations as ``--algo <algo>``."""
    extra = {"meta_gradient": "first+last", "meta_steps": "per_task"} if algo == "fomaml" \
        else {}
    solo = make_learner(CFG, TASKS, TrainConfig(algo=algo, **TINY, **extra))
    grouped = agents([group("collectors", algo, "collector", 0, 1)], **extra)
    for _ in range(3):
        a, b = solo.step(), grouped.step()
        assert a["reward"] == b["reward"] and a["entropy"] == b["entropy"]
    assert same(solo.phi, grouped.phi) and grouped.spec == solo.spec


def test_grouped_rollout_with_one_group_is_the_shared_rollout():
    spec = PolicySpec.for_collector(CFG, (8, 6))
    p = init_params(spec, 1, seed=1)
    a = rollout(CFG, TASKS[:2], p, 3, 5)
    b = rollout(CFG, TASKS[:2], {0: p, 1: p}, 3, 5)
    assert torch.equal(a.actions, b.actions) and torch.equal(a.rewards, b.rewards)
    with pytest.raises(ConfigError, match=r"collectors \[1\] have no parameters"):
        rollout(CFG, TASKS[:2], {0: p}, 3, 5)
    with pytest.raises(ConfigError, match=r"collector indices \[2\] out of range"):
        rollout(CFG, TASKS[:2], {0: p, 1: p, 2: p}, 3, 5)


# ------------------------------------------------------------------------------ decentralised
def test_an_agents_actions_ignore_another_agents_observation():
    spec = PolicySpec.for_collector(CFG)
    groups = {0: init_params(spec, 2, seed=1), 1: init_params(spec, 2, seed=2)}
    K, E, C = 2, 5, 2
    obs = torch.rand(K, E * C, spec.obs_dim, generator=torch.Generator().manual_seed(0))
    other = obs.clone()
    other[:, 1::C] *= 100  # collector 1's observation
    for greedy in (False, True):
        acts = [_collector_actions(groups, K, C, torch.Generator().manual_seed(7), greedy)(
            o, None) for o in (obs, other)]
        a, b = (x.reshape(K, E, C) for x in acts)
        assert np.array_equal(a[..., 0], b[..., 0])  # collector 0 unchanged
    assert not np.array_equal(a[..., 1], b[..., 1])  # collector 1 reacts to its own


def test_a_groups_gradient_is_zero_for_every_other_group():
    L = agents()
    params = {g.name: leaf(L.members[g.name].phi) for g in L.groups}
    col = {c: params[g.name] for g in L.groups if g.role == "collector" for c in g.indices}
    intr = {i: params["intruders"] for i in range(CFG.intruders)}
    batch = rollout(CFG, TASKS[:3], col, 4, 0, intruder_params=intr, record_intruders=True)
    for g in L.groups:
        mine = L.experience(batch, g)
        if g.role == "collector":  # its rows are its collector's rows of the shared batch
            assert torch.equal(mine.obs, batch.obs[:, g.indices[0]::CFG.collectors])
        loss, _ = reinforce_loss(params[g.name], mine, L.loss_cfg)
        leaves = [v for n in params for v in params[n].values()]
        grads = torch.autograd.grad(loss.sum(), leaves, allow_unused=True)
        for n, chunk in zip(params, np.split(np.arange(len(leaves)), len(params))):
            gs = [grads[i] for i in chunk]
            if n == g.name:  # (an intruder that hit nothing has a zero one)
                assert all(x is not None for x in gs)
                assert g.role == "intruder" or any(x.abs().sum() > 0 for x in gs)
            else:
                assert all(x is None or not x.any() for x in gs)


def test_a_group_learns_from_its_own_rows_only():
    """Group datacollector_0's update after one shared step is FOMAML's on the rows it was sent."""
    L = agents()
    sent, play = [], L._play

    def spy(tasks, reqs, rng):
        out = play(tasks, reqs, rng)
        sent.append(out[0])
        return out

    L._play = spy
    solo = FOMAML(L.cfg, TASKS, L.tc, spec=L.spec, init_seed=TINY["seed"])
    assert same(solo.phi, L.phi)
    L.step()
    tasks = L.sample_tasks(np.random.default_rng([TINY["seed"], 0]))
    drive([solo._plan(tasks)], lambda reqs: [sent.pop(0)])
    assert same(solo.phi, L.members["datacollector_0"].phi) and not sent


def test_groups_play_one_rollout_per_round_and_own_parameters():
    L = agents([group("datacollector_0", "fomaml", "collector", 0),
                group("datacollector_1", "joint", "collector", 1)])
    calls = []
    play = L._play
    L._play = lambda tasks, reqs, rng: calls.append([r is None for r in reqs]) or play(
        tasks, reqs, rng)
    assert isinstance(L, GroupLearners)
    m = L.step()
    # FOMAML needs I = 3 rollouts, joint one: joint plays its updated φ in rounds 2 and 3
    assert calls == [[False, False], [False, True], [False, True]]
    assert not same(L.members["datacollector_0"].phi, L.members["datacollector_1"].phi)
    assert {"datacollector_0_meta_grad_norm", "datacollector_1_reward", "reward"} <= set(m)
    assert set(L.collector_params()) == {0, 1}


# ------------------------------------------------------------------------------ checkpoints
def test_per_group_checkpoint_resumes_bit_exact_and_refuses_another_layout(tmp_path):
    L = agents(meta_optimizer="adam")
    L.step()
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, spec=L.spec, cfg=L.cfg, params=L.phi, learner_state=L.state_dict())
    assert set(L.extra_policies()) == {"agent_datacollector_1.pt", "agent_intruders.pt"}
    L.step()
    R = agents(meta_optimizer="adam")
    R.load_state_dict(load_checkpoint(path).learner_state)
    R.step()
    assert R.iteration == L.iteration == 2
    for g in L.groups:
        assert same(R.members[g.name].phi, L.members[g.name].phi)
    other = agents([group("collectors", "fomaml", "collector", 0, 1)], meta_optimizer="adam")
    before = {n: v.clone() for n, v in other.phi.items()}
    with pytest.raises(ConfigError, match="agent groups"):
        other.load_state_dict(load_checkpoint(path).learner_state)
    assert same(other.phi, before) and other.iteration == 0
    bad = load_checkpoint(path).learner_state
    bad["members"]["intruders"]["optimizer"] = None  # the last group's state is refused
    fresh = agents(meta_optimizer="adam")
    phi0 = {g.name: {n: v.clone() for n, v in fresh.members[g.name].phi.items()}
            for g in fresh.groups}
    with pytest.raises(ConfigError, match="Adam"):
        fresh.load_state_dict(bad)
    assert all(same(fresh.members[n].phi, phi0[n]) for n in phi0)  # nothing half-loaded


# ------------------------------------------------------------------------------ [agents]
def test_agents_table_gives_the_groups():
    assert parse_agents({}, 2, 0) == ()
    got = parse_agents({"datacollectors": "fomaml", "intruder_1": "reptile",
                        "share": [["datacollector_0", "datacollector_1"]]}, 2, 3)
    assert got == ({"name": "datacollector_0+datacollector_1", "algo": "fomaml",
                    "role": "collector", "indices": [0, 1]},
                   {"name": "intruder_1", "algo": "reptile", "role": "intruder",
                    "indices": [1]})
    table = {"datacollector_1": "joint", "datacollectors": "maml"}
    assert [g["name"] for g in parse_agents(table, 2, 0)] == ["datacollector_0",
                                                              "datacollector_1"]


@pytest.mark.parametrize("table, match", [
    ({"datacollector_2": "fomaml", "datacollectors": "fomaml"},
     "unknown agent 'datacollector_2'"),
    ({"pilot": "fomaml"}, "unknown agent 'pilot'"),
    ({"datacollectors": "pursuit"}, "datacollectors = 'pursuit': the learner must be one of"),
    ({"datacollectors": 3}, "datacollectors = 3"),
    ({"datacollector_0": "fomaml"}, "datacollector_1 has no learner"),
    ({"datacollectors": "fomaml", "intruders": "reptile"}, r"\[world\] intruders = 0"),
    ({"datacollectors": "fomaml", "share": ["datacollector_0", "datacollector_1"]},
     "share must be a list of lists"),
    ({"datacollectors": "fomaml", "share": [["datacollector_0"]]}, "two agents at least"),
    ({"datacollectors": "fomaml", "share": [["datacollector_0", "datacollector_9"]]},
     "datacollector_9"),
    ({"datacollectors": "fomaml", "share": [["datacollector_0", "datacollector_0"]]},
     "datacollector_0"),
    ({"datacollectors": "fomaml", "share": [["datacollector_0", "datacollector_1"],
                                             ["datacollector_1", "datacollector_0"]]},
     "datacollector_1"),
    # the names TorchRL collides with are refused with the agent names
    ({"collector_0": "fomaml", "datacollector_1": "fomaml"},
     r"unknown agent 'collector_0' \(did you mean 'datacollector_0'\?\)"),
    ({"collectors": "fomaml"}, r"unknown agent 'collectors' \(did you mean 'datacollectors'\?\)"),
    ({"datacollectors": "fomaml", "share": [["collector_0", "collector_1"]]},
     r"did you mean 'datacollector_0'\?"),
    ({"datacollector_0": "fomaml", "datacollector_1": "joint",
      "share": [["datacollector_0", "datacollector_1"]]}, "one role and one learner"),
])
def test_agents_table_errors(table, match):
    with pytest.raises(ConfigError, match=match):
        parse_agents(table, 2, 0)


def test_agents_table_errors_across_roles_and_in_a_scenario():
    with pytest.raises(ConfigError, match="one role"):
        parse_agents({"datacollectors": "fomaml", "intruders": "fomaml",
                      "share": [["datacollector_0", "intruder_0"]]}, 1, 1)
    with pytest.raises(ScenarioError, match=r"\[agents\] unknown agent 'datacollector_1'"):
        load_scenario("paper", ["agents.datacollector_1=fomaml"])
    scn = load_scenario("paper", ["world.collectors=2", "agents.datacollectors=reptile"])
    assert [g["name"] for g in scn.agent_groups()] == ["datacollector_0", "datacollector_1"]
    assert Scenario.from_dict(scn.to_dict()).agents == {"datacollectors": "reptile"}


def test_learner_level_errors():
    with pytest.raises(ConfigError, match="needs the agent groups"):
        make_learner(CFG, TASKS, TrainConfig(algo="agents", **TINY))
    with pytest.raises(ConfigError, match="for --algo agents, not 'fomaml'"):
        make_learner(CFG, TASKS, TrainConfig(**TINY), groups=TWO)
    with pytest.raises(ConfigError, match="'joint-center' gives every collector"):
        agents([group("a", "joint-center", "collector", 0), group("b", "joint", "collector", 1)])
    with pytest.raises(ConfigError, match="joint_mode = 'sequential'"):
        agents([group("a", "joint", "collector", 0), group("b", "fomaml", "collector", 1)],
               joint_mode="sequential")
    with pytest.raises(ConfigError, match=r"collectors \[1\] are in no group"):
        agents([group("a", "fomaml", "collector", 0)])
    with pytest.raises(ConfigError, match=r"group 'b': collector indices \[0\]"):
        agents([group("a", "fomaml", "collector", 0), group("b", "fomaml", "collector", 0, 1)])
    with pytest.raises(ConfigError, match="group names must be unique"):
        agents([group("a", "fomaml", "collector", 0), group("a", "fomaml", "collector", 1)])
    with pytest.raises(ConfigError, match="algo must be one of"):
        agents([group("a", "pursuit", "collector", 0, 1)])
    with pytest.raises(ConfigError, match=r"group 'a': collector indices \[0\]"):
        agents([group("a", "fomaml", "collector", 0, 0, 1)])  # an agent twice in one group
    with pytest.raises(ConfigError, match="group 'i': 'joint-center' is for collectors"):
        agents([group("a", "fomaml", "collector", 0, 1), group("i", "joint-center", "intruder",
                                                               0)])
    with pytest.raises(ConfigError, match="group 'intruders': intruders learn from their "
                                          "reward, and \\[world\\] intruder_reward = 'none'"):
        make_learner(CFG.replace(intruder_reward="none"), TASKS,
                     TrainConfig(algo="agents", **TINY), groups=TWO)


def test_members_apply_the_training_world_once():
    L = agents(train_collision_scale=10.0)
    assert L.cfg.collision_penalty == 10 * CFG.collision_penalty
    assert all(m.cfg == L.cfg for m in L.members.values())


# ------------------------------------------------------------------------------ adaptation
def test_per_agent_adaptation_one_group_is_todays_and_groups_adapt_apart():
    spec = PolicySpec.for_collector(CFG, (8, 6))
    p, q = init_params(spec, 1, seed=1), init_params(spec, 1, seed=2)
    a = adapt(CFG, TASKS[:2], p, updates=2, episodes=3, seed=4)
    b = adapt(CFG, TASKS[:2], {0: p, 1: p}, updates=2, episodes=3, seed=4)
    assert np.array_equal(a.curve, b.curve) and np.array_equal(a.entropy_curve,
                                                               b.entropy_curve)
    assert same(a.params, b.params)
    c = adapt(CFG, TASKS[:2], {0: p, 1: q}, updates=2, episodes=3, seed=4)
    assert set(c.params) == {0, 1} and not same(c.params[0], c.params[1])
    assert c.params[0]["w1"].shape[0] == 2  # one adapted copy per task
    d = adapt(CFG.replace(collectors=3), TASKS[:2], {0: p, 1: p, 2: q}, updates=1,
              episodes=3, seed=4)
    assert d.params[0] is d.params[1]  # collectors sharing φ share the adapted θ
    assert not same(d.params[0], d.params[2])


def test_evaluate_reports_every_collectors_rows():
    spec = PolicySpec.for_collector(CFG, (8, 6))
    phi = {0: init_params(spec, 1, seed=1), 1: init_params(spec, 1, seed=2)}
    ev = evaluate(CFG, TASKS[:3], phi, updates=1, episodes=2, eval_episodes=2)
    s = ev.summary()
    assert set(ev.per_agent) == {"datacollector_0", "datacollector_1"}
    for c in (0, 1):
        assert f"datacollector_{c}_data_collected_ci" in s
        assert f"datacollector_{c}_cause_goal" in s
    counts = sum(s[f"datacollector_{c}_cause_collision"] for c in (0, 1))
    assert counts == s["cause_collision"]  # every collector's episodes, apart
    assert "per_agent" in ev.to_json()
    one = evaluate(CFG.replace(collectors=1), TASKS[:3], phi[0], updates=0, eval_episodes=2)
    assert one.per_agent == {} and "datacollector_0_reward" not in one.summary()

"""Collectors learning as a team while acting apart: the team reward (training only), the
centralised critic fed by the global state (training only), a φ to start every collector from,
decentralised execution and adaptation, and that two collectors learn to stay in the area."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
import torch

import agents.rollout as rollout_module
from agents.adapt import adapt, evaluate
from agents.checkpoint import save_checkpoint
from agents.config import LossConfig, check_training_world
from agents.learners import TrainConfig, make_learner
from agents.loss import reinforce_loss
from agents.policy import GumbelNoise, PolicySpec, init_params, leaf, repeat_params
from agents.rollout import _collector_actions, rollout
from scenarios.cli import main
from scenarios.reproduce_collectors import variants
from scenarios.scenario import ScenarioError, load_scenario
from uavswarm import ConfigError, Core, TaskSampler, WorldConfig, parallel_env
from uavswarm.core import GOAL, LOST

CFG = WorldConfig(horizon=15, collectors=2, intruders=2)
TASKS = TaskSampler(CFG).sample(6, seed=0)
TINY = dict(meta_batch=3, inner_updates=3, episodes=4, hidden=(8, 6), seed=3)
GROUPS = [{"name": f"datacollector_{c}", "algo": "fomaml", "role": "collector", "indices": [c]}
          for c in range(2)]
CRITIC = LossConfig(gamma=0.99, reward_to_go=True, value_baseline="critic")
STRAIGHT = 2


def agents(cfg=CFG, groups=GROUPS, **tc):
    return make_learner(cfg, TASKS, TrainConfig(algo="agents", **{**TINY, **tc}), groups=groups)


def same(p, q):
    return all(torch.equal(p[n], q[n]) for n in p)


# ------------------------------------------------------------------------------ team reward
@pytest.mark.parametrize("w", [1.0, 0.25])
def test_team_reward_adds_the_other_collectors_data_in_each_slot_and_at_the_goal(w):
    """Two cores on the same episode, one with ``team_reward = w``: every slot's reward differs
    by w·ε·(the other collectors' data of the slot) for a collector flying in it, plus
    w·ε·(the others' data so far) for one reaching the goal in it; the returns by their sum."""
    cfg = WorldConfig(collectors=3, intruders=1)
    task = TaskSampler(cfg).sample(1, seed=2)[0]
    starts = np.array([[[66.0, 66.0], [20.0, 20.0], [40.0, 30.0]]])  # collector 0: the goal
    cores = [Core(cfg.replace(team_reward=v), 1) for v in (0.0, w)]
    for core in cores:
        core.reset([task], seed=5, collector_positions=starts)
    goal_seen = False
    while not cores[0].done.all():
        own, team = (core.step(np.full((1, 3), STRAIGHT)) for core in cores)
        got, data = own.collected[0], cores[0].data_collected[0]
        expect = w * cfg.data_reward * (got.sum() - got) * own.active[0]
        goal = own.terminated[0] & (cores[0].cause[0] == GOAL)
        expect += w * cfg.data_reward * (data.sum() - data) * goal
        goal_seen |= bool(goal.any())
        assert np.allclose(team.collector_reward[0] - own.collector_reward[0], expect)
        assert np.array_equal(own.collected, team.collected)  # the world itself is the same
    assert goal_seen and (expect == 0).sum() < 3
    extra = cores[1].episode_return - cores[0].episode_return
    assert (extra > 0).all()


def test_team_reward_is_refused_in_a_one_collector_world_and_set_for_training_only():
    with pytest.raises(ConfigError, match=r"team_reward = 1.0 .* collectors = 1"):
        WorldConfig(team_reward=1.0)
    tc = TrainConfig(train_team_reward=0.5)
    with pytest.raises(ConfigError, match=r"train_team_reward = 0.5 .* collectors = 1"):
        check_training_world(WorldConfig(), tc)
    assert check_training_world(CFG, tc).team_reward == 0.5
    L = agents(train_team_reward=0.5)
    assert L.cfg.team_reward == 0.5 and all(m.cfg.team_reward == 0.5
                                            for m in L.members.values())
    with pytest.raises(ScenarioError, match=r"\[train\] train_team_reward = 1.0"):
        load_scenario("paper", ["train.train_team_reward=1.0"])
    scn = load_scenario("two_collectors", ["train.train_team_reward=1.0"])
    assert "train_team_reward" not in variants(scn)["single"][0].train  # one collector alone


# ------------------------------------------------------------------------------ the critic
def test_rollout_state_is_the_envs_state_in_every_slot():
    """``record_state`` gives each collector's row the env's ``state()`` of the slot it acted in
    (a B = 1 core row replayed through the PettingZoo env with the same actions)."""
    cfg = CFG.replace(intruders=0)
    spec = PolicySpec.for_collector(cfg, (8, 6))
    task = TASKS[1]
    b = rollout(cfg, [task], init_params(spec, 1, seed=1), 1, 3, record_state=True)
    assert b.state.shape[:3] == b.obs.shape[:3]
    env = parallel_env(collectors=2, intruders=0, horizon=15)
    env.reset(seed=0, options={"task": task})
    for t in range(b.obs.shape[2]):
        flying = [c for c in range(2) if b.mask[0, c, t]]
        for c in flying:
            assert np.array_equal(b.state[0, c, t].numpy(), env.state())
        env.step({f"datacollector_{c}": int(b.actions[0, c, t]) for c in flying})
    assert torch.equal(b.state[0, 0], b.state[0, 1])  # one world, one state for both rows


def test_the_critic_is_trained_and_read_in_training_only(monkeypatch):
    """Training with ``value_baseline = "critic"`` records the global state and moves the critic;
    adaptation, evaluation and validation never read the state (a ``global_state`` that raises
    leaves them running) and the loss refuses a batch without a critic's values."""
    L = agents(loss=CRITIC)
    before = {n: v.clone() for n, v in L.members["datacollector_0"].critic.net.state_dict().items()}
    m = L.step()
    assert math.isfinite(m["reward"])
    after = L.members["datacollector_0"].critic.net.state_dict()
    assert any(not torch.equal(before[n], after[n]) for n in before)
    calls = []

    def no_state(*a, **k):
        calls.append(1)
        raise AssertionError("the global state was read")

    monkeypatch.setattr(rollout_module, "global_state", no_state)
    phi = L.collector_params()
    ev = evaluate(L.cfg, TASKS[:2], phi, updates=2, episodes=2, eval_episodes=2,
                  loss_cfg=LossConfig())
    assert np.isfinite(ev.summary()["reward"]) and not calls
    with pytest.raises(AssertionError, match="global state was read"):
        L.step()  # training does read it
    batch = rollout(CFG, TASKS[:2], phi, 2, 0)
    with pytest.raises(ConfigError, match="only a training learner has a critic"):
        reinforce_loss(leaf(phi[0]), batch, CRITIC)
    with pytest.raises(ConfigError, match="only a training learner has a critic"):
        adapt(CFG, TASKS[:2], phi, updates=1, episodes=2, loss_cfg=CRITIC)


def test_a_groups_critic_learns_from_its_own_rows_and_resumes_bit_exact():
    L = agents(loss=CRITIC)
    seen = []
    fit = L.members["datacollector_1"].critic.fit
    L.members["datacollector_1"].critic.fit = lambda b, a, g: (seen.append((b, a)), fit(b, a, g))[1]
    L.step()
    assert seen and all(list(a) == [1] for _, a in seen)
    for b, _ in seen:  # collector 1's own rows, each with the state and its values
        assert b.obs.shape[1] == TINY["episodes"] and b.values is not None
    L.members["datacollector_1"].critic.fit = fit
    twin = agents(loss=CRITIC)
    twin.load_state_dict(L.state_dict())
    a, b = L.step(), twin.step()
    assert a["reward"] == b["reward"]
    for g in L.members:
        assert same(L.members[g].phi, twin.members[g].phi)
        assert same(L.members[g].critic.net.state_dict(), twin.members[g].critic.net.state_dict())
    other = agents(cfg=CFG.replace(intruders=3), loss=CRITIC)  # another state size
    with pytest.raises(ConfigError, match="no centralised critic"):
        other.load_state_dict(L.state_dict())


def test_critic_settings_errors():
    with pytest.raises(ConfigError, match="'critic' is not for algo 'pursuit'"):
        TrainConfig(algo="pursuit", loss=CRITIC)
    with pytest.raises(ConfigError, match="needs reward_to_go"):
        LossConfig(value_baseline="critic")
    intruders = [*GROUPS, {"name": "intruders", "algo": "fomaml", "role": "intruder",
                           "indices": [0, 1]}]
    with pytest.raises(ConfigError, match="intruder groups have none"):
        agents(cfg=CFG.replace(intruder_reward="pursue"), groups=intruders, loss=CRITIC)
    crit = ["train.loss.value_baseline=critic", "train.loss.baseline=false"]
    with pytest.raises(ScenarioError, match="adapt_loss = 'train' would adapt with it"):
        load_scenario("two_collectors", crit + ["eval.adapt_loss=train"])
    assert load_scenario("two_collectors", crit).train_config("agents").loss == CRITIC.replace(
        entropy_coef=10.0)


# ------------------------------------------------------------------------------ curriculum
def test_every_collector_can_start_from_one_checkpoints_phi(tmp_path):
    one = make_learner(CFG.replace(collectors=1), TASKS, TrainConfig(**TINY))
    one.step()
    path = tmp_path / "one.pt"
    save_checkpoint(path, spec=one.spec, cfg=one.cfg, params=one.phi)
    L = agents(init_checkpoint=str(path))
    assert all(same(m.phi, one.phi) and m.phi["w1"] is not one.phi["w1"]
               for m in L.members.values())
    L.step()
    assert not same(L.members["datacollector_0"].phi, one.phi)
    with pytest.raises(ConfigError, match="holds a policy"):
        agents(init_checkpoint=str(path), hidden=(8, 7))
    with pytest.raises(ConfigError, match="no checkpoint file"):
        agents(init_checkpoint=str(tmp_path / "none.pt"))


# ------------------------------------------------------------------------------ decentralised
def test_an_agents_actions_ignore_another_agents_parameters():
    """Collector 0's actions, sampled or greedy, are the same whatever collector 1's parameters
    (and collector 1's whatever collector 0's): each reads its own φ and observation only."""
    spec = PolicySpec.for_collector(CFG)
    K, E, C = 2, 6, 2
    obs = torch.rand(K, E * C, spec.obs_dim, generator=torch.Generator().manual_seed(0))
    p = [init_params(spec, K, seed=s) for s in (1, 2, 3, 4)]
    def acts(q0, q1, greedy):
        noise = GumbelNoise(torch.Generator().manual_seed(7))
        a = _collector_actions({0: q0, 1: q1}, K, C, noise, greedy)(
            obs.numpy().reshape(K * E, C, -1), None)
        return a.reshape(K, E, C)

    for greedy in (False, True):
        base, other1, other0 = (acts(p[0], p[1], greedy), acts(p[0], p[2], greedy),
                                acts(p[3], p[1], greedy))
        assert np.array_equal(base[..., 0], other1[..., 0])
        assert np.array_equal(base[..., 1], other0[..., 1])
    assert not np.array_equal(base[..., 0], other0[..., 0])  # its own parameters do matter


def test_per_agent_adaptation_steps_each_agent_on_its_own_rows_only():
    """One adaptation update of ``{0: φ0, 1: φ1}`` gives each collector exactly the Adam step on
    its own rows' loss of the shared rollout (replayed from the same seed), so no agent's
    parameters move on another's rows."""
    spec = PolicySpec.for_collector(CFG, (8, 6))
    phi = {0: init_params(spec, 1, seed=1), 1: init_params(spec, 1, seed=2)}
    tasks, E, lr = TASKS[:3], 4, 0.01
    res = adapt(CFG, tasks, phi, updates=1, episodes=E, lr=lr, seed=9, final_rollout=False)
    batch = rollout(CFG, tasks, phi, E, np.random.default_rng(9))
    for c in (0, 1):
        theta = leaf(repeat_params(phi[c], len(tasks)))
        opt = torch.optim.Adam(list(theta.values()), lr=lr, foreach=True)
        loss, _ = reinforce_loss(theta, batch.subset(rows=slice(c, None, 2)), LossConfig())
        loss.sum().backward()
        opt.step()
        assert same({n: v.detach() for n, v in theta.items()}, res.params[c])
    assert not same(res.params[0], res.params[1])


# ------------------------------------------------------------------------------ learning
def test_two_collectors_learn_to_stop_leaving_the_area():
    """Per-agent FOMAML at tiny sizes (2 collectors, no intruders, horizon 12, 30
    meta-iterations): each collector leaves the area in far fewer of 200 sampled episodes
    than with its initial φ (one-sided two-proportion z-test, p < 1e-6 each)."""
    cfg = WorldConfig(horizon=12, collectors=2, intruders=0, collector_spacing=3.0)
    tasks = TaskSampler(cfg).sample(8, seed=0)
    tc = TrainConfig(algo="agents", meta_batch=4, inner_updates=2, episodes=8,
                     hidden=(16, 16), seed=1, inner_lr=0.005, meta_lr=0.01,
                     meta_optimizer="adam", meta_gradient="first+last", meta_steps="per_task",
                     loss=LossConfig(gamma=0.99, reward_to_go=True, baseline=True))
    L = make_learner(cfg, tasks, tc, groups=GROUPS)

    def lost():
        b = rollout(cfg, tasks, L.collector_params(), 25, 99)
        lost = (b.cause == LOST).reshape(len(tasks), 25, 2)  # rows e·C + c
        return lost.sum((0, 1)), b.cause.size // 2

    before, n = lost()
    for _ in range(30):
        L.step()
    after, _ = lost()
    for c in (0, 1):
        p1, p2 = before[c] / n, after[c] / n
        pool = (before[c] + after[c]) / (2 * n)
        z = (p1 - p2) / math.sqrt(pool * (1 - pool) * 2 / n)
        assert z > 4.9, (c, before, after)  # one-sided p < 1e-6
    assert (before > 0.5 * n).all() and (after < 0.1 * n).all()


# ------------------------------------------------------------------------------ bad input
def _error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize("argv,words", [
    (["train", "two_collectors", "--algo", "agents", "--set",
      "agents.datacollector_2=\"fomaml\""],
     ["unknown agent 'datacollector_2'", "datacollector_0, datacollector_1"]),
    (["train", "paper", "--algo", "fomaml", "--set", "train.train_team_reward=1.0"],
     ["train_team_reward = 1.0", "collectors = 1"]),
    (["train", "paper", "--algo", "fomaml", "--set", "world.team_reward=0.5"],
     ["team_reward = 0.5", "collectors = 1"]),
    (["train", "pursuing_intruders", "--algo", "pursuit", "--set",
      "train.loss.value_baseline=critic", "--set", "train.loss.reward_to_go=true", "--set",
      "eval.adapt_loss=paper"], ["'critic' is not for algo 'pursuit'", "state()"]),
    (["train", "two_collectors", "--algo", "agents", "--set",
      "train.loss.value_baseline=critic", "--set", "train.loss.baseline=false", "--set",
      "eval.adapt_loss=train"], ["adapt_loss = 'train' would adapt with it"]),
    (["train", "two_collectors", "--algo", "agents", "--set",
      "train.init_checkpoint=\"/nonexistent/c.pt\""], ["no checkpoint file"]),
])
def test_bad_team_settings_are_one_line_errors_and_write_nothing(argv, words, capsys, tmp_path):
    out = tmp_path / "o"
    assert main(argv + ["--out", str(out), "--quiet"]) == 2
    line = _error(capsys)
    assert line.startswith(f"uavswarm {argv[0]}: error:")
    for w in words:
        assert w in line, (w, line)
    assert not out.exists()


@pytest.mark.parametrize("argv", [["train", "two_collectors", "--algo", "mappo"],
                                  ["reproduce", "two_collectors"]])
def test_without_torchrl_ppo_is_refused_before_anything_trains(argv, capsys, tmp_path,
                                                               monkeypatch):
    """Without TorchRL, ``train --algo mappo`` and the several-collector ``reproduce`` (whose
    MAPPO and IPPO rows come after four other trainings) stop at once: one line that says how
    to install it, no folder."""
    monkeypatch.setitem(sys.modules, "torchrl", None)  # import torchrl raises ImportError
    out = tmp_path / "o"
    assert main(argv + ["--out", str(out), "--quiet"]) == 2
    line = _error(capsys)
    assert "need TorchRL" in line and 'pip install -e ".[torchrl]"' in line, line
    assert not out.exists()


# ------------------------------------------------------------------------------ MAPPO / IPPO
PPO = dict(ppo_envs=12, ppo_steps=15, ppo_epochs=2, ppo_minibatch=60, hidden=(8, 6),
           loss=LossConfig(gamma=0.99))


@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_torchrl_ppo_learns_resumes_bit_exact_and_its_phi_is_its_actor(algo):
    from tensordict import TensorDict

    from agents.policy import logits
    L = make_learner(CFG, TASKS, TrainConfig(algo=algo, **PPO))
    first = {n: v.clone() for n, v in L.phi.items()}
    for _ in range(2):
        m = L.step()
    assert m["env_steps"] == 2 * 12 * 15 and m["episodes"] > 0
    assert 0 <= m["success_rate"] <= 1 and math.isfinite(m["loss_critic"])
    assert not same(first, L.phi)  # it learned something
    twin = make_learner(CFG, TASKS, TrainConfig(algo=algo, **PPO))
    twin.load_state_dict(L.state_dict())
    a, b = L.step(), twin.step()
    assert a["reward"] == b["reward"] and same(L.phi, twin.phi)
    obs = torch.rand(4, 2, L.spec.obs_dim)  # [B, C, D]: the actor's logits are φ's
    td = L.actor.module[0](TensorDict({("datacollector", "observation"): obs},
                                      batch_size=[4]))
    ours = logits(L.phi, obs.reshape(1, 8, -1)).reshape(4, 2, -1)
    assert torch.allclose(td["datacollector", "logits"], ours, atol=1e-5)
    ev = evaluate(CFG, TASKS[:2], L.phi, updates=1, episodes=2, eval_episodes=2)
    assert math.isfinite(ev.summary()["reward"])


def test_torchrl_ppo_ignores_the_slots_of_an_ended_collector():
    """The advantages and the PPO loss read only the slots in which a collector flew: what an
    ended collector's slots hold (its observations, actions, rewards) changes neither."""
    L = make_learner(CFG, TASKS, TrainConfig(algo="mappo", **PPO))
    batch, _ = L._collect(np.random.default_rng(0))
    dead = ~batch["datacollector", "active"].squeeze(-1)  # [B, T, C]
    assert dead.any() and (~dead).any()
    other = batch.clone()
    g = torch.Generator().manual_seed(0)
    for key, scale in ((("datacollector", "action"), 1), (("next", "datacollector", "reward"),
                                                           50)):
        v = other[key]
        v[dead] = (torch.randint(0, 5, v[dead].shape, generator=g) * scale).to(v.dtype)
        other[key] = v
    for b in (batch, other):
        L.advantages(b)
    assert torch.equal(batch["advantage"], other["advantage"])
    assert (batch["advantage"][dead] == 0).all()
    a, b = L.loss(batch.reshape(-1)), L.loss(other.reshape(-1))
    for k in ("loss_objective", "loss_critic"):
        assert torch.allclose(a[k], b[k]), k


def test_torchrl_ppo_settings_are_checked():
    with pytest.raises(ConfigError, match="trains TorchRL's actor from scratch"):
        TrainConfig(algo="mappo", collision_hidden=8, loss=LossConfig(collision_coef=1.0))
    with pytest.raises(ConfigError, match="'critic' is not for algo 'ippo'"):
        TrainConfig(algo="ippo", loss=CRITIC)

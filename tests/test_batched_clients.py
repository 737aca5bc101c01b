"""The batched faces of the core for RL libraries: TorchRL's ``EnvBase`` (``SwarmTorchEnv``)
and Stable-Baselines3's ``VecEnv`` (``CollectorSB3VecEnv``): their specs and conventions, that
they play the same world as the env, and that bad input leaves them unchanged."""

import warnings

import numpy as np
import pytest

import uavswarm
from agents.baselines import Pursuer
from uavswarm import CAUSES

torch = pytest.importorskip("torch")


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        warnings.filterwarnings("ignore", message=".*tested using version")
        yield


# --------------------------------------------------------------------- TorchRL
def torch_env(n=4, **kw):
    pytest.importorskip("torchrl")
    from uavswarm.torchrl_env import SwarmTorchEnv

    return SwarmTorchEnv(n, **kw)


@pytest.mark.parametrize("kw", [{}, {"collectors": 2, "state": True},
                                {"intruder_policy": None, "intruders": 2,
                                 "intruder_reward": "pursue"},
                                {"intruder_policy": Pursuer}])
def test_torchrl_env_specs_hold_and_it_rolls_out_across_episodes(kw):
    from torchrl.envs.utils import check_env_specs

    env = torch_env(6, **kw)
    assert env.batch_locked and env.batch_size == (6,)
    check_env_specs(env)
    td = env.rollout(80, break_when_any_done=False)
    C = env.cfg.collectors
    assert td["next", "datacollector", "reward"].shape == (6, 80, C, 1)
    assert td["next", "done"].sum() >= 6  # episodes ended, and the collector reset them
    assert ("intruder" in env.group_map) == (kw.get("intruder_policy", "") is None)
    assert td["next", "done"].equal(td["next", "terminated"] | td["next", "truncated"])


def test_torchrl_env_plays_the_envs_episodes():
    """Seeded, row b is the ParallelEnv's episode of seed s + b, step by step."""
    env = torch_env(3, intruders=2, intruder_policy=None)
    env.set_seed(11)
    td = env.reset()
    pars = [uavswarm.parallel_env(intruders=2) for _ in range(3)]
    firsts = [p.reset(seed=11 + b)[0] for b, p in enumerate(pars)]
    for b, obs in enumerate(firsts):
        assert np.array_equal(td["datacollector", "observation"][b, 0].numpy(),
                              obs["datacollector_0"])
    rng = np.random.default_rng(0)
    for _ in range(6):
        a = rng.integers(0, 5, (3, 1))
        ia = rng.integers(0, 8, (3, 2))
        td["datacollector", "action"] = torch.as_tensor(a)
        td["intruder", "action"] = torch.as_tensor(ia)
        out = env.step(td)["next"]
        for b, p in enumerate(pars):
            if not p.agents:
                continue
            acts = {"datacollector_0": int(a[b, 0])} | {f"intruder_{i}": int(ia[b, i])
                                                        for i in range(2)}
            obs, rew, term, trunc, _ = p.step({k: v for k, v in acts.items() if k in p.agents})
            if "datacollector_0" in obs:
                assert np.array_equal(out["datacollector", "observation"][b, 0].numpy(),
                                      obs["datacollector_0"])
                assert out["datacollector", "reward"][b, 0, 0].item() == pytest.approx(
                    rew["datacollector_0"])
            assert out["done"][b, 0].item() == (not p.agents)
        td = out.clone()
        if td["done"].any():
            break


def test_torchrl_env_refuses_bad_input_and_stays_unchanged():
    from tensordict import TensorDict

    env = torch_env(4, intruders=2)
    env.reset()
    pos = env.core.pos.copy()
    bad = [(torch.zeros(4, 2, dtype=torch.int64), r"shape \[4, 1\]"),
           (torch.zeros(4, 1), "must be integers"),
           (torch.full((4, 1), 5), r"outside Categorical\(5\)"),
           (torch.full((4, 1), -1), "outside")]
    for action, match in bad:
        with pytest.raises(ValueError, match=match) as err:
            env._step(TensorDict({("datacollector", "action"): action}, batch_size=[4]))
        assert "\n" not in str(err.value)
    assert np.array_equal(env.core.pos, pos) and env.core.t.tolist() == [0] * 4
    with pytest.raises(ValueError, match="batch-locked to batch size \\[4\\]"):
        env._step(TensorDict({}, batch_size=[3]))
    for call in (env.reset, env.step):  # TorchRL's own check comes first: one line too
        with pytest.raises(RuntimeError, match=r"shape==env.batch_size, got torch.Size\(\[2\]\)"):
            call(TensorDict({}, batch_size=[2]))
    assert np.array_equal(env.core.pos, pos)
    meta = torch.zeros((4, 1), dtype=torch.int64, device="meta")
    with pytest.raises(ValueError, match="is on meta, this env on cpu"):
        env._step(TensorDict({("datacollector", "action"): meta}, batch_size=[4]))
    assert np.array_equal(env.core.pos, pos)


def test_torchrl_env_partial_reset_restarts_only_the_done_rows():
    env = torch_env(4, intruders=0)
    env.set_seed(2)
    td = env.reset()
    tasks = list(env.core.tasks)
    td["datacollector", "action"] = torch.tensor([[0], [2], [2], [2]])  # row 0 gets lost
    out = env.step(td)["next"]
    assert out["done"][:, 0].tolist() == [True, False, False, False]
    t_before = env.core.t.copy()
    out.set("_reset", out["done"].clone())
    again = env.reset(out)
    assert env.core.t.tolist() == [0, *t_before[1:]]
    assert env.core.tasks == tasks  # a partial reset keeps each row's task
    assert not again["done"].any()


# --------------------------------------------------------------------- Stable-Baselines3
def sb3_env(n=4, **kw):
    pytest.importorskip("stable_baselines3")
    from uavswarm.sb3 import CollectorSB3VecEnv

    return CollectorSB3VecEnv(n, **kw)


def test_sb3_adapter_gives_what_sb3s_dummy_vec_env_gives():
    env = sb3_env(6, intruders=3, horizon=12)
    env.seed(5)
    obs = env.reset()
    assert obs.shape == (6, uavswarm.collector_obs_dim(env.venv.cfg)) and obs.dtype == np.float32
    first = uavswarm.CollectorGymEnv(intruders=3, horizon=12).reset(seed=5 + 2)[0]
    assert np.array_equal(obs[2], first)  # sub-env b plays seed s + b
    ends = 0
    for _ in range(40):
        obs, rew, dones, infos = env.step(np.full(6, 2))
        assert rew.dtype == np.float32 and len(infos) == 6
        for b in np.flatnonzero(dones):
            ends += 1
            info = infos[b]
            assert info["terminal_observation"].shape == obs[b].shape
            assert info["TimeLimit.truncated"] == (CAUSES[info["cause"]] == "deadline")
            assert info["episode"]["l"] == info["t"] >= 1
            assert info["episode"]["r"] == pytest.approx(info["episode_return"])
    assert ends >= 6
    assert env.env_is_wrapped(object) == [False] * 6
    assert env.get_attr("num_envs") == [6] * 6
    with pytest.raises(ValueError, match=r"shape \[6\]"):
        env.step(np.zeros(5, np.int64))
    with pytest.raises(ValueError, match="outside Discrete"):
        env.step(np.full(6, 7))
    with pytest.raises(uavswarm.ConfigError, match="autoreset_mode"):
        sb3_env(2, autoreset_mode="NextStep")


def test_sb3_ppo_learns_on_the_adapter():
    """PPO runs on the adapter as on make_vec_env, with seed=, and logs episodes."""
    from stable_baselines3 import PPO

    env = sb3_env(8, intruders=2)
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=2, seed=0, verbose=0)
    model.learn(512)
    assert len(model.ep_info_buffer) > 0
    a, _ = model.predict(env.reset(), deterministic=True)
    assert a.shape == (8,)

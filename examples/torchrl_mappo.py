"""TorchRL's multi-agent PPO (MAPPO) training loop, as in TorchRL's multi-agent PPO tutorial,
on the batched core: ``SwarmTorchEnv`` (B episodes as the rows of one ``Core``), a shared
decentralised actor and a centralised critic (``MultiAgentMLP``), TorchRL's ``Collector``,
``ClipPPOLoss`` with GAE, a replay buffer of minibatches.

    pip install -e ".[torchrl]"
    python examples/torchrl_mappo.py                          # 30 iterations
    python examples/torchrl_mappo.py --iterations 4 --envs 64 # a smoke run (CI)

The only changes from the tutorial (which trains VMAS's ``navigation``) are the env and its
keys: the agents' group is ``datacollector`` (the intruders random-walk inside the env;
``intruder_policy=`` plays others), and the actions are categorical (5 turns).  Prints the
mean reward per step and the episodes' ends of every iteration's batch.
"""

from __future__ import annotations

import argparse

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data.replay_buffers import ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.data.replay_buffers.storages import LazyTensorStorage
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.modules import MultiAgentMLP, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from uavswarm.torchrl_env import SwarmTorchEnv

GROUP = "datacollector"


def make_env(envs: int, seed: int, **world) -> TransformedEnv:
    env = SwarmTorchEnv(envs, **world)
    env.set_seed(seed)
    return TransformedEnv(env, RewardSum(in_keys=[env.reward_key],
                                         out_keys=[(GROUP, "episode_reward")]))


def make_modules(env, share_params: bool = True):
    """The tutorial's policy (decentralised) and critic (centralised: MAPPO)."""
    obs = env.observation_spec[GROUP, "observation"]
    n_agents, n_obs = obs.shape[-2], obs.shape[-1]
    n_actions = env.full_action_spec[env.action_key].space.n
    actor_net = MultiAgentMLP(n_agent_inputs=n_obs, n_agent_outputs=n_actions,
                              n_agents=n_agents, centralised=False, share_params=share_params,
                              depth=2, num_cells=64, activation_class=nn.Tanh)
    policy = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[(GROUP, "observation")],
                         out_keys=[(GROUP, "logits")]),
        spec=env.full_action_spec_unbatched, in_keys=[(GROUP, "logits")],
        out_keys=[env.action_key], distribution_class=torch.distributions.Categorical,
        return_log_prob=True)
    critic_net = MultiAgentMLP(n_agent_inputs=n_obs, n_agent_outputs=1, n_agents=n_agents,
                               centralised=True, share_params=share_params, depth=2,
                               num_cells=64, activation_class=nn.Tanh)
    critic = TensorDictModule(critic_net, in_keys=[(GROUP, "observation")],
                              out_keys=[(GROUP, "state_value")])
    return policy, critic


def train(iterations: int = 30, envs: int = 128, steps: int = 32, epochs: int = 4,
          minibatch: int = 512, lr: float = 3e-4, seed: int = 0, **world) -> list[dict]:
    """The tutorial's loop; returns every iteration's batch statistics (and ``returns``, the
    collectors' returns of the episodes that ended in it)."""
    torch.manual_seed(seed)
    env = make_env(envs, seed, **world)
    policy, critic = make_modules(env)
    frames = envs * steps
    collector = Collector(env, policy, frames_per_batch=frames, total_frames=frames * iterations)
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames), sampler=SamplerWithoutReplacement(),
                          batch_size=minibatch)
    loss_module = ClipPPOLoss(actor_network=policy, critic_network=critic, clip_epsilon=0.2,
                              entropy_coeff=1e-3, normalize_advantage=False)
    loss_module.set_keys(reward=env.reward_key, action=env.action_key,
                         value=(GROUP, "state_value"), done=(GROUP, "done"),
                         terminated=(GROUP, "terminated"))
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    gae = loss_module.value_estimator
    optim = torch.optim.Adam(loss_module.parameters(), lr)
    history = []
    for i, data in enumerate(collector):
        shape = data.get_item_shape(("next", env.reward_key))  # the agents' done, as the tutorial
        for key in ("done", "terminated"):
            data.set(("next", GROUP, key), data.get(("next", key)).unsqueeze(-1).expand(shape))
        with torch.no_grad():
            gae(data, params=loss_module.critic_network_params,
                target_params=loss_module.target_critic_network_params)
        buffer.extend(data.reshape(-1))
        for _ in range(epochs):
            for _ in range(frames // minibatch):
                sub = buffer.sample()
                loss = loss_module(sub)
                total = loss["loss_objective"] + loss["loss_critic"] + loss["loss_entropy"]
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), 1.0)
                optim.step()
                optim.zero_grad()
        collector.update_policy_weights_()
        done = data.get(("next", "done")).squeeze(-1)
        ended = data.get(("next", GROUP, "episode_reward"))[done]
        row = {"iteration": i + 1,
               "reward_per_step": float(data.get(("next", env.reward_key)).mean()),
               "episodes": int(done.sum()),
               "episode_reward": float(ended.mean()) if ended.numel() else float("nan"),
               "truncated": int(data.get(("next", "truncated")).sum())}
        print(row)
        history.append(row | {"returns": ended.flatten().tolist()})
    collector.shutdown()
    return history


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--envs", type=int, default=128, help="SwarmTorchEnv rows")
    ap.add_argument("--steps", type=int, default=32, help="slots per row per iteration")
    ap.add_argument("--intruders", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    return train(args.iterations, args.envs, args.steps, seed=args.seed,
                 intruders=args.intruders)


if __name__ == "__main__":
    main()

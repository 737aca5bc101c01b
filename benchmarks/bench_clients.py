"""The RL libraries on the batched core against their own wrappers, side by side in one run.

    python benchmarks/bench_clients.py                 # both rows
    python benchmarks/bench_clients.py --only torchrl  # or sb3

- **TorchRL MAPPO collection**: env steps per second of TorchRL's ``Collector`` driving the
  multi-agent PPO tutorial's policy (a ``MultiAgentMLP`` actor, categorical actions) on
  ``uavswarm.torchrl_env.SwarmTorchEnv`` (B rows of one core) and on
  ``PettingZooWrapper(uavswarm.collectors_parallel_env())`` (one Python env; the same world:
  the collector acts, three intruders random-walk inside the env); an env step is one slot of
  one episode.
- **SB3 PPO**: env steps per second of ``PPO.learn`` (rollouts and updates, the same
  hyperparameters), and of its rollouts alone (SB3's rollout callbacks' clock), on
  ``uavswarm.sb3.CollectorSB3VecEnv`` (N sub-envs on one core) and on SB3's
  ``make_vec_env("uavswarm/Collector-v0", n_envs=N)`` (N Python envs in a ``DummyVecEnv``).

Each row prints both rates and their ratio; the timings are one run each, at
``torch.set_num_threads(1)``.
"""

from __future__ import annotations

import argparse
import time
import warnings

import torch


def mappo_policy(env, group: str = "datacollector"):
    """The tutorial's actor: a decentralised ``MultiAgentMLP`` over the group's observations,
    logits for a ``Categorical`` over the group's actions."""
    from tensordict.nn import TensorDictModule
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor

    spec = env.full_action_spec[group, "action"]
    n_agents = env.full_observation_spec[group, "observation"].shape[-2]
    net = MultiAgentMLP(n_agent_inputs=env.full_observation_spec[group, "observation"].shape[-1],
                        n_agent_outputs=spec.space.n, n_agents=n_agents, centralised=False,
                        share_params=True, depth=2, num_cells=64, activation_class=torch.nn.Tanh)
    module = TensorDictModule(net, in_keys=[(group, "observation")], out_keys=[(group, "logits")])
    return ProbabilisticActor(module, spec=env.full_action_spec, in_keys=[(group, "logits")],
                              out_keys=[(group, "action")],
                              distribution_class=torch.distributions.Categorical,
                              return_log_prob=True)


def collect_rate(env, frames: int, per_batch: int) -> float:
    from torchrl.collectors import Collector

    policy = mappo_policy(env)
    collector = Collector(env, policy, frames_per_batch=per_batch, total_frames=frames,
                          auto_register_policy_transforms=False)
    t0, n = time.perf_counter(), 0
    for td in collector:
        n += td.numel()
    dt = time.perf_counter() - t0
    collector.shutdown()
    return n / dt


def torchrl_row(args) -> tuple[float, float]:
    from torchrl.envs import PettingZooWrapper

    import uavswarm
    from uavswarm.torchrl_env import SwarmTorchEnv

    batched = collect_rate(SwarmTorchEnv(args.batch, intruders=3), args.batch * args.steps,
                           args.batch * args.steps // 4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        single = collect_rate(PettingZooWrapper(uavswarm.collectors_parallel_env(intruders=3)),
                              args.single_frames, args.single_frames // 4)
    return batched, single


def sb3_row(args) -> tuple[tuple[float, float], tuple[float, float]]:
    """``((adapter, python envs) learn rates, (adapter, python envs) rollout rates)``: env steps
    per second of the whole ``PPO.learn``, and of its rollouts alone (the time between SB3's
    ``on_rollout_start`` and ``on_rollout_end`` callbacks: the policy's forward passes, the
    buffer and the env, without PPO's updates, which cost the same on both sides)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    from uavswarm.sb3 import CollectorSB3VecEnv

    class RolloutClock(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.seconds, self._t0 = 0.0, 0.0

        def _on_rollout_start(self) -> None:
            self._t0 = time.perf_counter()

        def _on_rollout_end(self) -> None:
            self.seconds += time.perf_counter() - self._t0

        def _on_step(self) -> bool:
            return True

    def rates(venv, total: int) -> tuple[float, float]:
        model = PPO("MlpPolicy", venv, n_steps=args.sb3_steps, batch_size=256, n_epochs=2,
                    seed=0, verbose=0)
        clock = RolloutClock()
        t0 = time.perf_counter()
        model.learn(total, callback=clock)
        return (model.num_timesteps / (time.perf_counter() - t0),
                model.num_timesteps / clock.seconds)

    n = args.sb3_envs
    total = n * args.sb3_steps * args.sb3_iterations
    adapter = rates(CollectorSB3VecEnv(n, intruders=3), total)
    python_envs = rates(make_vec_env("uavswarm/Collector-v0", n_envs=n, seed=0,
                                     env_kwargs={"intruders": 3}), total)
    return (adapter[0], python_envs[0]), (adapter[1], python_envs[1])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=["torchrl", "sb3"], default=None)
    ap.add_argument("--batch", type=int, default=1024, help="rows of SwarmTorchEnv")
    ap.add_argument("--steps", type=int, default=40, help="slots collected per row")
    ap.add_argument("--single-frames", type=int, default=2000,
                    help="frames collected from PettingZooWrapper")
    ap.add_argument("--sb3-envs", type=int, default=64)
    ap.add_argument("--sb3-steps", type=int, default=64, help="PPO n_steps")
    ap.add_argument("--sb3-iterations", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    if args.only in (None, "torchrl"):
        fast, slow = torchrl_row(args)
        print(f"TorchRL MAPPO collection: SwarmTorchEnv(B={args.batch}) {fast:,.0f} env-steps/s, "
              f"PettingZooWrapper {slow:,.0f} env-steps/s, ratio {fast / slow:.1f}x")
    if args.only in (None, "sb3"):
        for what, (fast, slow) in zip(("learn", "rollouts of learn"), sb3_row(args)):
            print(f"SB3 PPO {what}: CollectorSB3VecEnv(N={args.sb3_envs}) {fast:,.0f} "
                  f"env-steps/s, make_vec_env(n_envs={args.sb3_envs}) {slow:,.0f} env-steps/s, "
                  f"ratio {fast / slow:.1f}x")


if __name__ == "__main__":
    main()

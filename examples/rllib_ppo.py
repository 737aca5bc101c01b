"""RLlib PPO on the ParallelEnv through RLlib's own ``ParallelPettingZooEnv``: one policy for
the collectors, one for the intruders, trained together for a few iterations.

RLlib pins an older gymnasium than the project's other clients, so it lives in a venv of its own
(``pip install -e ".[rllib]"`` there)::

    python examples/rllib_ppo.py --iterations 2

No adapter is needed: on an episode's last step every live agent is terminated (none
truncated), so RLlib's ``__all__`` is True exactly then, and ``render()`` takes the mode RLlib
passes.
"""

from __future__ import annotations

import argparse

import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

import uavswarm


def policy_of(agent_id, *args, **kwargs) -> str:
    """The agent's group: ``datacollector_3`` → ``"datacollector"``, ``intruder_0`` →
    ``"intruder"``."""
    return agent_id.rsplit("_", 1)[0]


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("--intruders", type=int, default=2)
    ap.add_argument("--batch", type=int, default=400, help="env steps per iteration")
    args = ap.parse_args(argv)
    register_env("uavswarm", lambda c: ParallelPettingZooEnv(uavswarm.parallel_env(**c)))
    ray.init(num_cpus=1, include_dashboard=False, ignore_reinit_error=True,
             log_to_driver=False)
    config = (
        PPOConfig()
        .environment("uavswarm", env_config={"intruders": args.intruders,
                                             "intruder_reward": "pursue"})
        .env_runners(num_env_runners=0)
        .multi_agent(policies={"datacollector", "intruder"}, policy_mapping_fn=policy_of)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={
            "datacollector": RLModuleSpec(), "intruder": RLModuleSpec()}))
        .training(train_batch_size_per_learner=args.batch, minibatch_size=100, num_epochs=2)
    )
    algo = config.build_algo()
    results = []
    try:
        for i in range(args.iterations):
            r = algo.train()
            runners = r["env_runners"]
            row = {"iteration": i + 1, "episodes": runners.get("num_episodes"),
                   "episode_len_mean": runners.get("episode_len_mean"),
                   "module_returns": runners.get("module_episode_returns_mean")}
            print(row)
            results.append(row)
    finally:
        algo.stop()
        ray.shutdown()
    return results


if __name__ == "__main__":
    main()

"""Stable-Baselines3 PPO through SuperSuit's PettingZoo pipeline, unchanged: the collectors-only
ParallelEnv (the env plays the intruders, so every agent has the collector's spaces and no
padding mixes them), ``pettingzoo_env_to_vec_env_v1`` and ``concat_vec_envs_v1(...,
base_class="stable_baselines3")``, then ``PPO``.

    pip install -e ".[sb3]"
    python examples/sb3_supersuit.py --timesteps 20000
    python examples/sb3_supersuit.py --timesteps 256      # a smoke run (CI)

With several collectors, which can end apart, add ``supersuit.black_death_v3`` first
(``pettingzoo_env_to_vec_env_v1`` needs every agent alive until the episode's end).  SuperSuit
3.11's ``ConcatVecEnv`` has no ``seed()``, which ``PPO(seed=...)`` and its own SB3 wrapper's
``reset(seed=...)`` call: the example seeds torch with ``set_random_seed`` and the env by one
seeded reset of the ``ConcatVecEnv`` inside (``venv.venv.reset(seed=...)``); the env's later
unseeded resets continue that seed's stream.
"""

from __future__ import annotations

import argparse

import supersuit as ss
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

import uavswarm
from agents.baselines import intruder_policy


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=20_000)
    ap.add_argument("--copies", type=int, default=4, help="concat_vec_envs_v1 copies")
    ap.add_argument("--intruder-policy", default="random_walk")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    # a scripted name or a checkpoint, read for the world it is given
    par = uavswarm.collectors_parallel_env(
        lambda cfg: intruder_policy(args.intruder_policy, cfg), intruders=3)
    venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(par), args.copies,
                                 num_cpus=0, base_class="stable_baselines3")
    set_random_seed(args.seed)
    venv.venv.reset(seed=args.seed)  # SuperSuit's SB3 wrapper cannot pass a seed on
    n_steps = max(16, min(512, args.timesteps // args.copies))
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=min(64, n_steps * args.copies),
                verbose=0)
    model.learn(total_timesteps=args.timesteps)
    out = {"timesteps": model.num_timesteps, "envs": venv.num_envs}
    print(out)
    venv.close()
    return out


if __name__ == "__main__":
    main()

"""Stable-Baselines3 PPO on the collector's Gymnasium view, unchanged: ``check_env``, SB3's own
``make_vec_env`` on ``"uavswarm/Collector-v0"``, ``PPO(seed=...)``, then greedy evaluation.

    pip install -e ".[sb3]"
    python examples/sb3_ppo_collector.py                     # 50k steps, a few minutes on a CPU
    python examples/sb3_ppo_collector.py --timesteps 512     # a smoke run (CI)
    python examples/sb3_ppo_collector.py --batched --n-envs 64   # one core for all sub-envs

``--batched`` trains on ``uavswarm.sb3.CollectorSB3VecEnv`` (SB3's ``VecEnv`` over one batched
core) instead of ``make_vec_env``'s N Python envs; everything else is the same.

Intruders random-walk (the paper's).  The printed causes are ``uavswarm.CAUSES`` names of the
numeric ``info["cause"]``.
"""

from __future__ import annotations

import argparse
from collections import Counter

import gymnasium
import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.env_util import make_vec_env

import uavswarm


def evaluate(model, episodes: int, seed: int, **world) -> dict:
    """Greedy episodes of ``model``: success rate, mean return and the causes of ending."""
    env = gymnasium.make("uavswarm/Collector-v0", **world)
    causes, returns = Counter(), []
    for e in range(episodes):
        obs, info = env.reset(seed=seed + e)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, done, truncated, info = env.step(int(action))
            total += reward
            done = done or truncated
        causes[uavswarm.CAUSES[info["cause"]]] += 1
        returns.append(total)
    return {"success_rate": causes["goal"] / episodes, "mean_return": float(np.mean(returns)),
            "causes": dict(causes)}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=50_000)
    ap.add_argument("--n-envs", type=int, default=4)
    ap.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batched", action="store_true", help="CollectorSB3VecEnv, one core")
    args = ap.parse_args(argv)
    check_env(uavswarm.CollectorGymEnv())
    if args.batched:
        from uavswarm.sb3 import CollectorSB3VecEnv

        venv = CollectorSB3VecEnv(args.n_envs)
    else:
        venv = make_vec_env("uavswarm/Collector-v0", n_envs=args.n_envs, seed=args.seed)
    n_steps = max(16, min(512, args.timesteps // args.n_envs))
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=min(64, n_steps * args.n_envs),
                seed=args.seed, verbose=0)
    before = evaluate(model, args.episodes, seed=10_000)
    model.learn(total_timesteps=args.timesteps)
    after = evaluate(model, args.episodes, seed=10_000)
    print(f"before training: {before}")
    print(f"after {args.timesteps} steps: {after}")
    return {"before": before, "after": after}


if __name__ == "__main__":
    main()

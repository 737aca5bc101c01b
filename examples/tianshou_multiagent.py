"""Tianshou's multi-agent pipeline on the collectors-only AEC view: the env plays the intruders
(the paper's random walk; ``agents.baselines.Pursuer``, a policy object, or
``agents.baselines.intruder_policy(path, cfg)`` for a checkpoint), so every agent Tianshou sees
is a collector with the same spaces, as its ``PettingZooEnv`` asks, and no padding mixes
collectors and intruders. A ``MultiAgentPolicy`` gives every collector its own policy, and
Tianshou's ``Collector`` fills a replay buffer over whole episodes.

    pip install -e ".[tianshou]"
    python examples/tianshou_multiagent.py --episodes 20

Every agent's info has the same numeric keys on every step, so the buffer holds no NaN
(Tianshou refuses a buffer with NaNs: a key missing on some steps becomes NaN there).  The
policies here act at random; any Tianshou algorithm's policy can stand in for one of them.
"""

from __future__ import annotations

import argparse

import numpy as np
from tianshou.algorithm.multiagent.marl import MultiAgentPolicy
from tianshou.algorithm.random import MARLRandomDiscreteMaskedOffPolicyAlgorithm as Random
from tianshou.data import Collector, VectorReplayBuffer
from tianshou.env import DummyVectorEnv, PettingZooEnv

import uavswarm


def make_env(intruders: int, collectors: int = 2) -> PettingZooEnv:
    return PettingZooEnv(uavswarm.collectors_env(collectors=collectors, intruders=intruders))


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20, help="episodes to collect")
    ap.add_argument("--envs", type=int, default=2, help="Tianshou's DummyVectorEnv size")
    ap.add_argument("--intruders", type=int, default=2)
    args = ap.parse_args(argv)
    env = make_env(args.intruders)
    policy = MultiAgentPolicy({a: Random.Policy(env.action_space) for a in env.agents})
    venv = DummyVectorEnv([lambda: make_env(args.intruders)] * args.envs)
    buffer = VectorReplayBuffer(20_000, args.envs)
    collector = Collector(policy, venv, buffer)
    collector.reset()
    stats = collector.collect(n_episode=args.episodes)
    batch, _ = buffer.sample(0)
    out = {"episodes": stats.n_collected_episodes, "steps": stats.n_collected_steps,
           "buffer_has_nan": bool(buffer.hasnull()),
           "causes_seen": sorted({uavswarm.CAUSES[c] for c in np.unique(batch.info.cause) if c})}
    print(out)
    return out


if __name__ == "__main__":
    main()

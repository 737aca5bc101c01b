"""Checks shared by the tests of the sensed frames (relative, ego, ego_cpa): the PettingZoo
env of a frame passes the API test with every observation inside its space, and the scripted
`Avoider` flies the same tasks in several frames."""

from __future__ import annotations

from pettingzoo.test import parallel_api_test

import uavswarm
from agents.baselines import Avoider, Pursuer
from agents.rollout import rollout
from uavswarm import TaskSampler, WorldConfig


def check_env_of_frame(kw: dict, seeds: int = 3) -> None:
    """``parallel_api_test`` on ``uavswarm.parallel_env(**kw)``, then random episodes whose
    every observation must lie in its agent's observation space."""
    parallel_api_test(uavswarm.parallel_env(**kw), num_cycles=60)
    env = uavswarm.parallel_env(**kw)
    for seed in range(seeds):
        obs, _ = env.reset(seed=seed)
        while env.agents:
            for agent, o in obs.items():
                assert env.observation_space(agent).contains(o), (agent, o)
            obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})


def avoider_runs(frames: tuple[str, ...]) -> dict:
    """The `Avoider` against pursuing intruders on the same 4 tasks (5 episodes each, seed 7)
    in each sensed frame: ``{frame: Rollout}``."""
    tasks = TaskSampler(WorldConfig()).sample(4, 2)
    runs = {}
    for frame in frames:
        cfg = WorldConfig(sensed_frame=frame, intruders=6, sensing_range=20.0)
        runs[frame] = rollout(cfg, tasks, Avoider(cfg), 5, 7, intruder_policies=Pursuer(cfg))
    return runs

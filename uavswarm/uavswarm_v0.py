"""``uavswarm_v0``: the env under its versioned name (MPE2's pattern); see ``swarm_env``."""

from .swarm_env import env, parallel_env, raw_env, register

__all__ = ["env", "parallel_env", "raw_env", "register"]

"""The policy protocol used everywhere in uavswarm.

A policy maps a batch of *one agent's* observations to a batch of actions, seeded by the caller:

    actions = policy.act(obs, rng)      # obs [B, D] float32 -> actions [B] int64

Decentralised by construction: the policy sees only the observation of the agent it plays.
Anything with such an ``act`` method is a policy (a checkpoint's ``agents.policy.TorchPolicy``,
a scripted one of ``agents.baselines``, the random walk below), and ``agents.rollout.rollout``
plays any of them, as the collector or as intruders.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from uavswarm.wrappers import RandomWalk


@runtime_checkable
class Policy(Protocol):
    """``act(obs [B, D], rng) -> actions [B]`` (int64)."""

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...


# The world's model owns the paper's random walk (uavswarm must not import agents); this is the
# same class under the name the agents package uses.
RandomWalkPolicy = RandomWalk

"""The policy protocol used everywhere in uavswarm.

A policy maps a batch of *one agent's* observations to a batch of actions, seeded by the caller:

    actions = policy.act(obs, rng)      # obs [B, D] float32 -> actions [B] int64

Decentralised by construction: the policy sees only the observation of the agent it plays.
Anything with such an ``act`` method is a policy (a learned torch policy, a scripted one, the
random walk below).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from uavswarm.config import WorldConfig
from uavswarm.core import random_walk_actions


@runtime_checkable
class Policy(Protocol):
    """``act(obs [B, D], rng) -> actions [B]`` (int64)."""

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...


class RandomWalkPolicy:
    """The paper's intruder: a fresh uniform heading every slot, whatever it observes.

    Args:
        cfg: the world (its ``intruder_headings`` is the size of the action space).
    """

    def __init__(self, cfg: WorldConfig | None = None) -> None:
        self.cfg = cfg or WorldConfig()

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        obs = np.asarray(obs)
        return random_walk_actions(rng, (obs.shape[0],), self.cfg).astype(np.int64)

    def __repr__(self) -> str:
        return f"RandomWalkPolicy(headings={self.cfg.intruder_headings})"

"""Intruders that play a given policy in a fraction of the episodes and the paper's random walk
in the others: a task distribution for robust collector training (``uavswarm train
--intruder-policy SPEC --intruder-mix P``), in which the collector meets adversarial intruders
in some episodes and the paper's traffic in the rest.

:class:`EpisodeMixture` is an ``agents.protocol.Policy`` for every intruder of a world.  At the
first slot of every episode (the intruders' observed time t/T is 0) it draws, from the caller's
generator, whether that episode's intruders play ``policy`` (probability ``fraction``); every
intruder of an episode plays the same side until the episode's next first slot.  Rows are
``b·N + i`` (episode b, intruder i), as ``agents.rollout`` and the env views give them.  The
walking side draws ``uavswarm.core.random_walk_actions``, the paper's per-episode walk (a world
with ``intruder_paths = "per_task"`` walks its tasks' own paths only without this policy).
"""

from __future__ import annotations

import numpy as np

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import random_walk_actions
from uavswarm.layout import observation_layout

from .protocol import Policy


class EpisodeMixture:
    """``policy`` in a ``fraction`` of the episodes, the random walk in the others (module
    docstring).  ``fraction`` 1 is ``policy`` alone, 0 the random walk alone."""

    def __init__(self, cfg: WorldConfig, policy: Policy, fraction: float) -> None:
        if not 0 <= fraction <= 1:
            raise ConfigError(f"the adversarial fraction must be in [0, 1], got {fraction!r}")
        if cfg.intruders == 0:
            raise ConfigError("EpisodeMixture needs intruders ([world] intruders = 0)")
        self.cfg, self.policy, self.fraction = cfg, policy, float(fraction)
        self._time = observation_layout(cfg, "intruder").time.start
        self.adversarial = np.zeros(0, bool)
        """[B] the episodes (rows b) whose intruders play ``policy`` now."""

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        obs = np.asarray(obs)
        N = self.cfg.intruders
        if len(obs) % N:
            raise ConfigError(f"EpisodeMixture plays all {N} intruders of every episode, got "
                              f"{len(obs)} observations")
        B = len(obs) // N
        if len(self.adversarial) != B:
            self.adversarial = np.zeros(B, bool)
        first = obs[::N, self._time] == 0  # an episode's first slot
        self.adversarial[first] = rng.random(int(first.sum())) < self.fraction
        out = random_walk_actions(rng, (len(obs),), self.cfg).astype(np.int64)
        mine = np.repeat(self.adversarial, N)
        if mine.any():
            out[mine] = np.asarray(self.policy.act(obs, rng), np.int64)[mine]
        return out

    def __repr__(self) -> str:
        return f"EpisodeMixture({self.policy!r}, fraction={self.fraction:g})"


__all__ = ["EpisodeMixture"]

"""Views of the ParallelEnv: some agents played by given policies; single-agent Gymnasium envs.

Both are views of the same :class:`~uavswarm.core.Core` (through :class:`UAVSwarmEnv`): they
choose actions for the scripted agents and filter the dicts, nothing more.

A policy is anything with ``act(obs [B, D], rng) -> actions [B]`` (``agents.protocol.Policy``).
The paper's random-walk intruder is part of the world's model, so ``uavswarm`` defines it (it
does not import ``agents``): :func:`uavswarm.core.random_walk_actions` is the one
implementation, :class:`RandomWalk` the same draw as a policy.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium.envs.registration import EnvSpec
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper

from .config import ConfigError, WorldConfig
from .core import random_walk_actions
from .seeding import SCRIPT_STREAM, check_seed, stream
from .swarm_env import (
    COLLECTOR_GROUP,
    INTRUDER_GROUP,
    UAVSwarmEnv,
    UnknownAgentError,
    check_discrete_action,
    renamed,
    unknown_agent_message,
)


class RandomWalk:
    """The paper's intruder as a policy: a fresh uniform heading every slot.

    ``act(obs [n, D], rng)`` is ``random_walk_actions(rng, (n,), cfg)``: [n] int64 heading
    actions; the observations are not read.  In a world with ``intruder_paths="per_task"``,
    :class:`ScriptedAgents` does not call it: it leaves those agents' actions out, and the env
    plays the task's own walk for them (docs/model.md §7)."""

    def __init__(self, cfg: WorldConfig | None = None) -> None:
        self.cfg = cfg or WorldConfig()

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return random_walk_actions(rng, (np.asarray(obs).shape[0],), self.cfg)

    def __repr__(self) -> str:
        return f"RandomWalk(headings={self.cfg.intruder_headings})"


class FlyStraight:
    """A collector flying straight on: every slot the action of the smallest turn (``0`` with
    the default turns).  The env plays it for a collector whose action is missing; from its
    start (heading π/4 from (0, 0)) it flies the diagonal into the final area.
    ``act(obs [n, D], rng)`` reads neither the observations nor ``rng``."""

    def __init__(self, cfg: WorldConfig | None = None) -> None:
        self.cfg = cfg or WorldConfig()
        self.action = int(np.argmin(np.abs(self.cfg.turn_angles)))

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return np.full(np.asarray(obs).shape[0], self.action, np.int64)

    def __repr__(self) -> str:
        return "FlyStraight()"


def resolve_intruder_policy(which: Any, cfg: WorldConfig, *, name: str | None = None) -> Any:
    """An intruder policy for world ``cfg`` from ``which``: ``"random_walk"`` or None (the
    paper's, :class:`RandomWalk`), any object with ``act(obs, rng)`` (returned as it is), or a
    factory called with ``cfg`` that returns one (a class such as ``agents.baselines.Pursuer``).
    A factory that raises, or returns no policy, is one ``ConfigError`` line naming it
    (``name``, e.g. the import path it was read from; default its ``repr``), the factory's own
    exception chained.

    The world does not import the learners (``agents``): scripted policies by name, checkpoints'
    paths and import paths are read by ``agents.baselines.intruder_policy``, which gives a
    policy to pass here."""
    if which is None or (isinstance(which, str) and which == "random_walk"):
        return RandomWalk(cfg)
    if callable(getattr(which, "act", None)) and not isinstance(which, type):
        return which
    if callable(which):
        label = repr(which if name is None else name)
        factory = getattr(which, "__name__", type(which).__name__)
        try:
            policy = which(cfg)
        except Exception as e:  # the caller's code: its failure, in one line
            raise ConfigError(f"intruder_policy {label}: {factory}(cfg) failed: "
                              f"{type(e).__name__}: {e}") from e
        if not callable(getattr(policy, "act", None)):
            raise ConfigError(f"intruder_policy {label}: {factory}(cfg) returned "
                              f"{type(policy).__name__}, which has no act(obs, rng)")
        return policy
    raise ConfigError(f"intruder_policy must be 'random_walk', a policy with act(obs, rng) or a "
                      f"factory called with the world (e.g. agents.baselines.Pursuer), got "
                      f"{which!r}; a scripted name, a checkpoint's path or an import path is "
                      "read by agents.baselines.intruder_policy(which, cfg)")


class ScriptedAgents(BaseParallelWrapper):
    """A ParallelEnv in which ``policies`` play their agents; only the others are exposed.

    Each step, every live scripted agent acts from its own observation; agents that share one
    policy object are batched into one ``act`` call (``[n, D]`` in, ``[n]`` out, in
    ``possible_agents`` order).  The policies draw from one generator: ``seed`` seeds it at
    construction, and ``reset(seed=s)`` reseeds it from ``s`` (child stream ``SCRIPT_STREAM``),
    so a seeded reset makes the whole episode reproducible.  An action given for a scripted
    agent is an error.  When every exposed agent has ended the wrapper's episode is over
    (``agents`` is empty) even if scripted agents still fly; reset it to go on.

    Args:
        env: a ParallelEnv (usually :class:`UAVSwarmEnv`).
        policies: agent name → policy.
        seed: seed of the policies' generator until the first seeded reset.
    """

    def __init__(self, env: ParallelEnv, policies: Mapping[str, Any],
                 seed: int | None = None) -> None:
        super().__init__(env)
        for agent, policy in policies.items():
            if agent not in env.possible_agents:
                raise UnknownAgentError("policy given for " + unknown_agent_message(
                    agent, env.possible_agents))
            if not callable(getattr(policy, "act", None)):
                raise ConfigError(f"the policy for {agent} has no act(obs, rng) method: "
                                  f"{policy!r}")
        self.policies = dict(policies)
        self.possible_agents = [a for a in env.possible_agents if a not in self.policies]
        if not self.possible_agents:
            raise ConfigError("every agent is scripted: nothing is left to expose")
        self.agents: list[str] = []
        self.metadata = env.metadata
        self.render_mode = getattr(env, "render_mode", None)
        seed = check_seed(seed)
        self._rng = None if seed is None else np.random.default_rng(seed)
        self._obs: dict[str, np.ndarray] = {}
        groups: dict[int, list[str]] = {}
        # in a per_task world the env itself plays the task's walk for an action left out
        per_task = getattr(env.unwrapped, "cfg", None) is not None \
            and env.unwrapped.cfg.intruder_paths == "per_task"
        for agent in env.possible_agents:
            if agent in self.policies and not (
                    per_task and isinstance(self.policies[agent], RandomWalk)):
                groups.setdefault(id(self.policies[agent]), []).append(agent)
        self._groups = list(groups.values())

    @property
    def scripted(self) -> list[str]:
        """Names of the agents the wrapper plays."""
        return [a for a in self.env.possible_agents if a in self.policies]

    def _mine(self, d: dict) -> dict:
        return {k: v for k, v in d.items() if k not in self.policies}

    def reset(self, seed: int | None = None, options: dict | None = None):
        seed = check_seed(seed)
        obs, infos = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._rng = stream(seed, SCRIPT_STREAM)
        elif self._rng is None:
            self._rng = np.random.default_rng()
        self._obs = {a: obs[a] for a in self.policies if a in obs}
        self.agents = [a for a in self.env.agents if a not in self.policies]
        return self._mine(obs), self._mine(infos)

    def step(self, actions: Mapping[str, Any]):
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict agent -> action, "
                             f"got {type(actions).__name__}")
        for agent in actions:
            if agent in self.policies:
                raise ValueError(f"{agent} is played by ScriptedAgents "
                                 f"({self.policies[agent]!r}); do not pass its action")
            if agent not in self.possible_agents:
                raise UnknownAgentError(unknown_agent_message(agent, self.possible_agents))
        for agent in self.agents:  # check before the policies draw from the generator
            space = self.env.action_space(agent)
            if agent in actions and isinstance(space, gymnasium.spaces.Discrete):
                check_discrete_action(agent, actions[agent], space)
        if not self.agents:
            warnings.warn("step() called with no live agents (the episode is over); "
                          "call reset()", stacklevel=2)
            return {}, {}, {}, {}, {}
        full = dict(actions)
        live = set(self.env.agents)
        for group in self._groups:
            group = [a for a in group if a in live]
            if not group:
                continue
            policy = self.policies[group[0]]
            batch = np.stack([np.asarray(self._obs[a]) for a in group])
            acts = np.asarray(policy.act(batch, self._rng))
            if acts.shape != (len(group),):
                raise ValueError(f"{policy!r}.act returned shape {list(acts.shape)} for "
                                 f"{len(group)} observations; expected [{len(group)}]")
            for agent, act in zip(group, acts):
                full[agent] = act.item() if isinstance(act, np.generic) else act
        obs, rewards, terms, truncs, infos = self.env.step(full)
        self._obs |= {a: obs[a] for a in self.policies if a in obs}
        self.agents = [a for a in self.env.agents if a not in self.policies]
        return (self._mine(obs), self._mine(rewards), self._mine(terms), self._mine(truncs),
                self._mine(infos))


def with_random_intruders(env: ParallelEnv, seed: int | None = None) -> ScriptedAgents:
    """``env`` with every intruder played by the paper's random walk (collectors exposed)."""
    return with_intruders(env, "random_walk", seed=seed)


def with_intruders(env: ParallelEnv, intruder_policy: Any = "random_walk",
                   seed: int | None = None) -> ScriptedAgents:
    """``env`` with every intruder played by one policy (:func:`resolve_intruder_policy`:
    ``"random_walk"``, a policy object or a factory of one, called once per step on all
    intruders' observations); only the collectors are exposed."""
    policy = resolve_intruder_policy(intruder_policy, env.unwrapped.cfg)
    return ScriptedAgents(env, {a: policy for a in env.possible_agents
                                if a.startswith(INTRUDER_GROUP + "_")}, seed=seed)


def collectors_parallel_env(intruder_policy: Any = "random_walk", *, seed: int | None = None,
                            **config: Any) -> ScriptedAgents:
    """The collectors-only ParallelEnv: a :class:`UAVSwarmEnv` of ``config`` (WorldConfig
    fields, ``intruders`` their number, ...) whose intruders the env plays with
    ``intruder_policy`` (:func:`with_intruders`; the paper's random walk by default).  Every
    exposed agent is a collector with the same spaces, so clients that need one space for all
    agents (Tianshou's ``PettingZooEnv``, SuperSuit's vector envs, shared policies) need no
    padding that would mix collectors and intruders; the world is the same
    (the intruders fly, sense and collide as in ``parallel_env``)."""
    return with_intruders(UAVSwarmEnv(**config), intruder_policy, seed=seed)


def collectors_env(intruder_policy: Any = "random_walk", *, seed: int | None = None,
                   **config: Any):
    """The AEC view of :func:`collectors_parallel_env` (PettingZoo's ``parallel_to_aec``,
    order-enforced), for clients that take AEC envs (Tianshou's ``PettingZooEnv``)."""
    from pettingzoo.utils.conversions import parallel_to_aec
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    return OrderEnforcingWrapper(parallel_to_aec(collectors_parallel_env(
        intruder_policy, seed=seed, **config)))


class AgentGymEnv(gymnasium.Env):
    """One agent's view as a Gymnasium env; every other agent is scripted.

    The other agents are played by ``policies`` where it names them, else by the defaults:
    intruders by the paper's random walk (:class:`RandomWalk`), collectors by
    :class:`FlyStraight` (the env's own play for a collector without an action: straight on,
    along the start's diagonal into the final area), so an intruder's view needs no
    ``policies`` (``AgentGymEnv(agent="intruder_0")``).  The episode is the agent's, with the
    flags the ParallelEnv gives it: a collector's ends when it ends (goal, collision or lost:
    terminated; the horizon: truncated), an intruder's when the world does (its last collector
    ended: truncated when that was the horizon).  ``spec.max_episode_steps`` is the horizon
    when the env is made by ``gymnasium.make`` (see :attr:`spec`).  ``reset(seed=s)`` makes
    the episode reproducible (the env, the task and the scripted agents all follow ``s``).

    Args:
        env: a :class:`UAVSwarmEnv` (or a ParallelEnv with the same agents) to view; if
            ``None``, one is built from ``render_mode`` and ``config``.
        agent: the agent this env controls (e.g. ``"intruder_0"``, to train an intruder).
        policies: agent name → policy for the agents other than ``agent`` (the others: the
            defaults above).
        render_mode: ``"rgb_array"``, ``"human"`` or ``None`` (only with ``env=None``).
        **config: ``UAVSwarmEnv`` arguments (WorldConfig fields, ``tasks``, ...).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 5}
    _spec: EnvSpec | None = None

    @property
    def spec(self) -> EnvSpec | None:
        """Gymnasium's ``EnvSpec`` (set by ``gymnasium.make``; ``None`` for an env built
        directly), with ``max_episode_steps`` = the world's horizon T when it gives none: the
        env truncates every episode at T itself, so the registration gives no
        ``max_episode_steps`` (``make`` would wrap a ``TimeLimit`` of the default T around a
        world made with another ``horizon``) and the spec reports this world's."""
        spec = self._spec
        if spec is None or spec.max_episode_steps is not None:
            return spec
        return dataclasses.replace(spec, max_episode_steps=self.world.cfg.horizon)

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        self._spec = value

    def __init__(self, env: ParallelEnv | None = None, *, agent: str,
                 policies: Mapping[str, Any] | None = None, render_mode: str | None = None,
                 **config: Any) -> None:
        if env is None:
            env = UAVSwarmEnv(render_mode=render_mode, **config)
        elif config or render_mode is not None:
            raise ConfigError("give either env or its config / render_mode, not both")
        if agent not in env.possible_agents:
            raise UnknownAgentError(unknown_agent_message(agent, env.possible_agents))
        policies = dict(policies or {})
        if agent in policies:
            raise ConfigError(f"{agent} is the agent this env controls; it cannot be scripted")
        cfg = env.unwrapped.cfg
        walk, straight = RandomWalk(cfg), FlyStraight(cfg)
        for other in env.possible_agents:
            if other != agent and other not in policies:
                policies[other] = walk if other.startswith(INTRUDER_GROUP + "_") else straight
        self.par_env = ScriptedAgents(env, policies)
        self.agent = agent
        self.observation_space = env.observation_space(agent)
        self.action_space = env.action_space(agent)
        self.render_mode = env.render_mode

    @property
    def world(self) -> UAVSwarmEnv:
        """The underlying :class:`UAVSwarmEnv` (its ``core``, ``task``, ``cfg``)."""
        return self.par_env.unwrapped

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self.par_env.reset(seed=seed, options=options)
        return obs[self.agent], infos[self.agent]

    def step(self, action):
        if self.agent not in self.par_env.agents:
            raise RuntimeError(f"step() after {self.agent}'s episode ended; call reset()")
        obs, rewards, terms, truncs, infos = self.par_env.step({self.agent: action})
        a = self.agent
        return obs[a], rewards[a], terms[a], truncs[a], infos[a]

    def render(self):
        return self.par_env.render()

    def close(self) -> None:
        self.par_env.close()


class CollectorGymEnv(AgentGymEnv):
    """A single collector's view as a Gymnasium env (``uavswarm/Collector-v0``): an
    :class:`AgentGymEnv` whose agent must be a collector (``"datacollector_0"`` by default).

    ``gymnasium.make_vec("uavswarm/Collector-v0", num_envs=N,
    vectorization_mode="vector_entry_point")`` runs N of these on one batched core
    (:class:`uavswarm.vector.CollectorVectorEnv`)."""

    def __init__(self, env: ParallelEnv | None = None, *,
                 policies: Mapping[str, Any] | None = None, agent: str = "datacollector_0",
                 render_mode: str | None = None, **config: Any) -> None:
        if not isinstance(agent, str) or not agent.startswith(COLLECTOR_GROUP + "_"):
            hint = f"; did you mean {renamed(agent)!r}?" if renamed(agent) else ""
            raise UnknownAgentError(f"agent must be one of the collectors "
                                    f"({COLLECTOR_GROUP}_<c>), got {agent!r}{hint}")
        super().__init__(env, agent=agent, policies=policies, render_mode=render_mode,
                         **config)


def register() -> None:
    """Register ``uavswarm/Collector-v0`` with Gymnasium (idempotent): ``gymnasium.make`` gives
    a :class:`CollectorGymEnv`, ``gymnasium.make_vec(..., vectorization_mode=
    "vector_entry_point")`` a :class:`uavswarm.vector.CollectorVectorEnv` (one batched core)."""
    if "uavswarm/Collector-v0" not in gymnasium.registry:
        gymnasium.register("uavswarm/Collector-v0", entry_point=f"{__name__}:CollectorGymEnv",
                           vector_entry_point=f"{__package__}.vector:make_vec_env")

"""The batched Gymnasium face: :class:`CollectorVectorEnv`, N collector episodes on one ``Core``.

``gymnasium.make_vec("uavswarm/Collector-v0", num_envs=N, vectorization_mode="vector_entry_point")``
returns it (``"sync"`` and ``"async"`` still give Gymnasium's own vectorisers over N
:class:`~uavswarm.wrappers.CollectorGymEnv`).  Sub-env b is row b of a ``Core`` with B = N, so
one ``step`` is one vectorised ``Core.step`` instead of N Python envs: no loop over the
sub-envs, except at ``reset`` (one task per row).

Autoreset (``autoreset_mode``, Gymnasium's ``AutoresetMode``; ``env.autoreset_mode`` and
``metadata["autoreset_mode"]`` say which):

- ``NEXT_STEP`` (the default, Gymnasium's): the step in which sub-env b's collector ends
  returns that episode's last observation, reward and ``terminated`` or ``truncated`` True;
  the *next* ``step`` ignores b's action and returns b's new episode's first observation with
  reward 0 and both flags False.
- ``SAME_STEP`` (TorchRL's ``GymWrapper`` and Stable-Baselines3's convention): the ending step
  returns the ending episode's reward and flags with the *new* episode's first observation and
  infos; the last observation is ``infos["final_obs"][b]`` and its infos
  ``infos["final_info"]`` (arrays with ``_key`` masks), as Gymnasium's ``SyncVectorEnv`` gives
  them.
- ``DISABLED``: nothing restarts by itself; an ended sub-env stays frozen (reward 0, both flags
  False) until ``reset(options={"reset_mask": m})`` restarts the sub-envs in ``m``.

An autoreset (and a ``reset_mask``) restarts the row on its task with fresh intruders
(``Core.reset(rows=...)``); ``reset()`` draws new tasks for every sub-env.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium.envs.registration import EnvSpec
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .config import ConfigError, known_keys
from .core import DEADLINE, Core
from .seeding import SCRIPT_STREAM, SEED_STREAM, check_seed, stream
from .swarm_env import (
    ENV_KEYS,
    INFO_KEYS,
    UAVSwarmEnv,
    UnknownAgentError,
    check_arguments,
    renamed,
    unknown_agent_message,
)
from .wrappers import FlyStraight, RandomWalk


class CollectorVectorEnv(VectorEnv):
    """N single-collector episodes as one Gymnasium ``VectorEnv``, stepped by one batched core.

    Each sub-env is what :class:`~uavswarm.wrappers.CollectorGymEnv` is for one episode: the
    collector ``agent`` acts, every other agent is played — intruders by the paper's random
    walk (``Core.intruder_walk``: the core's own generator, or the task's walk with
    ``intruder_paths="per_task"``, where a ``RandomWalk`` policy also means the task's walk)
    unless ``policies`` gives them a policy, other collectors (``collectors > 1``) by the
    policy ``policies`` gives them, else straight on (:class:`~uavswarm.wrappers.FlyStraight`,
    as ``CollectorGymEnv``).  Agents that share one policy object are batched into one
    ``act(obs [N·n, D], rng)`` call.  A sub-env's episode ends when its collector ends:
    ``terminated`` (goal, collision, lost) or ``truncated`` (the horizon, a time limit;
    ``info["cause"]`` says ``deadline``).

    Spaces: ``single_observation_space`` / ``single_action_space`` are the collector's
    (``Box`` [D_c] float32, ``Discrete(n_actions)``); ``observation_space`` is [N, D_c],
    ``action_space`` ``MultiDiscrete`` [N].

    Seeding: ``reset(seed=s)`` gives sub-env b the episode seed s + b (Gymnasium's convention; a
    list gives one seed per sub-env): its task is ``UAVSwarmEnv.task_for_seed(s + b)`` and its
    intruder starts the core's row draw for that seed, so each first observation equals
    ``CollectorGymEnv().reset(seed=s + b)``'s.  The random walk, the autoreset starts and the
    policies' generator then follow from the seeds too (the walk is one generator for all rows,
    so later steps are not those of N separate envs); an unseeded ``reset`` continues a seeded
    one's stream.  A sub-env keeps its task across autoresets (the core's autoreset starts the
    same task with fresh intruders); ``reset()`` draws new tasks for all of them.

    ``infos``: the keys of the env's infos (``uavswarm.swarm_env.INFO_KEYS``), each an array
    over the sub-envs (``position`` [N, 2]), with Gymnasium's ``_key`` masks (all True: every
    key is present for every sub-env on every step).

    Args:
        num_envs: N.
        policies: agent name → policy (``act(obs, rng) -> actions``) for agents other than
            ``agent``.
        agent: the collector the sub-envs control.
        autoreset_mode: Gymnasium's ``AutoresetMode`` (or its value): ``NEXT_STEP`` (the
            default), ``SAME_STEP`` or ``DISABLED`` (see the module docstring).
        render_mode: ``None`` or ``"rgb_array"``: ``render()`` then returns one frame per
            sub-env (a tuple of [H, W, 3] uint8 arrays, as Gymnasium's ``SyncVectorEnv``
            gives), each drawn as ``CollectorGymEnv``'s (matplotlib, a few ms per frame:
            for watching a few sub-envs, not for training).
        **config: ``UAVSwarmEnv`` arguments (WorldConfig fields, ``max_cycles``, ``cfg``,
            ``tasks``, ``task_sampler``).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"],
                "render_fps": 5}
    _spec: EnvSpec | None = None

    def __init__(self, num_envs: int = 1, *, policies: Mapping[str, Any] | None = None,
                 agent: str = "datacollector_0", render_mode: str | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 **config: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ConfigError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.num_envs = n = int(num_envs)
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ConfigError(f"autoreset_mode must be one of "
                              f"{[m.value for m in AutoresetMode]}, got {autoreset_mode!r}") \
                from None
        """Gymnasium's ``AutoresetMode`` of this env (also ``metadata["autoreset_mode"]``)."""
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(f"render_mode must be None or one of "
                              f"{self.metadata['render_modes']}, got {render_mode!r}")
        check_arguments(config, known_keys() + ENV_KEYS, type(self).__name__)
        self.world = UAVSwarmEnv(**config)
        """A B = 1 env of the same world: tasks per seed, spaces and argument checks."""
        cfg = self.cfg = self.world.cfg
        if agent not in self.world.collectors:
            hint = f"; did you mean {renamed(agent)!r}?" if renamed(agent) else ""
            raise UnknownAgentError(f"agent must be one of the collectors "
                                    f"{self.world.collectors}, got {agent!r}{hint}")
        self.agent, self._c = agent, self.world.collectors.index(agent)
        self._groups_c, self._groups_i = _policy_groups(self.world, dict(policies or {}), agent)
        self.core = Core(cfg, batch_size=n)
        """The batched world: row b is sub-env b."""
        self.single_observation_space = self.world.observation_space(agent)
        self.single_action_space = self.world.action_space(agent)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self.render_mode = render_mode
        self._trajectories: list[list[np.ndarray]] = [[] for _ in range(n)]
        self._renderer = None
        self._seeder: np.random.Generator | None = None
        self._rng: np.random.Generator | None = None
        self._autoreset = np.zeros(n, bool)
        self._obs: tuple[np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------ reset / step
    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict | None = None):
        """New episodes (new tasks) in every sub-env; ``seed``: an int (sub-env b plays s + b),
        one seed per sub-env, or ``None``.  ``options={"reset_mask": m}`` ([N] bool, Gymnasium's
        partial reset, e.g. under ``AutoresetMode.DISABLED``) restarts only the sub-envs in
        ``m``, each on its own task with fresh intruders (the core restarts rows on their task)
        and without a seed; no other option is known."""
        if options:
            unknown = sorted(set(options) - {"reset_mask"}, key=str)
            if unknown:
                raise ConfigError(f"CollectorVectorEnv.reset: unknown option(s) {unknown}; "
                                  "the one known option is reset_mask")
            return self._reset_rows(options["reset_mask"], seed)
        seeds = self._episode_seeds(seed)
        tasks = [self.world.task_for_seed(s) for s in seeds]
        res = self.core.reset(tasks, seeds=seeds)
        self._autoreset[:] = False
        self._obs = (res.collector_obs, res.intruder_obs)
        self._record(np.ones(self.num_envs, bool))
        return self._out(res.collector_obs), self._infos(np.zeros(self.num_envs))

    def _episode_seeds(self, seed) -> list[int]:
        """The sub-envs' episode seeds; seeds the policies' generator and the stream of later
        unseeded resets."""
        n = self.num_envs
        if seed is None:
            if self._seeder is None:
                self._seeder = np.random.default_rng()
            seeds = [int(s) for s in self._seeder.integers(2 ** 62, size=n)]
            if self._rng is None:
                self._rng = stream(seeds[0], SCRIPT_STREAM)
            return seeds
        if not isinstance(seed, (list, tuple, np.ndarray)):  # a scalar: checked as the
            first = check_seed(seed)  # ParallelEnv checks it (a float is refused, not iterated)
            seeds = [first + b for b in range(n)]
        else:
            seeds = [check_seed(s, f"seed[{b}]", allow_none=False) for b, s in enumerate(seed)]
            if len(seeds) != n:
                raise ConfigError(f"need {n} seeds (one per sub-env), got {len(seeds)}")
        self._seeder = stream(seeds[0], SEED_STREAM)
        self._rng = stream(seeds[0], SCRIPT_STREAM)
        return seeds

    def _reset_rows(self, mask: Any, seed: Any):
        """``reset(options={"reset_mask": mask})``: checked as Gymnasium's vector envs check
        it, then only those rows restart."""
        n = self.num_envs
        if seed is not None:
            raise ConfigError("reset: a reset_mask restarts sub-envs on their own tasks; give "
                              "no seed with it")
        if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,):
            raise ConfigError(f"options['reset_mask'] must be a numpy bool array of shape "
                              f"[{n}], got {type(mask).__name__} "
                              f"{list(np.shape(mask))} {getattr(mask, 'dtype', '')}".rstrip())
        if self._obs is None:
            raise RuntimeError("reset(options={'reset_mask': ...}) before a first reset()")
        if not mask.any():
            raise ConfigError("options['reset_mask'] must be True for one sub-env at least")
        res = self.core.reset(rows=mask.copy())
        self._autoreset &= ~mask
        self._obs = (res.collector_obs, res.intruder_obs)
        self._record(mask)
        return self._out(res.collector_obs), self._infos(np.zeros(n))

    def step(self, actions):
        """One slot in every sub-env; what a sub-env whose collector ended does next is the
        ``autoreset_mode``'s (see the module docstring)."""
        if self._obs is None:
            raise RuntimeError("step() called before reset()")
        ca, ia = self._joint_actions(self.check_actions(actions))
        res = self.core.step(ca, ia)  # rows ended last step are frozen: reward 0, nothing moves
        co, io = res.collector_obs, res.intruder_obs
        resetting = self._autoreset.copy()  # NEXT_STEP: the rows that ended last step
        if resetting.any():
            co, io = self.core.reset(rows=resetting)[:2]
        c = self._c
        ended = res.terminated[:, c] & ~resetting
        truncated = ended & (self.core.cause[:, c] == DEADLINE)  # the horizon: a time limit
        rewards = np.where(resetting, 0.0, res.collector_reward[:, c])
        infos = self._infos(np.where(resetting, 0.0, res.collected[:, c]))
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset = ended
        elif self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for b in np.flatnonzero(ended):
                final_obs[b] = self._out(co[b:b + 1])[0]
            final = {k: v for k, v in infos.items() if not k.startswith("_")}
            final |= {f"_{k}": ended for k in final}
            co, io = self.core.reset(rows=ended)[:2]
            infos = self._infos(np.where(ended, 0.0, res.collected[:, c])) | {
                "final_obs": final_obs, "_final_obs": ended, "final_info": final,
                "_final_info": ended}
            resetting = ended
        self._obs = (co, io)
        self._record(resetting)
        return self._out(co), rewards, ended & ~truncated, truncated, infos

    def check_actions(self, actions: Any) -> np.ndarray:
        """``actions`` as the [N] int64 array ``step`` plays, or the ``ValueError`` it would
        raise (a wrong shape, a non-integer dtype, a value outside the action space)."""
        a = np.asarray(actions)
        if a.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape [{self.num_envs}], got {list(a.shape)}")
        return _checked(a, self.cfg.n_actions)

    def _joint_actions(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """``a`` [N] for the controlled collector, with the other agents' actions from their
        policies: ``([N, C], [N, N_i] or None)`` (``None``: the core's random walk)."""
        cfg, n = self.cfg, self.num_envs
        co, io = self._obs
        ca = np.zeros((n, cfg.collectors), np.int64)
        ca[:, self._c] = a
        for policy, idx in self._groups_c:
            ca[:, idx] = _play(policy, co[:, idx], self._rng)
        if not self._groups_i:
            return ca, None
        ia = self.core.intruder_walk(self._rng)  # random_walk_actions, or the tasks' walks
        for policy, idx in self._groups_i:
            ia[:, idx] = _play(policy, io[:, idx], self._rng)
        return ca, ia

    # ------------------------------------------------------------------ outputs
    def _out(self, collector_obs: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(collector_obs[:, self._c])

    def _infos(self, collected: np.ndarray) -> dict[str, np.ndarray]:
        """Every ``INFO_KEYS`` entry as an array over the sub-envs, plus its ``_key`` mask."""
        core, c = self.core, self._c
        info = {"position": core.pos[:, c].astype(np.float64),
                "heading": core.heading[:, c].astype(np.float64), "t": core.t,
                "collected": np.asarray(collected, np.float64),
                "data_collected": core.data_collected[:, c], "gn": core.connected[:, c],
                "success": core.success[:, c], "cause": core.cause[:, c].astype(np.int64),
                "episode_return": core.episode_return[:, c]}
        assert tuple(info) == INFO_KEYS
        ones = np.ones(self.num_envs, bool)
        return info | {f"_{k}": ones for k in INFO_KEYS}

    # ------------------------------------------------------------------ render
    def _record(self, fresh: np.ndarray) -> None:
        """With a render mode: append every row's collector positions to its trajectory,
        restarted for the rows in ``fresh`` (a new episode)."""
        if self.render_mode is None:
            return
        pos = self.core.pos[:, : self.cfg.collectors].astype(np.float64)
        for b, trajectory in enumerate(self._trajectories):
            if fresh[b]:
                trajectory.clear()
            trajectory.append(pos[b])

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One [H, W, 3] uint8 frame per sub-env (``render_mode="rgb_array"``), else ``None``
        with a warning."""
        if self.render_mode is None:
            warnings.warn("render() called without a render_mode; pass render_mode='rgb_array'",
                          stacklevel=2)
            return None
        if self._obs is None:
            raise RuntimeError("render() called before reset()")
        from .render import Renderer, Snapshot

        if self._renderer is None:
            self._renderer = Renderer(fps=self.metadata["render_fps"])
        return tuple(self._renderer.draw(self.cfg, self.core.tasks[b],
                                         Snapshot.from_core(self.core, b), np.asarray(traj))
                     for b, traj in enumerate(self._trajectories))

    @property
    def spec(self) -> EnvSpec | None:
        """Gymnasium's ``EnvSpec`` (set by ``gymnasium.make_vec``), with ``max_episode_steps``
        the world's horizon when it gives none (as ``CollectorGymEnv.spec``)."""
        spec = self._spec
        if spec is None or spec.max_episode_steps is not None:
            return spec
        return dataclasses.replace(spec, max_episode_steps=self.cfg.horizon)

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        self._spec = value

    def close(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.world.close()

    def __repr__(self) -> str:
        return f"CollectorVectorEnv(num_envs={self.num_envs}, agent={self.agent!r})"


def _checked(a: np.ndarray, n: int) -> np.ndarray:
    """The controlled collector's actions [N] as int64 in [0, n); else a ValueError naming the
    first bad value."""
    if a.dtype.kind not in "iu":
        raise ValueError(f"actions must be integers in [0, {n}), got dtype {a.dtype}")
    bad = (a < 0) | (a >= n)
    if bad.any():
        raise ValueError(f"action {a[bad][0]} is outside Discrete({n})")
    return a.astype(np.int64)


def _play(policy: Any, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``policy`` on ``obs`` [N, n, D]: actions [N, n] (one ``act`` call on [N·n, D])."""
    n, k, d = obs.shape
    acts = np.asarray(policy.act(np.ascontiguousarray(obs).reshape(n * k, d), rng))
    if acts.shape != (n * k,):
        raise ValueError(f"{policy!r}.act returned shape {list(acts.shape)} for {n * k} "
                         f"observations; expected [{n * k}]")
    return acts.reshape(n, k)


def _policy_groups(world: UAVSwarmEnv, policies: dict[str, Any], agent: str):
    """``(collector groups, intruder groups)``: lists of ``(policy, indices)`` of the agents
    each policy object plays (indices into the collectors / intruders); a collector other than
    ``agent`` that ``policies`` does not name flies straight on (:class:`FlyStraight`)."""
    if agent in policies:
        raise ConfigError(f"{agent} is the agent this env controls; it cannot be scripted")
    for name, policy in policies.items():
        if name not in world.possible_agents:
            raise UnknownAgentError("policy given for " + unknown_agent_message(
                name, world.possible_agents))
        if not callable(getattr(policy, "act", None)):
            raise ConfigError(f"the policy for {name} has no act(obs, rng) method: {policy!r}")
    straight = FlyStraight(world.cfg)  # the other collectors' default, as AgentGymEnv's
    policies = {**{c: straight for c in world.collectors if c != agent}, **policies}
    # in a per_task world a RandomWalk intruder is left to its task's walk, as ScriptedAgents
    # (and so CollectorGymEnv) leaves it: a fresh random walk would not be that sub-env
    per_task = world.cfg.intruder_paths == "per_task"
    groups = []
    for names in (world.collectors, world.intruders):
        by_id: dict[int, tuple[Any, list[int]]] = {}
        for i, name in enumerate(names):
            if name in policies and not (per_task and isinstance(policies[name], RandomWalk)):
                by_id.setdefault(id(policies[name]), (policies[name], []))[1].append(i)
        groups.append(list(by_id.values()))
    return groups[0], groups[1]


def make_vec_env(num_envs: int = 1, **kwargs: Any) -> CollectorVectorEnv:
    """Gymnasium's ``vector_entry_point`` for ``uavswarm/Collector-v0``."""
    return CollectorVectorEnv(num_envs, **kwargs)


__all__ = ["CollectorVectorEnv", "make_vec_env"]

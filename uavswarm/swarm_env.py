"""The PettingZoo face of the world: :class:`UAVSwarmEnv`, a B = 1 view of the batched ``Core``.

Nothing here moves a UAV: every ``step`` is one ``Core.step`` on a batch of one, so the env, the
batched trainers and the tests all run the same dynamics.  This module adds what a multi-agent
API needs on top: agent names, spaces, dict-shaped inputs and outputs, input validation, seeding
and rendering.

Entry points (PettingZoo style)::

    import uavswarm
    par = uavswarm.parallel_env(intruders=2)          # ParallelEnv (UAVSwarmEnv)
    aec = uavswarm.env(intruders=2)                   # AEC view, order-enforced
    par = pettingzoo.make("parallel", "uavswarm/uavswarm_v0", intruders=2)   # the registry
    from uavswarm import uavswarm_v0                  # the versioned module: env, parallel_env,
                                                      # raw_env

Importing ``uavswarm`` registers ``"uavswarm/uavswarm_v0"`` in PettingZoo's ``parallel`` and
``aec`` registries.  This module is named ``swarm_env`` rather than ``env`` so that it is not
shadowed by the AEC factory ``uavswarm.env`` (the name PettingZoo's env modules give it), and so
that ``uavswarm/uavswarm_v0.py`` can be the thin versioned module MPE2's envs have.
"""
from __future__ import annotations

import math
import re
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec
from pettingzoo.utils.wrappers import BaseWrapper, OrderEnforcingWrapper

from .config import ConfigError, WorldConfig, known_keys
from .core import DEADLINE, Core, random_walk_actions
from .layout import observation_layout
from .seeding import ACTION_STREAM, SEED_STREAM, TASK_STREAM, check_seed, stream
from .tasks import Task, TaskSampler

ENV_NAME = "uavswarm_v0"
REGISTRY_ID = "uavswarm/uavswarm_v0"
ENV_KEYS = ("cfg", "render_mode", "tasks", "task_sampler", "max_cycles")
"""Constructor keys besides the ``WorldConfig`` fields (``max_cycles``: PettingZoo's name for
``horizon``)."""
RESET_OPTIONS = ("task", "collector_positions")
INFO_KEYS = ("position", "heading", "t", "collected", "data_collected", "gn", "success", "cause",
             "episode_return")
"""The keys of every agent's info on every step (see :class:`UAVSwarmEnv`, Episode End)."""

_PAD = 1e-4  # slack on bounds computed in float32 (positions, distance, velocity)

COLLECTOR_GROUP = "datacollector"
INTRUDER_GROUP = "intruder"
AGENT_GROUPS = (COLLECTOR_GROUP, INTRUDER_GROUP)
"""The agent groups: agent ``datacollector_<c>`` is in group ``datacollector``,
``intruder_<i>`` in ``intruder`` (the prefix before the last ``_``, as TorchRL's
``PettingZooWrapper`` and the ``[agents]`` tables group them).  Not ``collector``: TorchRL
reserves that root key for its collectors' own entries (``("collector", "traj_ids")``); one
word before ``_<number>``, as PettingZoo's ``api_test`` asks of agent names."""
_OLD_COLLECTOR = re.compile(r"collector(_\d+)?")


def renamed(name: Any) -> str | None:
    """The name meant by ``collector_<c>`` or ``collector`` (``datacollector_<c>``,
    ``datacollector``), which are refused with it; ``None`` for any other ``name``."""
    if isinstance(name, str) and _OLD_COLLECTOR.fullmatch(name):
        return "data" + name
    return None


def unknown_agent_message(name: Any, agents: Sequence[str], what: str = "agent") -> str:
    """``unknown agent 'x'; the agents are ...``, with ``did you mean 'datacollector_0'?``
    for a name :func:`renamed` knows."""
    new = renamed(name)
    if new is not None:
        return (f"unknown {what} {name!r}; did you mean {new!r}? (the agents are "
                f"{', '.join(agents)})")
    return f"unknown {what} {name!r}; the agents are {', '.join(agents)}"


class UnknownArgumentError(ConfigError, TypeError):
    """A keyword argument the env does not take.

    Both a ``ConfigError`` (what the project raises for bad configuration) and a ``TypeError``
    worded like Python's own ("got an unexpected keyword argument 'x'"): clients that probe
    optional arguments (TorchRL's ``GymEnv`` passes ``frameskip``) catch exactly that."""


def check_arguments(given: Mapping[str, Any], known: Sequence[str], where: str) -> None:
    """Raise :class:`UnknownArgumentError` for the first key of ``given`` not in ``known``;
    the message lists the known keys."""
    unknown = [k for k in given if k not in known]
    if unknown:
        more = f" (and {sorted(map(str, unknown[1:]))})" if unknown[1:] else ""
        raise UnknownArgumentError(f"{where}() got an unexpected keyword argument "
                                   f"{unknown[0]!r}{more}; known keys: "
                                   f"{', '.join(sorted(known))}")


def with_max_cycles(config: dict[str, Any]) -> dict[str, Any]:
    """``config`` with PettingZoo's ``max_cycles`` renamed ``horizon`` (T: every episode lasts
    at most T slots, as ``max_cycles`` bounds a PettingZoo episode); both given must agree."""
    if "max_cycles" not in config:
        return config
    config = dict(config)
    cycles = config.pop("max_cycles")
    if "horizon" in config and config["horizon"] != cycles:
        raise ConfigError(f"max_cycles={cycles!r} and horizon={config['horizon']!r} disagree: "
                          "max_cycles is PettingZoo's name for horizon; give one")
    config["horizon"] = cycles
    return config


class UnknownAgentError(KeyError):
    """An agent name that is not one of the env's ``possible_agents``."""

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0])


def check_discrete_action(agent: str, action: Any, space: spaces.Discrete) -> int:
    """``action`` as a Python int if it lies in ``space``; else a ValueError naming agent and value.

    Integers (Python or numpy, or a one-element integer array) are accepted; floats and bools
    are not, even when integral, since they are not members of a Discrete space."""
    a = action
    if isinstance(a, np.ndarray):
        if a.size != 1 or a.dtype.kind not in "iu":
            raise ValueError(f"action for {agent} must be an integer, got {a!r}")
        a = a.reshape(()).item()
    if isinstance(a, (bool, np.bool_)) or not isinstance(a, (int, np.integer)):
        raise ValueError(f"action for {agent} must be an integer, got {action!r} "
                         f"({type(action).__name__})")
    a = int(a)
    if not space.start <= a < space.start + space.n:
        raise ValueError(f"action {a} for {agent} is outside its action space {space}")
    return a


def observation_bounds(cfg: WorldConfig, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 bounds of a ``"collector"`` or ``"intruder"`` observation, set
    field by field through :func:`~uavswarm.layout.observation_layout`.

    Every bound is one the core's values really respect (tested over random episodes):
    positions leave [0, 1] only on a collector's *lost* slot, by at most one step; sensed UAVs
    are always inside the area (lost collectors are no longer sensed), so a relative sensed
    position (``sensed_frame = "relative"``) lies in [−1, 1], or one step more for a collector
    on its lost slot (``"ego"``: offsets ÷ r_A, in [−1, 1], bounded the same); a sensed
    velocity, in either frame's axes, is at most ``max(collector_step, intruder_step) /
    collector_step`` per axis.  ``"ego_cpa"``: the offsets as ``"ego"``, the closest
    approach's time t*/H in [0, 1] and miss μ/r_A in [−1, 1] (|μ| ≤ |Δ| ≤ r_A).  Fields not
    set below lie in [0, 1].
    """
    lay = observation_layout(cfg, kind)
    L, s, T = cfg.area_size, cfg.collector_step, cfg.horizon
    low, high = np.zeros(lay.dim), np.ones(lay.dim)
    low[lay.heading] = -1.0
    vmax = max(1.0, cfg.intruder_step / s) + _PAD
    out = s / L + _PAD if kind == "collector" else _PAD  # beyond [0, 1]: own position
    for k in range(cfg.max_sensed):
        v = lay.slot(k)
        low[[v.vx, v.vy]], high[[v.vx, v.vy]] = -vmax, vmax
        if lay.relative or lay.ego or lay.cpa:  # ego: |Δ| ≤ r_A, so within [−1, 1] + _PAD
            low[[v.x, v.y]], high[[v.x, v.y]] = -1 - out, 1 + out
        if lay.cpa:  # t*/H ∈ [0, 1], μ/r_A ∈ [−1, 1]
            low[[v.vx, v.vy]], high[[v.vx, v.vy]] = (-_PAD, -1 - _PAD), (1 + _PAD, 1 + _PAD)
    if kind == "collector":
        low[lay.position], high[lay.position] = -out, 1 + out
        fx, fy = cfg.final_area_center
        d_max = max(math.hypot(px - fx, py - fy) for px in (-s, L + s) for py in (-s, L + s))
        high[lay.goal_distance] = d_max / (s * T) + _PAD
    return low.astype(np.float32), high.astype(np.float32)


STATE_UAV = ("x", "y", "heading", "vx", "vy", "present")
"""Per-UAV fields of the global state, in order (see :func:`global_state`)."""
STATE_GN = ("exists", "x", "y", "remaining")
"""Per-GN fields of the global state, in order."""


def state_dim(cfg: WorldConfig) -> int:
    """D_s = 6·U + 4·2^M + 1: every UAV, every GN slot a task can have (M = ``id_bits``), t."""
    return len(STATE_UAV) * cfg.n_uavs + len(STATE_GN) * 2 ** cfg.id_bits + 1


def state_bounds(cfg: WorldConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 bounds of :func:`global_state`'s rows (the same bounds as the
    observations' fields: a collector's position may lie one step outside the area once it is
    lost, a velocity is at most max(1, intruder_step/collector_step) per axis)."""
    U, C = cfg.n_uavs, cfg.collectors
    out = cfg.collector_step / cfg.area_size + _PAD
    vmax = max(1.0, cfg.intruder_step / cfg.collector_step) + _PAD
    low_u = np.tile([0.0, 0.0, -1.0, -vmax, -vmax, 0.0], (U, 1))
    high_u = np.tile([1.0, 1.0, 1.0, vmax, vmax, 1.0], (U, 1))
    low_u[:C, :2], high_u[:C, :2] = -out, 1 + out
    n_gn = len(STATE_GN) * 2 ** cfg.id_bits
    low = np.concatenate([low_u.ravel(), np.zeros(n_gn + 1)])
    high = np.concatenate([high_u.ravel(), np.ones(n_gn + 1)])
    return low.astype(np.float32), high.astype(np.float32)


def global_state(core: Core) -> np.ndarray:
    """[B, D_s] float32: the whole world of every row, for centralised critics.

    Per UAV (collectors first, ``STATE_UAV``): x/L, y/L, heading/π, v_x, v_y (last slot's
    displacement ÷ collector_step), present (1 while it flies); per GN slot (2^M of them,
    ``STATE_GN``): exists (0 for slots the task does not use, whose other fields are 0), x/L,
    y/L (clipped to [0, 1]: only a hand-made task puts a GN outside the area), remaining ÷
    initial data (0 for a GN that held none); then t/T."""
    cfg, B, G = core.cfg, core.B, 2 ** core.cfg.id_bits
    L = cfg.area_size
    uav = np.concatenate([core.pos / L, core.heading[..., None] / np.pi, core.vel,
                          core.present[..., None]], -1)
    gn = np.zeros((B, G, len(STATE_GN)))
    for b, task in enumerate(core.tasks):  # B = 1 for the env; tasks are fixed per episode
        n = task.n_gns
        gn[b, :n, 0] = 1
        gn[b, :n, 1:3] = np.clip(task.gn_positions / L, 0, 1)
        init = task.gn_data
        gn[b, :n, 3] = np.divide(core.gn_remaining[b, :n], init, out=np.zeros(n),
                                 where=init > 0)
    t = (core.t / cfg.horizon)[:, None]
    return np.concatenate([uav.reshape(B, -1), gn.reshape(B, -1), t], -1).astype(np.float32)


class UAVSwarmEnv(ParallelEnv):
    """UAV data collection among intruders (PettingZoo ``ParallelEnv``, ``uavswarm_v0``).

    ## Description

    The world of "Trajectory Design for Unmanned Aerial Vehicles via Meta-Reinforcement
    Learning" (docs/model.md §1–4): collector UAVs start at (0, 0) and must reach the final area
    (the top-right square) within ``horizon`` slots, collecting data on the way from ground nodes
    (GNs) whose positions they do not observe, while avoiding intruder UAVs they sense only
    within ``sensing_range``.  The env is a B = 1 view of :class:`uavswarm.core.Core`; read
    that module's docstring for the exact order of events in a slot.

    ## Agents

    ``datacollector_0 … datacollector_{C−1}`` then ``intruder_0 … intruder_{N−1}``
    (``C = collectors``, ``N = intruders``), in the groups ``datacollector`` and ``intruder``
    (:data:`AGENT_GROUPS`).  ``collector_0`` is refused with an error that suggests
    ``datacollector_0``.  A collector leaves ``agents`` when it ends; the
    intruders leave when every collector has ended.

    ## Action Space

    | agent | space | action a |
    |---|---|---|
    | collector | ``Discrete(n_actions)`` | turn by ``cfg.turn_angles[a]``, fly ``collector_step`` |
    | intruder | ``Discrete(intruder_headings)`` | fly ``intruder_step`` along heading 2πa/H |

    With the defaults the turns are −60°, −30°, 0, 30°, 60°; an intruder is reflected at the
    border.

    A *missing* action of a live agent is not an error (PettingZoo envs differ here): a
    ``UserWarning`` is issued and the collector flies straight on (the action of the smallest
    turn) while an intruder random-walks (the paper's intruder) from the episode's
    ``ACTION_STREAM``.  With ``intruder_paths="per_task"`` a missing intruder action plays the
    task's own walk instead, without a warning: leave the intruders' actions out to meet the
    task's fixed intruders (an action given overrides the walk; the starts stay the task's).
    An unknown agent name raises :class:`UnknownAgentError`; an action
    outside its space raises ``ValueError`` naming the agent and value; actions given for agents
    that already ended are ignored.  The env is unchanged after any such error.

    ## Observation Space

    ``Box`` float32, laid out by :func:`uavswarm.layout.observation_layout` (read a field as
    ``obs[lay.heading]``; the tables below are its ``markdown()``, checked by the tests) and
    bounded by :func:`observation_bounds`.  Collector, ``D_c = 6 + M + 5K (+2)`` (M =
    ``id_bits``, K = ``max_sensed``), with the defaults and ``knows_center=True``:

    | index | field | meaning | range |
    |---|---|---|---|
    | 0, 1 | `position` | x/L, y/L: own position | [0, 1] (±step/L when lost) |
    | 2 | `time` | t/T: slots used | [0, 1] |
    | 3 | `goal_distance` | d_U/(collector_step·T): distance to the final area's centre | ≥ 0 |
    | 4 | `heading` | Φ/π: own heading | [−1, 1) |
    | 5 | `gn_data` | data_g: connected GN's remaining ÷ initial data (0: none) | [0, 1] |
    | 6 … 8 | `gn_id` | ID_g: connected GN's index, M = 3 bits, MSB first (0s: none) | {0, 1} |
    | 9 … 18 | `sensed` | K = 2 × (present, x/L, y/L, v_x, v_y), nearest first | [0, 1]; v: ±1 |
    | 19, 20 | `center` | c_x/L, c_y/L: the task's cluster centre (`knows_center`) | [0, 1] |

    Intruder, ``D_i = 4 + 5K``, with the defaults:

    | index | field | meaning | range |
    |---|---|---|---|
    | 0, 1 | `position` | x/L, y/L: own position | [0, 1] |
    | 2 | `heading` | Φ/π: own heading | [−1, 1) |
    | 3 | `time` | t/T: slots used | [0, 1] |
    | 4 … 13 | `sensed` | K = 2 × (present, x/L, y/L, v_x, v_y), nearest first | [0, 1]; v: ±1 |

    Sensing slot k holds the k-th nearest other UAV present within ``sensing_range`` (every UAV
    alike: an intruder senses the collectors too): present (1/0), its x/L, y/L (with
    ``sensed_frame="relative"``: its position minus the observer's, ÷ L, in [−1, 1]), and v_x,
    v_y, its last slot's displacement ÷ collector_step (at most
    max(1, intruder_step/collector_step) per axis).  An empty slot is all zeros (present = 0),
    so it cannot read as a UAV at (0, 0).
    A collector's position leaves [0, 1] only on the slot it gets lost, by at most one step.

    ## Rewards

    Collector: eq. (5), ``ε·c + P_col + P_lost + P_time + R_goal − step_cost``
    (docs/model.md §3), from the core.  Intruder: ``cfg.intruder_reward`` preset (``"none"``: 0;
    ``"avoid"``: −50 when it hits a collector; ``"pursue"``: +50).

    ## Starting State

    Collectors at (0, 0) (or ``options["collector_positions"]``) with heading
    ``start_heading``; intruders at uniform points with uniform headings (with
    ``intruder_paths="per_task"``: the task's own starts, ``uavswarm.core.task_paths``, the
    same in every episode of the task); each collector connected to its nearest GN.  Every
    random draw of an episode follows from its episode seed
    ``e`` (``env.unwrapped.episode_seed``): the core draws the intruder starts with
    ``core.reset(task, seeds=[e])``, the task (unless ``options["task"]``) comes from
    :meth:`task_for_seed` (child stream ``TASK_STREAM`` of ``e``).  ``reset(seed=s)`` plays
    ``e = s``; a later ``reset()`` plays the next seed of a stream seeded by ``s``
    (``SEED_STREAM``), so a seeded env is deterministic over all its episodes.  Hence a
    ``Core`` with B rows, ``core.reset([env.task_for_seed(s_b) …], seeds=[s_b …])`` and the
    same actions plays exactly the B episodes of ``env.reset(seed=s_b)``.  The stream keys
    are listed in :mod:`uavswarm.seeding`.

    ## Episode End

    A collector *terminates* when it reaches the final area (success), collides or leaves the
    area, and is *truncated* when it has used ``horizon`` slots (T, PettingZoo's
    ``max_cycles``) without: the horizon is a time limit, as in every PettingZoo and Gymnasium
    env with one (``max_cycles``, ``TimeLimit``), so that clients bootstrap the value of the
    state it was cut off in.  The core ends that collector with the cause ``"deadline"`` and
    its P_time (docs/model.md §3: the world and the learners are unchanged; ``info["cause"]``
    still says ``deadline``); only the flag the env reports is the truncation.  When every
    collector has ended the world ends and the intruders end in that same step, ``agents``
    empty: *truncated* when a collector was cut off by the horizon in it, otherwise
    *terminated* (nothing is left for them to earn).  With one collector the last step thus
    ends every live agent with one flag (RLlib's ``__all__`` of ``all(terminations)`` or of
    ``all(truncations)`` is True then); with several, a collector reaching the goal in the
    last slot while another is cut off ends with a different flag than the others.

    ``infos[agent]`` has the same keys (``INFO_KEYS``), types and shapes for every agent on
    every step, ``reset`` included, so that clients which build specs from the first infos
    (TorchRL, Tianshou's buffers) read every step:

    | key | type | meaning |
    |---|---|---|
    | ``position`` | float64 [2] | x, y, metres |
    | ``heading`` | float | radians |
    | ``t`` | int | slots used |
    | ``collected`` | float | data collected in this slot (intruders: 0.0) |
    | ``data_collected`` | float | episode total so far (intruders: 0.0) |
    | ``gn`` | int | the connected GN after the slot (−1: none; intruders: −1) |
    | ``success`` | bool | reached the final area (False until the step it does) |
    | ``cause`` | int | why it ended: an index into ``uavswarm.CAUSES`` (0 until it ends) |
    | ``episode_return`` | float | Σ of its rewards this episode so far |

    ``CAUSES = ("none", "goal", "collision", "lost", "deadline")``; an intruder's cause stays 0.
    The cause is a number, not its name: TorchRL makes every info a tensor, and a string in an
    info breaks its spec (``uavswarm.CAUSES[info["cause"]]`` is the name).

    ``state()``: the global state [D_s] float32 in ``state_space`` (:func:`global_state`: every
    UAV, every GN's position and remaining data, t/T), for centralised critics.

    ## Arguments

    ``UAVSwarmEnv(cfg=None, *, render_mode=None, tasks=None, task_sampler=None, **config)``:
    ``config`` overrides fields of ``cfg`` (``WorldConfig``; ``max_cycles`` is ``horizon``; an
    unknown key raises :class:`UnknownArgumentError`, a ``ConfigError`` and a ``TypeError``
    worded like Python's "got an unexpected keyword argument");
    ``tasks``: a fixed task set to draw from uniformly; ``task_sampler``: any object with
    ``sample_one(rng) -> Task`` (default ``TaskSampler(cfg)``, the paper's p(T));
    ``render_mode``: ``"rgb_array"`` or ``"human"``.  ``reset`` options: ``task`` (a ``Task``
    or its dict), ``collector_positions`` ([C, 2] metres inside the area); other keys are
    ignored, as Gymnasium envs ignore the options they do not know (PettingZoo's API test
    passes one; ``RESET_OPTIONS`` lists the two).  ``reset(seed=s)`` also seeds
    every agent's action space (``action_space(agent).seed(s + i)``, i its index in
    ``possible_agents``), so that sampled actions are reproducible as the episode is.

    ## Version History

    * v0: infos with fixed keys and a numeric ``cause``, ``state()``, ``max_cycles``; the
      horizon a truncation; agents ``datacollector_<c>`` and ``intruder_<i>``.
    """

    metadata = {"name": ENV_NAME, "render_modes": ["rgb_array", "human"],
                "is_parallelizable": True, "render_fps": 5}

    def __init__(self, cfg: WorldConfig | None = None, *, render_mode: str | None = None,
                 tasks: Sequence[Task] | None = None, task_sampler: Any = None,
                 **config: Any) -> None:
        check_arguments(config, known_keys() + ENV_KEYS, type(self).__name__)
        config = with_max_cycles(config)
        if cfg is not None and not isinstance(cfg, WorldConfig):
            raise ConfigError(f"cfg must be a WorldConfig, got {type(cfg).__name__}")
        cfg = cfg or WorldConfig()
        self.cfg = cfg = cfg.replace(**config) if config else cfg
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode must be None or one of "
                              f"{self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        if tasks is not None and task_sampler is not None:
            raise ConfigError("give either tasks or task_sampler, not both")
        if tasks is not None:
            tasks = [tasks] if isinstance(tasks, Task) else list(tasks)
            if not tasks:
                raise ConfigError("tasks must not be empty")
            for t in tasks:
                self._check_task(t)
        if task_sampler is not None and not callable(getattr(task_sampler, "sample_one", None)):
            raise ConfigError("task_sampler must have a sample_one(rng) -> Task method")
        self._tasks = tasks
        self._sampler = task_sampler if task_sampler is not None else TaskSampler(cfg)

        self.core = Core(cfg, batch_size=1)
        self.collectors = [f"{COLLECTOR_GROUP}_{c}" for c in range(cfg.collectors)]
        self.intruders = [f"{INTRUDER_GROUP}_{n}" for n in range(cfg.intruders)]
        self.possible_agents = self.collectors + self.intruders
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        lc, hc = observation_bounds(cfg, "collector")
        li, hi = observation_bounds(cfg, "intruder")
        self._obs_spaces = {a: spaces.Box(lc, hc, dtype=np.float32) for a in self.collectors}
        self._obs_spaces |= {a: spaces.Box(li, hi, dtype=np.float32) for a in self.intruders}
        self._act_spaces = {a: spaces.Discrete(cfg.n_actions) for a in self.collectors}
        self._act_spaces |= {a: spaces.Discrete(cfg.intruder_headings) for a in self.intruders}
        low, high = state_bounds(cfg)
        self.state_space = spaces.Box(low, high, dtype=np.float32)
        """The global state's space (see :meth:`state`)."""
        self._straight = int(np.argmin(np.abs(cfg.turn_angles)))
        self._per_task = cfg.intruder_paths == "per_task"
        self._intruder_return = np.zeros(cfg.intruders)
        self.agents: list[str] = []
        self.task: Task | None = None
        """The current episode's task (``None`` before the first reset)."""
        self.episode_seed: int | None = None
        """The current episode's seed e (see Starting State)."""
        self._seeder: np.random.Generator | None = None  # created lazily: copies must differ
        self._action_rng: np.random.Generator | None = None
        self._trajectory: list[np.ndarray] = []
        self._renderer = None

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        try:
            return self._obs_spaces[agent]
        except (KeyError, TypeError):
            raise self._unknown(agent) from None

    def action_space(self, agent: str) -> spaces.Discrete:
        try:
            return self._act_spaces[agent]
        except (KeyError, TypeError):
            raise self._unknown(agent) from None

    def _unknown(self, agent) -> UnknownAgentError:
        return UnknownAgentError(unknown_agent_message(agent, self.possible_agents))

    def state(self) -> np.ndarray:
        """The global state [D_s] float32 (:func:`global_state`, in ``state_space``): every
        UAV, every GN's remaining data and t, for centralised critics."""
        if self.task is None:
            raise RuntimeError("state() called before reset()")
        return global_state(self.core)[0]

    def check_action(self, agent: str, action: Any) -> int:
        """``action`` of ``agent`` as an int, or the error ``step`` would raise for it."""
        return check_discrete_action(agent, action, self.action_space(agent))

    # ------------------------------------------------------------------ tasks
    def _check_task(self, task: Any) -> Task:
        if isinstance(task, Mapping):
            task = Task.from_dict(dict(task))
        if not isinstance(task, Task):
            raise ConfigError(f"a task must be a Task (or its dict), got {type(task).__name__}")
        task.check_fits(self.cfg)  # also refuses a cluster centre outside the area
        return task

    def task_for_seed(self, seed: int) -> Task:
        """The task that ``reset(seed=seed)`` plays when its options give none."""
        rng = stream(check_seed(seed, allow_none=False), TASK_STREAM)
        if self._tasks is not None:
            return self._tasks[int(rng.integers(len(self._tasks)))]
        return self._check_task(self._sampler.sample_one(rng))

    # ------------------------------------------------------------------ reset / step
    def reset(self, seed: int | None = None, options: dict | None = None):
        seed = check_seed(seed)
        task, starts = None, None
        if options is not None:
            if not isinstance(options, Mapping):
                raise ConfigError(f"options must be a dict, got {type(options).__name__}")
            if options.get("task") is not None:
                task = self._check_task(options["task"])
            if options.get("collector_positions") is not None:
                starts = self._check_starts(options["collector_positions"])
        if seed is None:
            seeder = self._seeder if self._seeder is not None else np.random.default_rng()
            saved = seeder.bit_generator.state
            episode_seed = int(seeder.integers(2 ** 63))
        else:
            seeder, saved, episode_seed = stream(seed, SEED_STREAM), None, seed
        try:
            if task is None:
                task = self.task_for_seed(episode_seed)  # a custom sampler's task is checked
        except BaseException:
            if saved is not None:
                seeder.bit_generator.state = saved
            raise
        # every check is done: from here on the env changes
        self._seeder = seeder
        res = self.core.reset(task, seeds=[episode_seed],
                              collector_positions=None if starts is None else starts[None])
        self.task, self.episode_seed = task, episode_seed
        self._action_rng = stream(episode_seed, ACTION_STREAM)
        if seed is not None:
            for i, agent in enumerate(self.possible_agents):
                self._act_spaces[agent].seed(seed + i)
        self.agents = self.possible_agents[:]
        self._intruder_return[:] = 0
        row = self._row()
        self._trajectory = [self._collector_xy(row)] if self.render_mode else []
        obs = self._observations(res, self.agents)
        return obs, self._infos(row, self.agents, np.zeros(self.cfg.collectors))

    def _check_starts(self, value) -> np.ndarray:
        C, L = self.cfg.collectors, self.cfg.area_size
        p = np.asarray(value, dtype=np.float64)
        if p.shape != (C, 2):
            raise ConfigError(f"collector_positions must have shape [{C}, 2], got {list(p.shape)}")
        if not np.all(np.isfinite(p)) or np.any(p < 0) or np.any(p > L):
            raise ConfigError(f"collector_positions must lie in [0, {L:g}]², got {p.tolist()}")
        return p

    def step(self, actions: Mapping[str, Any]):
        if self.task is None:
            raise RuntimeError("step() called before reset()")
        live = self.agents
        a, ia, missing = self._core_actions(actions, live)  # checks all before any change
        if not live:
            warnings.warn("step() called with no live agents (the episode is over); "
                          "call reset()", stacklevel=2)
            return {}, {}, {}, {}, {}
        if missing:
            if self._per_task:  # missing intruders play the task's walk: that is expected
                noted = [x for x in missing if self._index[x] < self.cfg.collectors]
            else:
                noted = missing
            if noted:
                warnings.warn(f"step(): no action for {noted}; a collector flies straight "
                              "on, an intruder random-walks", stacklevel=2)
            self._play_missing(missing, a, ia)
        res = self.core.step(a, ia)
        row = self._row()
        if self.render_mode:
            self._trajectory.append(self._collector_xy(row))
        obs = self._observations(res, live)
        rewards, terms, truncs = self._rewards_and_ends(res, live, row)
        self._intruder_return += res.intruder_reward[0]
        infos = self._infos(row, live, res.collected[0])
        self.agents = [] if res.done[0] else [x for x in live
                                              if not (terms[x] or truncs[x])]
        return obs, rewards, terms, truncs, infos

    def _core_actions(self, actions: Any, live: list[str]):
        """``actions`` checked and laid out for the core: ``([1, C], [1, N], missing)``, where
        ``missing`` lists the live agents without an action (their entries are 0 for now)."""
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict agent -> action, "
                             f"got {type(actions).__name__}")
        for agent in actions:
            if agent not in self._index:
                raise self._unknown(agent)
        a = np.zeros((1, self.cfg.collectors), np.int64)
        ia = np.zeros((1, self.cfg.intruders), np.int64)
        missing = []
        for agent in live:
            if agent in actions:
                self._put_action(agent, self.check_action(agent, actions[agent]), a, ia)
            else:
                missing.append(agent)
        return a, ia, missing

    def _play_missing(self, missing: list[str], a: np.ndarray, ia: np.ndarray) -> None:
        """Actions for agents whose action is missing: a collector flies straight on, an
        intruder random-walks from the episode's ``ACTION_STREAM`` (one draw per intruder, in
        agent order) or, with ``intruder_paths = "per_task"``, plays its task's walk."""
        walk = self.core.intruder_walk()[0] if self._per_task else None
        C = self.cfg.collectors
        for agent in missing:
            if self._index[agent] < C:
                v = self._straight
            elif walk is not None:
                v = int(walk[self._index[agent] - C])
            else:
                v = random_walk_actions(self._action_rng, None, self.cfg)
            self._put_action(agent, v, a, ia)

    def _put_action(self, agent: str, value: int, a: np.ndarray, ia: np.ndarray) -> None:
        i, C = self._index[agent], self.cfg.collectors
        if i < C:
            a[0, i] = value
        else:
            ia[0, i - C] = value

    def _rewards_and_ends(self, res, live: list[str], row: dict):
        """``(rewards, terminations, truncations)`` of the live agents after ``res`` (see
        Episode End): a collector that ends by the deadline is truncated, one that ends any
        other way terminated; when the row is done the intruders end with it, truncated if a
        collector was still flying at the deadline, else terminated."""
        C, done = self.cfg.collectors, bool(res.done[0])
        ended = res.terminated[0]
        timeout = [bool(ended[c]) and row["cause"][c] == DEADLINE for c in range(C)]
        world_timeout = done and any(timeout)
        rewards, terms, truncs = {}, {}, {}
        for agent in live:
            i = self._index[agent]
            if i < C:
                rewards[agent] = float(res.collector_reward[0, i])
                truncs[agent] = timeout[i]
                terms[agent] = bool(ended[i]) and not timeout[i]
            else:
                rewards[agent] = float(res.intruder_reward[0, i - C])
                terms[agent], truncs[agent] = done and not world_timeout, world_timeout
        return rewards, terms, truncs

    # ------------------------------------------------------------------ outputs
    def _observations(self, res, agents) -> dict[str, np.ndarray]:
        C = self.cfg.collectors
        co = np.ascontiguousarray(res.collector_obs[0])
        io = np.ascontiguousarray(res.intruder_obs[0])
        return {x: (co[i] if i < C else io[i - C]) for x in agents
                for i in (self._index[x],)}

    def _row(self) -> dict[str, Any]:
        """The core's row 0 as ``Core.row_info`` gives it (the same values: float64 positions
        and headings from the state's dtype, Python scalars), but ``cause`` as codes into
        ``CAUSES`` and only the fields the infos read: the per-step part of the env's
        overhead, read straight from the core's batch-last arrays."""
        core = self.core
        return {"t": int(core._t[0]),
                "positions": np.stack([core._x[:, 0], core._y[:, 0]], -1).astype(np.float64),
                "headings": core._hd[:, 0].astype(np.float64).tolist(),
                "connected": core._conn[:, 0].tolist(),
                "data_collected": core._data[:, 0].astype(np.float64).tolist(),
                "episode_return": core._ret[:, 0].tolist(),
                "success": core._success[:, 0].tolist(),
                "cause": core._cause[:, 0].tolist()}

    def _infos(self, row: dict, agents, collected) -> dict[str, dict]:
        """Every agent's info: the keys ``INFO_KEYS`` with the same types and shapes on every
        step (spec-based clients build their specs from ``reset``'s infos)."""
        C = self.cfg.collectors
        infos = {}
        for agent in agents:
            i = self._index[agent]
            info = {"position": row["positions"][i].copy(), "heading": row["headings"][i],
                    "t": row["t"]}
            if i < C:
                info |= {"collected": float(collected[i]),
                         "data_collected": row["data_collected"][i], "gn": row["connected"][i],
                         "success": bool(row["success"][i]), "cause": row["cause"][i],
                         "episode_return": row["episode_return"][i]}
            else:
                info |= {"collected": 0.0, "data_collected": 0.0, "gn": -1, "success": False,
                         "cause": 0, "episode_return": float(self._intruder_return[i - C])}
            infos[agent] = info
        return infos

    def _collector_xy(self, row: dict) -> np.ndarray:
        return row["positions"][: self.cfg.collectors].copy()

    # ------------------------------------------------------------------ render
    def render(self):
        """The current frame (``render_mode="rgb_array"``: an [H, W, 3] uint8 array) or a
        window update (``"human"``: ``None``), for the ``render_mode`` given at construction
        (PettingZoo's ``render()`` takes no mode)."""
        if self.render_mode is None:
            warnings.warn("render() called without a render_mode; pass render_mode='rgb_array' "
                          "or 'human' to the env", stacklevel=2)
            return None
        if self.task is None:
            raise RuntimeError("render() called before reset()")
        from .render import Renderer, Snapshot

        if self._renderer is None:
            self._renderer = Renderer(human=self.render_mode == "human",
                                      fps=self.metadata["render_fps"])
        frame = self._renderer.draw(self.cfg, self.task, Snapshot.from_core(self.core, 0),
                                    np.asarray(self._trajectory))
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_renderer"] = None  # a matplotlib figure does not travel (SuperSuit pickles envs)
        return state


class _ActionCheck(BaseWrapper):
    """AEC: rejects a bad action at the agent's own turn, not at the end of the cycle when the
    parallel env would see it (by then the AEC wrapper has already stored earlier actions)."""

    def step(self, action) -> None:
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            if action is not None:
                raise ValueError(f"{agent} has ended: its action must be None, got {action!r}")
        else:
            self.unwrapped.check_action(agent, action)
        super().step(action)


def parallel_env(**config: Any) -> UAVSwarmEnv:
    """The ParallelEnv; ``config``: WorldConfig fields, ``cfg``, ``render_mode``, ``tasks``,
    ``task_sampler`` (see :class:`UAVSwarmEnv`)."""
    return UAVSwarmEnv(**config)


def raw_env(**config: Any):
    """The AEC view without the action check and outer order enforcement."""
    return parallel_to_aec(parallel_env(**config))


def env(**config: Any):
    """The AEC view (``parallel_to_aec``), actions checked at each agent's turn, order-enforced."""
    return OrderEnforcingWrapper(_ActionCheck(raw_env(**config)))


def register() -> None:
    """Register ``uavswarm/uavswarm_v0`` in PettingZoo's registries (idempotent)."""
    import pettingzoo

    try:  # the registry exists from pettingzoo 1.27 on; older releases have no pettingzoo.make
        from pettingzoo.env_registry.registration import aec_registry, parallel_registry
    except ImportError:
        return

    norm = REGISTRY_ID.replace("_v0", "-v0")
    versioned = f"{__package__}.{ENV_NAME}"  # uavswarm.uavswarm_v0, which re-exports these
    if norm not in parallel_registry:
        pettingzoo.register("parallel", REGISTRY_ID, entry_point=f"{versioned}:parallel_env")
    if norm not in aec_registry:
        pettingzoo.register("aec", REGISTRY_ID, entry_point=f"{versioned}:env")

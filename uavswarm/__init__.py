"""uavswarm: UAV trajectory design for wireless data collection, as a batched multi-agent world.

The world of "Trajectory Design for Unmanned Aerial Vehicles via Meta-Reinforcement Learning":
a collector UAV flies from (0, 0) to the final area, collecting data from ground nodes, among
intruder UAVs that it senses only within its sensing range.

``uavswarm.env`` is the AEC factory, as in PettingZoo's env modules; the env's implementation is
the module ``uavswarm.swarm_env`` and ``uavswarm.uavswarm_v0`` its versioned entry point.
"""

from . import uavswarm_v0
from . import wrappers as _wrappers
from .config import ConfigError, WorldConfig
from .core import CAUSES, Core, StepResult, random_walk_actions
from .layout import ObservationLayout, collector_obs_dim, intruder_obs_dim, observation_layout
from .swarm_env import (
    AGENT_GROUPS,
    INFO_KEYS,
    UAVSwarmEnv,
    UnknownArgumentError,
    env,
    global_state,
    parallel_env,
    raw_env,
)
from .tasks import Task, TaskSampler, load_tasks, save_tasks
from .vector import CollectorVectorEnv
from .wrappers import (
    AgentGymEnv,
    CollectorGymEnv,
    FlyStraight,
    RandomWalk,
    ScriptedAgents,
    collectors_env,
    collectors_parallel_env,
    resolve_intruder_policy,
    with_intruders,
    with_random_intruders,
)

uavswarm_v0.register()  # pettingzoo.make("parallel" | "aec", "uavswarm/uavswarm_v0")
_wrappers.register()  # gymnasium.make / make_vec("uavswarm/Collector-v0")

__all__ = ["AGENT_GROUPS", "AgentGymEnv", "CAUSES", "CollectorGymEnv", "CollectorVectorEnv",
           "ConfigError", "Core", "FlyStraight", "INFO_KEYS", "ObservationLayout", "RandomWalk",
           "ScriptedAgents", "StepResult", "Task", "TaskSampler", "UAVSwarmEnv",
           "UnknownArgumentError", "WorldConfig", "collector_obs_dim", "collectors_env",
           "collectors_parallel_env", "env", "global_state", "intruder_obs_dim",
           "resolve_intruder_policy", "load_tasks", "observation_layout", "parallel_env",
           "random_walk_actions", "raw_env", "save_tasks", "uavswarm_v0", "with_intruders",
           "with_random_intruders"]

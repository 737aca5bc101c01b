"""uavswarm: UAV trajectory design for wireless data collection, as a batched multi-agent world.

The world of "Trajectory Design for Unmanned Aerial Vehicles via Meta-Reinforcement Learning":
a collector UAV flies from (0, 0) to the final area, collecting data from ground nodes, among
intruder UAVs that it senses only within its sensing range.
"""

from .config import ConfigError, WorldConfig
from .core import CAUSES, Core, StepResult, collector_obs_dim, intruder_obs_dim
from .tasks import Task, TaskSampler, load_tasks, save_tasks

__all__ = ["CAUSES", "ConfigError", "Core", "StepResult", "Task", "TaskSampler", "WorldConfig",
           "collector_obs_dim", "intruder_obs_dim", "load_tasks", "save_tasks"]

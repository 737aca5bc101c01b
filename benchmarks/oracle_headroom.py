"""How much better than the diagonal a collector could do: two scripted collectors on a task set.

- ``straight``: always action 2 (no turn, ``agents.baselines.NoTurn``): the diagonal from
  (0, 0) to the final area.
- ``oracle``: *privileged* (``agents.baselines.NearestGNOracle``: reads every GN's position and
  remaining data from the core): flies to the nearest GN that still has data, and heads for the
  final area's centre once every GN is empty or the slots left are just enough to get there
  (+3).  Turns are the paper's ±60° actions.

Both are played by ``agents.rollout.rollout`` (random-walk intruders, the episodes drawn from
``--seed``), so the two meet the same intruder starts and walks as long as their episodes last.

Usage: ``python benchmarks/oracle_headroom.py [TASKS.json] [--episodes 20] [--seed 0]``
(default: 200 tasks of ``TaskSampler().sample(200, seed=1)``).  Prints mean ± 95 % CI over tasks
(Student's t).
"""

from __future__ import annotations

import argparse

import numpy as np

from agents.adapt import ci95
from agents.baselines import NearestGNOracle, NoTurn
from agents.rollout import rollout
from uavswarm import Core, TaskSampler, WorldConfig
from uavswarm.tasks import load_tasks


def run(cfg: WorldConfig, tasks, episodes: int, mode: str, seed: int = 0) -> dict[str, float]:
    """Mean and 95 % CI over tasks of data collected, success rate and reward of ``mode``
    (``straight`` or ``oracle``) over ``episodes`` episodes of each task."""
    core = Core(cfg, len(tasks) * episodes)
    collector = NoTurn(cfg) if mode == "straight" else NearestGNOracle(cfg, core)
    per_task = rollout(cfg, tasks, collector, episodes, seed, core=core).per_task()
    out = {}
    for key in ("data_collected", "success_rate", "reward"):
        out[key] = float(per_task[key].mean())
        out[key + "_ci"] = float(ci95(per_task[key]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("tasks", nargs="?", help="a task file (uavswarm.save_tasks)")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0, help="seed of the episodes")
    args = ap.parse_args()
    cfg = WorldConfig()
    tasks = load_tasks(args.tasks) if args.tasks else TaskSampler(cfg).sample(200, seed=1)
    total = np.mean([t.gn_data.sum() for t in tasks])
    print(f"{len(tasks)} tasks x {args.episodes} episodes; data per task {total:.2f}")
    for mode in ("straight", "oracle"):
        r = run(cfg, tasks, args.episodes, mode, args.seed)
        print(f"{mode:9s} data {r['data_collected']:.2f} ± {r['data_collected_ci']:.2f}   "
              f"success {100 * r['success_rate']:.1f} ± {100 * r['success_rate_ci']:.1f} %   "
              f"reward {r['reward']:.1f} ± {r['reward_ci']:.1f}")


if __name__ == "__main__":
    main()

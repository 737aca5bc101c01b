"""How much better than the diagonal a collector could do: two scripted collectors on a task set.

- ``straight``: always action 2 (no turn): the diagonal from (0, 0) to the final area.
- ``oracle``: *privileged* (reads every GN's position and remaining data from the core): flies to
  the nearest GN that still has data, and heads for the final area's centre once every GN is
  empty or the slots left are just enough to get there (+3).  Turns are the paper's ±60° actions.

Usage: ``python benchmarks/oracle_headroom.py [TASKS.json] [--episodes 20]`` (default: 200 tasks
of ``TaskSampler().sample(200, seed=1)``).  Prints mean ± 95 % CI over tasks (Student's t).
"""

from __future__ import annotations

import argparse

import numpy as np

from agents.adapt import ci95
from uavswarm import Core, TaskSampler, WorldConfig
from uavswarm.tasks import load_tasks


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def run(cfg: WorldConfig, tasks, episodes: int, mode: str, seed: int = 0) -> dict[str, float]:
    B = len(tasks) * episodes
    core = Core(cfg, B)
    core.reset([t for t in tasks for _ in range(episodes)], seed=seed)
    turn = np.asarray(cfg.turn_angles)
    fa = np.asarray(cfg.final_area_center)
    rows = np.arange(B)
    for _ in range(cfg.horizon):
        pos, hd = core.pos[:, 0], core.heading[:, 0]
        if mode == "straight":
            a = np.full(B, cfg.n_actions // 2)
        else:
            gp, rem = core.gn_pos, core.gn_remaining
            d = np.linalg.norm(gp - pos[:, None], axis=-1) + np.where(rem > 1e-9, 0, np.inf)
            j, has = d.argmin(1), np.isfinite(d.min(1))
            need = np.linalg.norm(fa - pos, axis=-1) / cfg.collector_step + 3
            home = ~has | (cfg.horizon - core.t <= need)
            tgt = np.where(home[:, None], fa, gp[rows, j])
            want = np.arctan2(tgt[:, 1] - pos[:, 1], tgt[:, 0] - pos[:, 0])
            a = np.abs(_wrap(want[:, None] - hd[:, None] - turn[None])).argmin(1)
        if core.step(a[:, None]).done.all():
            break
    out = {}
    n = len(tasks)
    for key, arr in (("data_collected", core.data_collected), ("success_rate", core.success),
                     ("reward", core.episode_return)):
        per_task = np.asarray(arr, float).reshape(n, episodes).mean(1)
        out[key] = float(per_task.mean())
        out[key + "_ci"] = float(ci95(per_task))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("tasks", nargs="?", help="a task file (uavswarm.save_tasks)")
    ap.add_argument("--episodes", type=int, default=20)
    args = ap.parse_args()
    cfg = WorldConfig()
    tasks = load_tasks(args.tasks) if args.tasks else TaskSampler(cfg).sample(200, seed=1)
    total = np.mean([t.gn_data.sum() for t in tasks])
    print(f"{len(tasks)} tasks x {args.episodes} episodes; data per task {total:.2f}")
    for mode in ("straight", "oracle"):
        r = run(cfg, tasks, args.episodes, mode)
        print(f"{mode:9s} data {r['data_collected']:.2f} ± {r['data_collected_ci']:.2f}   "
              f"success {100 * r['success_rate']:.1f} ± {100 * r['success_rate_ci']:.1f} %   "
              f"reward {r['reward']:.1f} ± {r['reward_ci']:.1f}")


if __name__ == "__main__":
    main()

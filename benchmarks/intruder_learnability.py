"""Can intruders learn to hit a fixed collector in ``pursuing_intruders``' world at all?

From a random initialisation, ``--updates`` Adam updates (``agents.learners.intruders.
adapt_intruders``: the meta-test's inner loop of ``pursuing_intruders_meta``, here run long)
of one intruder policy shared by the 4 intruders, against one built-in collector on
``--tasks`` tasks, ``--episodes`` episodes per task and update; prints the collector's
collision rate averaged over blocks of 20 updates.  The world is ``pursuing_intruders``'
(4 intruders of 7 m steps, rewarded for a hit, 15 m sensing).

``--loss baseline``: reward-to-go, per-slot baseline and standardised weights (the scenario's
loss without its entropy bonus); ``--loss linear``: reward-to-go, the linear value baseline,
GAE λ = 0.9 and standardised weights.

Usage (what docs/results/pursuing_intruders_meta/report.md quotes)::

    python benchmarks/intruder_learnability.py straight --updates 100 --lr 0.01 --loss baseline
    python benchmarks/intruder_learnability.py straight --updates 100 --lr 0.03 --loss linear
"""

from __future__ import annotations

import argparse
from functools import partial

import torch

from agents.baselines import BUILTIN_COLLECTORS, baseline_collector
from agents.learners.intruders import adapt_intruders
from agents.loss import LossConfig
from agents.policy import PolicySpec, init_params
from uavswarm import TaskSampler, WorldConfig

LOSSES = {
    "baseline": LossConfig(reward_to_go=True, baseline=True, normalize=True),
    "linear": LossConfig(reward_to_go=True, value_baseline="linear", gae_lambda=0.9,
                         normalize=True),
}


def curve(opponent: str, updates: int, lr: float, loss: str, tasks: int = 10,
          episodes: int = 20) -> list[float]:
    """The collector's collision rate (%) per block of 20 updates (the last block shorter)."""
    cfg = WorldConfig(intruders=4, intruder_reward="pursue", intruder_step=7.0,
                      sensing_range=15.0)
    task_set = TaskSampler(cfg).sample(tasks, seed=0)
    phi = init_params(PolicySpec.for_intruder(cfg), 1, seed=0)
    _, c = adapt_intruders(cfg, task_set, {i: phi for i in range(cfg.intruders)},
                           partial(baseline_collector, opponent), updates=updates,
                           episodes=episodes, lr=lr, seed=1, loss_cfg=LOSSES[loss])
    per_update = c.mean(1)
    return [round(100 * float(per_update[i:i + 20].mean()), 1) for i in range(0, updates, 20)]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("opponent", choices=sorted(BUILTIN_COLLECTORS))
    parser.add_argument("--updates", type=int, default=100)
    parser.add_argument("--lr", type=float, default=0.01)
    parser.add_argument("--loss", choices=sorted(LOSSES), default="baseline")
    parser.add_argument("--tasks", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    for name in ("updates", "tasks", "episodes", "threads"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    torch.set_num_threads(args.threads)
    blocks = curve(args.opponent, args.updates, args.lr, args.loss, args.tasks, args.episodes)
    print(args.opponent, args.loss, f"lr {args.lr:g}:",
          "collision % per block of 20 updates:", blocks)


if __name__ == "__main__":
    main()

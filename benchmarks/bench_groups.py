"""Wall time of one per-agent FOMAML meta-iteration with N collector groups (``--algo agents``,
each collector its own φ) against one group (every collector sharing one φ) in the same world
of N collectors, at the paper's scale.

    python benchmarks/bench_groups.py             # N = 1, 2, 4; ~2-4 min on 2 CPU cores
    python benchmarks/bench_groups.py --quick     # fewer repetitions

Paper scale (Table I): K = 20 tasks, I = 20 inner updates, E = 20 episodes, T = 50 slots,
3 random-walk intruders, N collectors 2 m apart.  N groups share every rollout (one batched
rollout of K×E episodes per inner update for all groups; ``agents.learners.groups``): only the
policy passes, the losses and the Adam steps multiply.  The target (issue 10): N groups cost at
most 1 + 0.25·(N − 1) times the one group's meta-iteration.

Both learners start every timed meta-iteration from the same φ in every group (the one
group's φ_0 copied into each), so their episodes have the same length distribution; the
mean episode length of each is shown, and the ratio per episode-slot played corrects for what
difference remains.  torch runs on ``--threads`` thread(s).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import bench_meta  # benchmarks/ is sys.path[0] when run as a script; it adds the checkout
import torch

from agents.learners import TrainConfig, make_learner
from uavswarm import TaskSampler, WorldConfig

CHECKOUT = bench_meta.ROOT


def members(learner) -> list:
    """The learners whose φ a timed iteration restores (one for a plain learner)."""
    return list(getattr(learner, "members", {"": learner}).values())


def timed(learner, phi: dict, reps: int) -> dict:
    """``reps`` meta-iterations, every group's φ set to ``phi`` before each; the median and
    best seconds, and the mean slots per collector-episode of every rollout played."""
    lengths = []
    target = learner if hasattr(learner, "_play") else None
    if target is not None:
        play = target._play

        def counting(tasks, reqs, rng):
            out = play(tasks, reqs, rng)
            lengths.append((target._last.length.sum(), target._last.length.size))
            return out
        target._play = counting
    secs = []
    for _ in range(reps):
        with torch.no_grad():
            for m in members(learner):
                for n, v in m.phi.items():
                    v.copy_(phi[n])
        t0 = time.perf_counter()
        learner.step()
        secs.append(time.perf_counter() - t0)
    if target is not None:
        del target._play
    slots = sum(s for s, _ in lengths)
    return {"seconds": statistics.median(secs), "best": min(secs),
            "length": slots / max(sum(n for _, n in lengths), 1),
            "slot_seconds": sum(secs) / max(slots, 1)}


def groups_for(n: int, shared: bool) -> list[dict]:
    if shared:
        return [{"name": "datacollectors", "algo": "fomaml", "role": "collector",
                 "indices": list(range(n))}]
    return [{"name": f"datacollector_{c}", "algo": "fomaml", "role": "collector", "indices": [c]}
            for c in range(n)]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=3, help="timed meta-iterations per learner")
    ap.add_argument("--collectors", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--quick", action="store_true", help="--reps 2")
    args = ap.parse_args(argv)
    if args.quick:
        args.reps = 2
    torch.set_num_threads(args.threads)
    tc = TrainConfig(algo="agents")  # the paper's K, I, E, α, β, γ
    print(f"per-agent FOMAML meta-iteration, K={tc.meta_batch} I={tc.inner_updates} "
          f"E={tc.episodes} T=50, 3 intruders; torch {torch.__version__}, {args.threads} "
          f"thread(s), {os.cpu_count()} CPU(s), {platform.processor() or '?'}\n")
    head = (f"{'collectors':>10}{'1 group s/it':>14}{'N groups s/it':>15}{'ratio':>7}"
            f"{'target':>8}{'ep. length 1/N':>16}{'ratio/slot':>12}")
    print(head)
    print("-" * len(head))
    for n in args.collectors:
        cfg = WorldConfig(collectors=n)
        tasks = TaskSampler(cfg).sample(100, seed=0)
        one = make_learner(cfg, tasks, tc, groups=groups_for(n, True))
        many = make_learner(cfg, tasks, tc, groups=groups_for(n, False))
        phi = {k: v.clone() for k, v in one.phi.items()}
        one.step()  # warm caches and allocator
        many.step()
        a, b = timed(one, phi, args.reps), timed(many, phi, args.reps)
        print(f"{n:>10}{a['seconds']:>14.3f}{b['seconds']:>15.3f}"
              f"{b['seconds'] / a['seconds']:>6.2f}x{1 + 0.25 * (n - 1):>7.2f}x"
              f"{a['length']:>9.1f} /{b['length']:>5.1f}"
              f"{b['slot_seconds'] / a['slot_seconds']:>11.2f}x")
    print("\nratio = N groups / 1 group (median s per meta-iteration, the same world); target "
          "= 1 + 0.25 (N - 1);\nep. length: mean slots per collector-episode; ratio/slot: the "
          "same ratio per slot played.")


if __name__ == "__main__":
    main()

"""Wall time of one FOMAML meta-iteration at the paper's scale, beside the loop a user would
otherwise write.

    python benchmarks/bench_meta.py               # ~1-2 min on 2 CPU cores
    python benchmarks/bench_meta.py --quick       # fewer repetitions, ~1 min
    python benchmarks/bench_meta.py --checkpoint none   # without the trained-φ row

Paper scale (Table I): K = 20 tasks, I = 20 inner updates (19 Adam updates + the meta-gradient),
E = 20 episodes per update, T = 50 slots, 3 random-walk intruders: 8,000 episodes per
meta-iteration.

*batched*: ``agents.learners.FOMAML.step()``: every update plays the K×E = 400 episodes in one
rollout on the batched core, with the K task-specific policies stacked on a task axis (one
batched forward per slot), one loss summed over tasks, one stacked Adam.

*naive*: what one writes otherwise: one ``torch.nn.Sequential`` and one Adam per task, the
PettingZoo ``uavswarm.parallel_env()`` stepped episode by episode, the collector acting from
``Categorical(logits=model(obs))``, the intruders from ``env.action_space(agent).sample()``,
eq. (6) per episode.  It is too slow to run whole: the table times the inner loop of
``--naive-tasks`` task(s) (all I updates × E episodes each) and **extrapolates** linearly to K
tasks (the tasks are independent, so that is what K of them cost in sequence); the meta-update
itself is negligible in both.

Both play the same φ, so their episodes have the same length distribution (shown: the cost
per meta-iteration grows with it).  Rows: a fresh φ_0 (episodes end within a few slots), φ
after ``--warmup`` meta-iterations, and the trained φ of ``--checkpoint`` (default
``benchmarks/data/paper_adapt_fomaml_s0.pt``: FOMAML of ``paper_adapt``, seed 0, after its
1000 iterations at full size; its episodes run as long as they do late in that training,
≈ 15 slots).  With a checkpoint, every row times the learner of the checkpoint's own training
configuration (``meta["train_config"]``: paper_adapt's per-task meta-steps, first+last
meta-gradient, entropy bonus), i.e. a meta-iteration of that training; without one, the
paper's ``TrainConfig()``.  torch runs on ``--threads`` thread(s) for both loops.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, ROOT)

import torch  # noqa: E402
from torch import nn  # noqa: E402

import uavswarm  # noqa: E402
from agents.checkpoint import load_checkpoint  # noqa: E402
from agents.learners import TrainConfig, make_learner  # noqa: E402
from uavswarm import TaskSampler, WorldConfig  # noqa: E402


def model_from(phi) -> nn.Sequential:
    """One ``nn.Linear`` stack holding φ (the naive user's model)."""
    sizes = [phi["w1"].shape[1], phi["w1"].shape[2], phi["w2"].shape[2], phi["w3"].shape[2]]
    m = nn.Sequential(nn.Linear(sizes[0], sizes[1]), nn.ReLU(), nn.Linear(sizes[1], sizes[2]),
                      nn.ReLU(), nn.Linear(sizes[2], sizes[3]))
    with torch.no_grad():
        for i, lin in enumerate(m[::2], start=1):
            lin.weight.copy_(phi[f"w{i}"][0].T)
            lin.bias.copy_(phi[f"b{i}"][0, 0])
    return m


def naive_task(cfg: WorldConfig, task, phi, tc: TrainConfig, seed: int) -> dict:
    """One task's FOMAML inner loop the naive way; returns seconds, episodes, steps."""
    env = uavswarm.parallel_env(cfg=cfg)
    for agent in env.possible_agents:
        env.action_space(agent).seed(seed)
    model = model_from(phi)
    opt = torch.optim.Adam(model.parameters(), lr=tc.inner_lr)
    disc = tc.loss.gamma ** torch.arange(1, cfg.horizon + 1, dtype=torch.float32)
    t0 = time.perf_counter()
    steps = episodes = 0
    returns = []
    for update in range(tc.inner_updates):
        losses = []
        for _ in range(tc.episodes):
            obs, _ = env.reset(seed=seed, options={"task": task})
            seed += 1
            logps, rewards = [], []
            while env.agents:
                dist = torch.distributions.Categorical(logits=model(
                    torch.as_tensor(obs["datacollector_0"])))
                a = dist.sample()
                actions = {ag: env.action_space(ag).sample() for ag in env.agents
                           if ag != "datacollector_0"}
                actions["datacollector_0"] = int(a)
                obs, rew, term, trunc, info = env.step(actions)
                logps.append(dist.log_prob(a))
                rewards.append(rew["datacollector_0"])
            H = len(rewards)
            r = torch.tensor(rewards, dtype=torch.float32) * disc[:H]  # eq. (6): γ^i r_i
            g = torch.flip(torch.cumsum(torch.flip(r, [0]), 0), [0])
            losses.append(-(g * torch.stack(logps)).sum() / H)
            steps += H
            episodes += 1
            returns.append(sum(rewards))
        opt.zero_grad()
        torch.stack(losses).mean().backward()
        if update < tc.inner_updates - 1:
            opt.step()  # θ_i; the last gradient is the task's meta-gradient, kept in .grad
    return {"seconds": time.perf_counter() - t0, "episodes": episodes, "steps": steps,
            "reward": float(np.mean(returns))}


def batched(learner, phi, reps: int) -> dict:
    """``reps`` meta-iterations from φ (restored before each); median seconds."""
    secs, cpus, lengths = [], [], []
    collect = type(learner).collect

    def counting(self, tasks, params, rng):  # the episode lengths of every rollout
        batch = collect(self, tasks, params, rng)
        lengths.append(batch.length.sum())
        return batch

    learner.collect = counting.__get__(learner)
    for _ in range(reps):
        with torch.no_grad():
            for n, v in learner.phi.items():
                v.copy_(phi[n])
        t0, c0 = time.perf_counter(), time.process_time()
        learner.step()
        secs.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    del learner.collect
    episodes = reps * learner.tc.meta_batch * learner.tc.inner_updates * learner.tc.episodes
    return {"seconds": statistics.median(secs), "best": min(secs),
            "cpu": statistics.median(cpus),
            "length": float(np.sum(lengths)) / episodes,
            "slot_seconds": float(np.sum(secs) / np.sum(lengths))}


TRAINED = os.path.join(ROOT, "benchmarks", "data", "paper_adapt_fomaml_s0.pt")


def trained(path: str):
    """``(world, training configuration, φ)`` of a FOMAML checkpoint (``agents.checkpoint``)."""
    ck = load_checkpoint(path)
    tc = TrainConfig.from_dict(ck.meta["train_config"]) if "train_config" in ck.meta \
        else TrainConfig()
    return ck.cfg, tc, {n: v.clone() for n, v in ck.params.items()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=5, help="timed batched meta-iterations per row")
    ap.add_argument("--naive-tasks", type=int, default=2,
                    help="tasks the naive loop times (0: no naive loop)")
    ap.add_argument("--warmup", type=int, default=20,
                    help="meta-iterations that make the second row's φ (0: one row only)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (both loops)")
    ap.add_argument("--checkpoint", default=TRAINED,
                    help="a trained FOMAML checkpoint for the last row ('none': no such row)")
    ap.add_argument("--quick", action="store_true", help="--reps 2 --warmup 10")
    args = ap.parse_args(argv)
    if args.quick:
        args.reps, args.warmup = 2, 10
    torch.set_num_threads(args.threads)
    cfg, tc = WorldConfig(), TrainConfig()  # the paper's K, I, E, α, β, γ
    if args.checkpoint != "none":
        cfg, tc, phi_trained = trained(args.checkpoint)
    tasks = TaskSampler(cfg).sample(100, seed=0)  # as [tasks] n_train = 100, seed = 0
    learner = make_learner(cfg, tasks, tc)
    learner.step()  # warm caches and allocator
    phis = [("phi_0 (fresh)", {n: v.clone() for n, v in make_learner(cfg, tasks, tc).phi.items()})]
    if args.warmup:
        trainer = make_learner(cfg, tasks, tc)
        for _ in range(args.warmup):
            trainer.step()
        phis.append((f"phi after {args.warmup} meta-its",
                     {n: v.clone() for n, v in trainer.phi.items()}))
    if args.checkpoint != "none":
        phis.append(("phi trained (checkpoint)", phi_trained))
    print(f"FOMAML meta-iteration, K={tc.meta_batch} I={tc.inner_updates} E={tc.episodes} "
          f"T={cfg.horizon}, {cfg.intruders} intruders; torch {torch.__version__}, "
          f"{args.threads} thread(s), {os.cpu_count()} CPU(s), {platform.processor() or '?'}")
    source = "TrainConfig()" if args.checkpoint == "none" else "the checkpoint's"
    print(f"training configuration: {source} (meta_steps={tc.meta_steps}, "
          f"meta_gradient={tc.meta_gradient}, "
          f"entropy_coef={tc.loss.entropy_coef:g})")
    print(f"naive: {args.naive_tasks} task(s)' inner loop timed, extrapolated x"
          f"{tc.meta_batch // max(args.naive_tasks, 1)} to {tc.meta_batch} tasks\n")
    head = (f"{'policy':<24}{'batched s/it':>13}{'(best)':>8}{'CPU s/it':>9}{'naive s/it':>12}"
            f"{'ratio':>7}{'ep. length b/n':>16}{'ratio/slot':>12}")
    print(head)
    print("-" * len(head))
    for name, phi in phis:
        b = batched(learner, phi, args.reps)
        if not args.naive_tasks:  # --naive-tasks 0: the batched learner alone
            print(f"{name:<24}{b['seconds']:>13.3f}{b['best']:>8.3f}{b['cpu']:>9.3f}{'-':>12}{'-':>7}"
                  f"{b['length']:>8.1f} /  -  {'-':>11}")
            continue
        runs = [naive_task(cfg, tasks[i], phi, tc, seed=1000 * i)
                for i in range(args.naive_tasks)]
        per_task = sum(r["seconds"] for r in runs) / len(runs)
        naive = per_task * tc.meta_batch
        nsteps = sum(r["steps"] for r in runs)
        nlen = nsteps / sum(r["episodes"] for r in runs)
        per_slot = sum(r["seconds"] for r in runs) / nsteps / b["slot_seconds"]
        print(f"{name:<24}{b['seconds']:>13.3f}{b['best']:>8.3f}{b['cpu']:>9.3f}{naive:>11.1f}*"
              f"{naive / b['seconds']:>6.0f}x{b['length']:>8.1f} /{nlen:>5.1f}{per_slot:>11.0f}x")
    print("\n* extrapolated from the timed task(s).  CPU s/it: the process's CPU seconds (all "
          "its threads) per\n  batched meta-iteration (median), which other jobs on a shared "
          "machine change less than the wall time.\n  ratio = naive / batched (median) per "
          "meta-iteration;\n  ep. length: mean slots per episode, batched (every rollout of the "
          "timed meta-iterations) / naive;\n  ratio/slot: the same ratio per episode-slot played, "
          "which corrects for the two playing episodes of different mean length.")


if __name__ == "__main__":
    main()

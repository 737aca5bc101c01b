"""``uavswarm adapt``: a checkpoint's φ adapted to tasks, the reward after each update (Figs.
3(a)/4(a)).

The default tasks are the scenario's Task I and Task II; ``--tasks N`` takes the first N unseen
tasks, ``--task-seed`` draws them.  Written: ``adapt_curve.csv`` (reward, success and data per
update and task), ``adapt.json``, ``adapt.png`` and ``adapted.pt`` (one adapted copy of φ per
task, a checkpoint that ``evaluate``, ``render`` and ``study`` read; a per-agent run's other
collector groups beside it, :func:`adapted_files`).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from agents.adapt import adapt, ci95
from agents.checkpoint import save_checkpoint

from . import plots
from .checkpoints import Loaded, checkpoint_scenario, choose_tasks, group_file, load_for
from .report import text_table, write_csv, write_json
from .runfolder import check_outputs, hold
from .scenario import Scenario

ADAPT_FILES = ("adapt_curve.csv", "adapt.json", "adapt.png", "adapted.pt")


def adapt_checkpoint(path: str | Path, scn: Scenario, out: Path, *, updates: int | None,
                     n_tasks: int | None, lr: float | None, episodes: int | None,
                     seed: int | None, task_seed: int | None = None, log=print) -> dict:
    """Adapt a checkpoint's φ to tasks and report the reward per update (Figs. 3(a)/4(a));
    the default tasks are Task I and Task II.  Writes ``adapt_curve.csv``, ``adapt.json``,
    ``adapt.png`` and ``adapted.pt`` (one adapted copy per task), after checking them
    (``runfolder.check_outputs``: ``adapted.pt`` may not be the checkpoint adapted)."""
    check_outputs(out, ADAPT_FILES, inputs=[path])
    ld = load_for(path, scn)
    if ld.agents is not None:  # the other groups' adapted files may not be inputs either
        check_outputs(out, tuple(adapted_files(ld, ld.agents)), inputs=[path, *(
            group_file(path, g["name"]) for g in ld.groups[1:])])
    ev = scn.eval
    updates = ev.updates if updates is None else updates
    episodes = ev.episodes if episodes is None else episodes
    lr = ev.lr if lr is None else lr
    seed = ev.seed if seed is None else seed
    if n_tasks is None and task_seed is None:
        tasks, names = choose_tasks(scn, task_set="figure", world=ld.cfg), ["Task I", "Task II"]
    else:
        tasks = choose_tasks(scn, n_tasks, task_seed, world=ld.cfg)
        names = [f"task {i}" for i in range(len(tasks))]
    res = adapt(ld.cfg, tasks, ld.play, updates=updates, episodes=episodes, lr=lr, seed=seed,
                loss_cfg=scn.loss_config())
    out.mkdir(parents=True, exist_ok=True)
    rows = [{"update": j, "task": names[k], "reward": float(res.curve[j, k]),
             "success_rate": float(res.success_curve[j, k]),
             "data_collected": float(res.data_curve[j, k])}
            for j in range(res.curve.shape[0]) for k in range(len(tasks))]
    write_csv(out / "adapt_curve.csv", rows, ["update", "task", "reward", "success_rate",
                                              "data_collected"])
    before, after = res.curve[0], res.curve[-1]
    summary = {"n_tasks": len(tasks), "reward_before": float(before.mean()),
               "reward_before_ci": ci95(before), "reward_after": float(after.mean()),
               "reward_after_ci": ci95(after),
               "success_after": float(res.success_curve[-1].mean()),
               "data_after": float(res.data_curve[-1].mean())}
    write_json(out / "adapt.json", {"checkpoint": str(path), "scenario": scn.name,
                                    "settings": {"updates": updates, "episodes": episodes,
                                                 "lr": lr, "seed": seed},
                                    "summary": summary, "tasks": [t.to_dict() for t in tasks],
                                    "curve": res.curve.tolist()})
    meta = {**ld.meta, "adapted": {"updates": updates, "lr": lr, "episodes": episodes,
                                   "seed": seed, "tasks": names}}
    if ld.agents is not None:  # read back by ``load_for``: every group plays its own files
        meta["groups"] = [dict(g) for g in ld.groups]
    for name, params in adapted_files(ld, res.params).items():
        save_checkpoint(out / name, spec=ld.spec, cfg=ld.cfg, params=params, meta=meta)
    if len(tasks) <= 8:
        curves = {n: res.curve[:, k] for k, n in enumerate(names)}
    else:
        curves = {f"mean of {len(tasks)} tasks": res.curve.mean(1)}
    plots.validation_figure(
        {k: (np.arange(len(v)), v) for k, v in curves.items()}, out / "adapt.png",
        title=f"{ld.label}: reward during {updates} adaptation updates (lr {lr:g})",
        xlabel="adaptation update", ylabel="mean episode reward")
    table = [{"task": names[k], "GNs": tasks[k].n_gns, "reward @0": f"{res.curve[0, k]:.1f}",
              f"reward @{updates}": f"{res.curve[-1, k]:.1f}",
              "success": f"{100 * res.success_curve[-1, k]:.0f} %",
              "data": f"{res.data_curve[-1, k]:.2f}"} for k in range(min(len(tasks), 20))]
    log(f"adapting {ld.label} on {len(tasks)} task(s) of {scn.name!r}: {updates} updates x "
        f"{episodes} episodes, lr {lr:g} (sampled actions, as during adaptation)")
    log(text_table(table, list(table[0])))
    if len(tasks) > 20:
        log(f"... {len(tasks) - 20} more in adapt_curve.csv")
    log(f"mean reward before {summary['reward_before']:.1f}, after "
        f"{summary['reward_after']:.1f}")
    log(f"wrote {out / 'adapt_curve.csv'}, {out / 'adapt.json'}, {out / 'adapt.png'}, "
        f"{out / 'adapted.pt'}")
    return summary


def adapted_files(ld: Loaded, params: Any) -> dict[str, dict]:
    """Where ``adapt_checkpoint`` saves the adapted parameters: ``adapted.pt`` (the
    checkpoint's own policy, or a per-agent run's first collector group), and
    ``adapted_agent_<group>.pt`` for every other collector group."""
    if ld.agents is None:
        return {"adapted.pt": params}
    return {("adapted.pt" if j == 0 else group_file("adapted.pt", g["name"]).name):
            params[int(g["indices"][0])] for j, g in enumerate(ld.groups)}


def run(args: argparse.Namespace) -> int:
    """``uavswarm adapt CHECKPOINT ...`` (``scenarios.cli``): into ``--out``, by default
    ``adapt/`` beside the checkpoint."""
    scn = checkpoint_scenario(args.checkpoint, args.scenario, args.overrides, args.preset)
    with hold(args.out or args.checkpoint.parent / "adapt") as out:
        adapt_checkpoint(args.checkpoint, scn, out, updates=args.updates, n_tasks=args.tasks,
                         lr=args.lr, episodes=args.episodes, seed=args.seed,
                         task_seed=args.task_seed)
    return 0

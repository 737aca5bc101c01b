"""``uavswarm evaluate``: the Table II protocol for one checkpoint on a scenario's unseen tasks.

Per task: adapt ``--updates`` updates × ``--episodes`` episodes from the checkpoint's φ (0: no
update), then measure ``--eval-episodes`` fresh episodes (greedy unless ``--sample``); the data
collected, success rate and reward with 95 % CIs over the tasks, and how the episodes ended.
Written: ``evaluate.json``, ``evaluate.csv`` (the summary row, and a row per collector with
several) and ``evaluate_tasks.csv`` (per task); for a checkpoint with a collision head also
``calibration.json`` and ``reliability.png`` (the head's reliability diagram).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.adapt import evaluate
from agents.baselines import intruder_policy
from agents.calibration import head_calibration
from agents.rollout import rollout
from uavswarm.tasks import Task

from . import plots
from .checkpoints import Loaded, checkpoint_scenario, choose_tasks, collision_mask, load_for
from .report import fmt_row, text_table, write_csv, write_json
from .runfolder import check_outputs, hold
from .scenario import Scenario

EVALUATE_FILES = ("evaluate.json", "evaluate.csv", "evaluate_tasks.csv")
CALIBRATION_FILES = ("calibration.json", "reliability.png")
"""What a checkpoint with a collision head adds (:func:`head_calibration_files`)."""
SPLIT_COLUMNS = ("cause_collision_collector", "cause_collision_intruder")
"""With several collectors: the collisions with another collector and with intruders only."""
SUMMARY_COLUMNS = ("method", "n_tasks", "data_collected", "data_collected_ci", "success_rate",
                   "success_rate_ci", "reward", "reward_ci", "cause_goal", "cause_collision",
                   "cause_lost", "cause_deadline", "updates", "lr")


def evaluate_checkpoint(path: str | Path, scn: Scenario, out: Path, *, updates: int | None,
                        n_tasks: int | None, lr: float | None, episodes: int | None,
                        eval_episodes: int | None, seed: int | None, greedy: bool | None,
                        task_seed: int | None = None, intruder_checkpoint: str | None = None,
                        log=print) -> dict:
    """The Table II protocol for one checkpoint (``uavswarm evaluate``); writes
    ``evaluate.json``, ``evaluate.csv`` (the summary row) and ``evaluate_tasks.csv`` (per
    task), after checking them (``runfolder.check_outputs``).  ``intruder_checkpoint``: an
    intruder policy (``--intruder-policy``: a scripted name, an intruder checkpoint, sampled, or
    an import path; ``agents.baselines.intruder_policy``) plays every intruder, in the
    adaptation and the measured episodes, instead of the random walk."""
    check_outputs(out, EVALUATE_FILES + CALIBRATION_FILES, inputs=[path, intruder_checkpoint])
    ld = load_for(path, scn)
    intruder_policies = (intruder_policy(intruder_checkpoint, ld.cfg, greedy=False)
                         if intruder_checkpoint else None)
    ev = scn.eval
    settings = {"updates": ev.updates if updates is None else updates,
                "episodes": ev.episodes if episodes is None else episodes,
                "lr": ev.lr if lr is None else lr,
                "eval_episodes": ev.eval_episodes if eval_episodes is None else eval_episodes,
                "greedy": ev.greedy if greedy is None else greedy,
                "seed": ev.seed if seed is None else seed}
    tasks = choose_tasks(scn, n_tasks if n_tasks is not None else scn.tasks.n_eval, task_seed,
                         world=ld.cfg)
    res = evaluate(ld.cfg, tasks, ld.play, **settings, loss_cfg=scn.loss_config(),
                   intruder_policies=intruder_policies, collision_mask=collision_mask(scn, ld.play),
                   adapt_intruder_paths=scn.adapt_paths())
    summary = res.summary()
    method = (f"{ld.meta.get('algo', 'checkpoint')} "
              + ("(no update)" if settings["updates"] == 0 else
                 f"(adapt {settings['updates']}, lr {settings['lr']:g})"))
    row = {"method": method, **summary, "updates": settings["updates"], "lr": settings["lr"]}
    out.mkdir(parents=True, exist_ok=True)
    doc = json.loads(res.to_json())
    doc.update({"checkpoint": str(path), "scenario": scn.name, "method": method,
                "checkpoint_meta": {k: ld.meta.get(k) for k in ("algo", "iteration")},
                "intruders": str(intruder_checkpoint) if intruder_checkpoint else "random walk"})
    if ld.groups:
        doc["groups"] = list(ld.groups)
    if "c1" in ld.phi and ld.agents is None:
        doc["calibration"] = head_calibration_files(scn, ld, res, tasks, settings, out, log)
    write_json(out / "evaluate.json", doc)
    rows = [row, *agent_rows(summary, res.per_agent, row)]
    write_csv(out / "evaluate.csv", rows,
              SUMMARY_COLUMNS + (SPLIT_COLUMNS if res.per_agent else ()))
    per_task = res.to_csv_rows()
    write_csv(out / "evaluate_tasks.csv", per_task, list(per_task[0]))
    greedy_s = "greedy" if settings["greedy"] else "sampled"
    log(f"Table II protocol on {len(tasks)} unseen tasks of {scn.name!r}: "
        + ("no update" if settings["updates"] == 0 else
           f"adapt {settings['updates']} updates x {settings['episodes']} episodes "
           f"(lr {settings['lr']:g})")
        + f", then {settings['eval_episodes']} {greedy_s} episodes per task (95% CI over tasks)"
        + (f"; intruders: {intruder_checkpoint}" if intruder_checkpoint else ""))
    log(text_table([{"method": r["method"], **fmt_row(r)} for r in rows],
                   ["method", "data collected", "success (%)", "reward"]))
    log("endings: " + ", ".join(f"{c} {summary[f'cause_{c}']}"
                                for c in ("goal", "collision", "lost", "deadline"))
        + (f" (collisions in a slot that sensed no UAV: "
           f"{summary['cause_collision_unsensed']})" if "cause_collision_unsensed" in summary
           else "")
        + (f" (with collectors {summary['cause_collision_collector']}, with intruders "
           f"{summary['cause_collision_intruder']})" if res.per_agent else ""))
    log(f"wrote {out / 'evaluate.csv'}, {out / 'evaluate.json'}, {out / 'evaluate_tasks.csv'}")
    return row


def head_calibration_files(scn: Scenario, ld: Loaded, res: Any, tasks: Sequence[Task],
                           settings: Mapping[str, Any], out: Path, log=print) -> dict:
    """The collision head's calibration after the protocol's adaptation, for a checkpoint
    with a head (``agents.calibration``): ``eval_episodes`` *sampled* episodes per task of
    the adapted policy (as in adaptation and training: a greedy policy's taken actions are not
    the ones the head learned from), from a third stream of the seed, the taken actions'
    predictions against what ended the episode (the scenario's ``collision_label``); writes
    ``calibration.json`` and ``reliability.png`` and returns the summary."""
    params = res.adaptation.params if res.adaptation is not None else ld.play
    label = scn.train_config("fomaml").loss.collision_label
    batch = rollout(ld.cfg, tasks, params, settings["eval_episodes"],
                    np.random.default_rng([settings["seed"], 2]))
    cal = head_calibration(params, batch, label)
    doc = {"label": label, "episodes": "sampled", **cal.to_dict()}
    write_json(out / "calibration.json", doc)
    plots.reliability_figure(cal, out / "reliability.png",
                             title=f"{ld.label}: collision head ({label}), "
                                   f"{settings['eval_episodes']} sampled episodes x "
                                   f"{len(tasks)} tasks after adaptation")
    log(f"collision head ({label}): ECE {cal.ece:.4f}, Brier {cal.brier:.4f} over {cal.n} "
        f"sampled slots; wrote {out / 'calibration.json'}, {out / 'reliability.png'}")
    return {"ece": cal.ece, "brier": cal.brier, "label": label}


def agent_rows(summary: Mapping[str, Any], per_agent: Mapping[str, Any],
               base: Mapping[str, Any]) -> list[dict]:
    """One row per collector of ``EvalResult.summary()``'s ``datacollector_<c>_*``
    keys, like ``base`` (the total row) with the method ``"<base method>: datacollector_<c>"``."""
    out = []
    for a in per_agent:
        mine = {k[len(a) + 1:]: v for k, v in summary.items() if k.startswith(a + "_")}
        out.append({**base, **mine, "method": f"{base['method']}: {a}"})
    return out


def run(args: argparse.Namespace) -> int:
    """``uavswarm evaluate CHECKPOINT ...`` (``scenarios.cli``): into ``--out``, by default
    ``evaluate/`` beside the checkpoint."""
    scn = checkpoint_scenario(args.checkpoint, args.scenario, args.overrides, args.preset)
    with hold(args.out or args.checkpoint.parent / "evaluate") as out:
        evaluate_checkpoint(args.checkpoint, scn, out, updates=args.updates, n_tasks=args.tasks,
                            lr=args.lr, episodes=args.episodes, seed=args.seed,
                            task_seed=args.task_seed, eval_episodes=args.eval_episodes,
                            greedy=False if args.sample else None,
                            intruder_checkpoint=args.intruder_policy)
    return 0

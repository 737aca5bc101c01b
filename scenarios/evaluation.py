"""Using a trained checkpoint on a scenario: the Table II protocol, adaptation curves, renders.

A checkpoint remembers the world it was trained in; it is played in the *scenario's* world
(so a policy trained on ``paper`` can be tried on ``dense_traffic``), keeping the checkpoint's
observation options (``knows_center``), and refused with a clear error when its observation
layout does not fit that world.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uavswarm.config import ConfigError, WorldConfig, plain
from uavswarm.tasks import Task, TaskSampler

from .runfolder import check_outputs, replacing, write_text
from .scenario import Scenario


@dataclass
class Loaded:
    """A checkpoint ready to play on a scenario's world.

    ``phi`` is the checkpoint's own policy (a per-agent run's first collector group);
    ``agents`` is ``{collector index: its group's φ}`` for a per-agent run (``--algo agents``)
    with several collector groups, read from the ``agent_<group>.pt`` files beside the
    checkpoint, else ``None``; ``groups`` are those collector groups (``{"name", "algo",
    "role", "indices"}``).  ``play`` is what to adapt and evaluate: ``agents`` or ``phi``."""

    path: Path
    cfg: WorldConfig
    spec: Any
    phi: dict
    meta: dict
    agents: dict | None = None
    groups: tuple = ()

    @property
    def label(self) -> str:
        algo = self.meta.get("algo", "?")
        return f"{algo} @ {self.meta.get('iteration', '?')} it"

    @property
    def play(self) -> Any:
        return self.agents if self.agents is not None else self.phi


def load_for(path: str | Path, scn: Scenario) -> Loaded:
    """Load a checkpoint and the world to play it in (the scenario's, with the checkpoint's
    ``knows_center``)."""
    from agents.checkpoint import load_checkpoint
    from agents.policy import PolicySpec, n_copies, select
    ck = load_checkpoint(path)
    cfg = scn.world.replace(knows_center=ck.cfg.knows_center)
    want = PolicySpec.for_collector(cfg, ck.spec.hidden)
    if ck.spec.layout != want.layout or ck.spec.obs_dim != want.obs_dim \
            or ck.spec.n_actions != want.n_actions:
        raise ConfigError(f"{path} holds a policy for observation layout {ck.spec.layout!r} "
                          f"({ck.spec.obs_dim} inputs, {ck.spec.n_actions} actions); scenario "
                          f"{scn.name!r} gives {want.layout!r} ({want.obs_dim} inputs, "
                          f"{want.n_actions} actions)")
    phi = ck.params if n_copies(ck.params) == 1 else select(ck.params, 0)
    groups = _collector_groups(ck, path, cfg)
    agents = _group_params(path, groups, phi, ck) if len(groups) > 1 else None
    return Loaded(Path(path), cfg, ck.spec, phi, dict(ck.meta or {}), agents, groups)


def _collector_groups(ck: Any, path: str | Path, cfg: WorldConfig) -> tuple[dict, ...]:
    """A per-agent checkpoint's collector groups (``()`` for any other), checked against the
    world it is to be played in: every collector in one group."""
    state = ck.learner_state or {}
    if state.get("algo") == "agents":
        stored = state.get("groups", ())
    else:  # an adapted per-agent file (``adapt_checkpoint``) keeps its groups in the meta
        stored = (ck.meta or {}).get("groups", ())
    groups = tuple(dict(g) for g in stored if g.get("role") == "collector")
    if not groups:
        return ()
    named = sorted(int(i) for g in groups for i in g["indices"])
    if named != list(range(cfg.collectors)):
        raise ConfigError(f"{path} holds per-agent groups for collectors {named}; the "
                          f"scenario's world has {cfg.collectors} collector(s)")
    return groups


def group_file(path: str | Path, group: str) -> Path:
    """The file of collector group ``group`` beside a per-agent checkpoint: ``agent_<group>.pt``
    beside ``checkpoint.pt``, ``<stem>_agent_<group>.pt`` beside any other (``adapted.pt``)."""
    path = Path(path)
    prefix = "" if path.stem == "checkpoint" else f"{path.stem}_"
    return path.with_name(f"{prefix}agent_{group}.pt")


def _group_params(path: str | Path, groups: Sequence[dict], lead: dict, lead_ck: Any
                  ) -> dict[int, dict]:
    """``{collector index: φ}``: the first group's is the checkpoint's own, every other
    group's is its ``group_file`` (its layout checked like the checkpoint's, and its
    iteration: a run killed between the two saves leaves files of two iterations)."""
    from agents.checkpoint import load_checkpoint
    from agents.policy import n_copies, select
    out: dict[int, dict] = {}
    want = (lead_ck.meta or {}).get("iteration")
    for j, g in enumerate(groups):
        if j == 0:
            p = lead
        else:
            f = group_file(path, g["name"])
            ck = load_checkpoint(f, lead_ck.spec.layout)
            got = (ck.meta or {}).get("iteration")
            if got != want:
                raise ConfigError(f"{f} is of iteration {got}, {path} of iteration {want}: "
                                  "resume the run (or adapt again) so that they match")
            p = ck.params if n_copies(ck.params) == 1 else select(ck.params, 0)
        out.update({int(i): p for i in g["indices"]})
    return out


def choose_tasks(scn: Scenario, n: int | None = None, task_seed: int | None = None,
                 task_set: str = "eval", world: WorldConfig | None = None) -> list[Task]:
    """``n`` tasks of a scenario's set, or ``n`` (default 1) tasks drawn from ``task_seed``."""
    if n is not None and n < 1:
        raise ConfigError(f"--tasks must be >= 1, got {n}")
    if task_seed is not None:
        if task_seed < 0:
            raise ConfigError(f"--task-seed must be >= 0, got {task_seed}")
        return TaskSampler(world or scn.world).sample(n or 1, task_seed)
    tasks = scn.task_set(task_set, n if task_set != "figure" else None, world=world)
    return tasks[:n] if n is not None else tasks


# ------------------------------------------------------------------------------ Table II
def plus_minus(value: float, ci: float | None, scale: float = 1.0, digits: int = 2) -> str:
    """``"value ± ci"``, both multiplied by ``scale`` (100 for a percentage) and written with
    ``digits`` decimals; without the ``± ci`` part when the half-width is missing or not finite
    (a mean over one task has none)."""
    text = f"{value * scale:.{digits}f}"
    if ci is None or not math.isfinite(ci):
        return text
    return f"{text} ± {ci * scale:.{digits}f}"


def fmt_row(summary: Mapping[str, float]) -> dict[str, str]:
    """A Table II row's cells: data collected, success (%) and reward, each ``mean ± 95 % CI``
    (the ``*_ci`` keys of ``EvalResult.summary()``)."""
    def pm(key, scale=1.0, digits=2):
        return plus_minus(summary[key], summary.get(key + "_ci"), scale, digits)

    return {"data collected": pm("data_collected"),
            "success (%)": pm("success_rate", 100.0, 1),
            "reward": pm("reward", digits=1)}


def text_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    """A plain fixed-width table (first column left-aligned, the others right-aligned)."""
    cells = [[str(c) for c in columns]] + [[str(r.get(c, "")) for c in columns] for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(columns))]
    lines = []
    for j, row in enumerate(cells):
        lines.append("  ".join(v.ljust(w) if i == 0 else v.rjust(w)
                               for i, (v, w) in enumerate(zip(row, widths))))
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def markdown_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    """A GitHub-flavoured markdown table of ``rows`` (missing cells empty)."""
    out = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    out += ["| " + " | ".join(str(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(out)


def write_json(path: Path, doc: Any) -> Path:
    """``doc`` as indented JSON, NaN and ±inf written as null (``uavswarm.config.plain``),
    replacing ``path`` atomically (``runfolder.replacing``: a killed writer leaves the old
    file or the new one, never a torn one)."""
    write_text(path, json.dumps(plain(doc, json=True), indent=2) + "\n")
    return path


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> Path:
    """``rows`` as CSV with the header ``columns`` (other keys left out), cleaned by
    :func:`_clean` (a NaN is an empty cell); atomically, as :func:`write_json`."""
    with replacing(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, list(columns), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(plain(dict(r), json=True))
    return path


EVALUATE_FILES = ("evaluate.json", "evaluate.csv", "evaluate_tasks.csv")
SPLIT_COLUMNS = ("cause_collision_collector", "cause_collision_intruder")
"""With several collectors: the collisions with another collector and with intruders only."""
ADAPT_FILES = ("adapt_curve.csv", "adapt.json", "adapt.png", "adapted.pt")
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
    task), after checking them (``runfolder.check_outputs``).  ``intruder_checkpoint``: a
    learned intruder policy (``scenarios.study.intruder_policy``) plays every intruder, in
    the adaptation and the measured episodes, instead of the random walk."""
    from agents.adapt import evaluate

    from .study import intruder_policy
    check_outputs(out, EVALUATE_FILES + CALIBRATION_FILES, inputs=[path, intruder_checkpoint])
    ld = load_for(path, scn)
    intruders = intruder_policy(intruder_checkpoint, ld.cfg) if intruder_checkpoint else None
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
                   intruders=intruders, collision_mask=collision_mask(scn, ld.play),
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


CALIBRATION_FILES = ("calibration.json", "reliability.png")


def head_calibration_files(scn: Scenario, ld: Loaded, res: Any, tasks: Sequence[Task],
                           settings: Mapping[str, Any], out: Path, log=print) -> dict:
    """The collision head's calibration after the protocol's adaptation, for a checkpoint
    with a head (``agents.calibration``): ``eval_episodes`` *sampled* episodes per task of
    the adapted
    policy (as in adaptation and training: a greedy policy's taken actions are not the ones
    the head learned from), from a third stream of the seed, the taken actions' predictions
    against what ended the episode (the scenario's ``collision_label``); writes
    ``calibration.json`` and ``reliability.png`` and returns the summary."""
    from agents.calibration import head_calibration
    from agents.rollout import rollout

    from . import plots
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


def collision_mask(scn: Scenario, play: Any) -> float | None:
    """``[eval] collision_mask`` for a policy that has a collision head (``c1`` in its
    parameters, or in every group's), else ``None`` (a policy without a head plays
    unmasked)."""
    groups = [play] if "w1" in play else list(play.values())
    has_head = all("c1" in p for p in groups)
    return scn.eval.collision_mask if scn.eval.collision_mask and has_head else None


def agent_rows(summary: Mapping[str, Any], per_agent: Mapping[str, Any],
               base: Mapping[str, Any]) -> list[dict]:
    """One row per collector of ``EvalResult.summary()``'s ``collector_<c>_*`` keys, like
    ``base`` (the total row) with the method ``"<base method>: collector_<c>"``."""
    out = []
    for a in per_agent:
        mine = {k[len(a) + 1:]: v for k, v in summary.items() if k.startswith(a + "_")}
        out.append({**base, **mine, "method": f"{base['method']}: {a}"})
    return out


# ------------------------------------------------------------------------------ adapt
def adapt_checkpoint(path: str | Path, scn: Scenario, out: Path, *, updates: int | None,
                     n_tasks: int | None, lr: float | None, episodes: int | None,
                     seed: int | None, task_seed: int | None = None, log=print) -> dict:
    """Adapt a checkpoint's φ to tasks and report the reward per update (Figs. 3(a)/4(a));
    the default tasks are Task I and Task II.  Writes ``adapt_curve.csv``, ``adapt.json``,
    ``adapt.png`` and ``adapted.pt`` (one adapted copy per task), after checking them
    (``runfolder.check_outputs``: ``adapted.pt`` may not be the checkpoint adapted)."""
    from agents.adapt import adapt, ci95
    from agents.checkpoint import save_checkpoint

    from . import plots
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


# ------------------------------------------------------------------------------ render
def adapted_files(ld: Loaded, params: Any) -> dict[str, dict]:
    """Where ``adapt_checkpoint`` saves the adapted parameters: ``adapted.pt`` (the
    checkpoint's own policy, or a per-agent run's first collector group), and
    ``adapted_agent_<group>.pt`` for every other collector group."""
    if ld.agents is None:
        return {"adapted.pt": params}
    return {("adapted.pt" if j == 0 else group_file("adapted.pt", g["name"]).name):
            params[int(g["indices"][0])] for j, g in enumerate(ld.groups)}


def render_checkpoint(path: str | Path, scn: Scenario, out: Path, *, task_seed: int | None,
                      task: str, updates: int, lr: float | None, episodes: int | None,
                      seed: int | None, gif: bool, greedy: bool = True, log=print) -> Path:
    """One episode of a checkpoint on a task (after ``updates`` adaptation updates), as a PNG
    (the last frame, the whole trajectory) or an animated GIF (``uavswarm.render`` frames)."""
    from agents.adapt import adapt, protocol_streams
    from agents.rollout import Trajectories, rollout
    from uavswarm.render import Renderer

    from . import plots
    check_outputs(out, ())
    ld = load_for(path, scn)
    ev = scn.eval
    seed = ev.seed if seed is None else seed
    if task_seed is not None:
        the_task = choose_tasks(scn, 1, task_seed, world=ld.cfg)[0]
        name = f"task-seed{task_seed}"
    else:
        figs = choose_tasks(scn, task_set="figure", world=ld.cfg)
        if task not in ("I", "II"):
            raise ConfigError(f"--task must be I or II, got {task!r}")
        the_task, name = figs[0 if task == "I" else 1], f"task{task}"
    phi = ld.play
    if updates:
        phi = adapt(ld.cfg, [the_task], phi, updates=updates,
                    episodes=ev.episodes if episodes is None else episodes,
                    lr=ev.lr if lr is None else lr, seed=seed, loss_cfg=scn.loss_config(),
                    final_rollout=False).params
    rec = Trajectories(snapshot_rows=[0])
    # after adaptation, the measurement's stream (as Figs. 3-4): not adaptation episode 0 again
    shown = protocol_streams(seed)[1] if updates else seed
    played = rollout(ld.cfg, [the_task], phi, 1, shown, greedy=greedy, recorder=rec)
    snaps = rec.snapshots[0]
    traj = rec.positions[0, 0, :, :ld.cfg.collectors]
    out.mkdir(parents=True, exist_ok=True)
    stem = f"render_{name}" + (f"_adapt{updates}" if updates else "")
    renderer = Renderer()
    try:
        if gif:
            frames = [renderer.draw(ld.cfg, the_task, s, traj[:i + 1])
                      for i, s in enumerate(snaps)]
            target = plots.save_gif(frames, out / f"{stem}.gif")
        else:
            frame = renderer.draw(ld.cfg, the_task, snaps[-1], traj[:len(snaps)])
            from PIL import Image
            target = out / f"{stem}.png"
            Image.fromarray(frame).save(target)
    finally:
        renderer.close()
    from uavswarm.core import CAUSES
    cause = CAUSES[int(played.cause[0, 0])]
    log(f"{ld.label} on {name} ({the_task.n_gns} GNs)"
        + (f" after {updates} updates" if updates else "")
        + f": {cause}, data {played.data_collected[0, 0]:.2f}, reward "
        f"{played.episode_return[0, 0]:.1f}, {int(played.length[0, 0])} slots")
    log(f"wrote {target}")
    return target

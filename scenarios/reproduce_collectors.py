"""``uavswarm reproduce`` for a world with several collectors (``two_collectors``,
``four_collectors``, or any scenario with ``[world] collectors`` > 1).

Six ways for the collectors to learn, each trained into ``DIR/<key>/`` (resumed when its
checkpoint is there), then compared on the same ``n_eval`` unseen tasks with the Table II
protocol applied to every collector (adapt ``[eval] updates`` updates from the initialisation,
each collector from its own rows only, then ``eval_episodes`` measured episodes, the same
episodes for every method: ``agents.adapt.evaluate`` pairs them):

- ``agents``: independent per-agent FOMAML, each collector its own φ (``--algo agents`` with
  the scenario's ``[agents]`` table, or ``datacollectors = "fomaml"`` when it has none);
- ``fomaml``: parameter-shared FOMAML, one φ played by every collector;
- ``joint``: joint learning, one φ played by every collector;
- ``single``: one collector (the same scenario with ``collectors = 1``, FOMAML) flying the
  same tasks alone;
- ``mappo`` / ``ippo``: TorchRL's multi-agent PPO with a centralised / a local critic
  (``agents.learners.ppo``), one φ played by every collector, trained on the same task set for
  as many row-slots of the world as per-agent FOMAML played (its ``env_steps``, rounded up to
  whole PPO iterations), the established MARL baseline.

The per-agent, MAPPO and IPPO policies are also measured without adaptation (their φ itself,
greedy: the "no update" rows), the others adapted only.

Per method the report gives the team's data (the sum over collectors of each collector's data,
per task), the data of each collector, the success rate over collector-episodes, the team's
reward (sum over collectors) and how the episodes ended, the collisions with another collector
apart from those with intruders only (``Core.collided_with_collector``); a row per collector
with its own 95 % intervals; and ``fig_trajectories.png``: every method's collectors on Task II
after adaptation.  Written: ``report.md``, ``table.csv`` (a team row and a row per collector
for every method), ``report.json``.
"""

from __future__ import annotations

import datetime
import shlex
import time
from pathlib import Path

import numpy as np

from agents.adapt import adapt, ci95, evaluate, protocol_streams
from agents.checkpoint import load_checkpoint
from agents.rollout import Trajectories, rollout
from uavswarm.core import CAUSES

from . import plots
from .checkpoints import load_for
from .report import markdown_table, plus_minus, write_csv, write_json
from .runfolder import ensure_folder, write_text
from .scenario import Scenario, dump_toml
from .train import CHECKPOINT, check_learner_settings, train

METHODS = {"agents": "per-agent FOMAML (each collector its own φ)",
           "fomaml": "shared FOMAML (one φ for all)",
           "joint": "joint learning (one φ for all)",
           "single": "one collector (FOMAML), alone",
           "mappo": "MAPPO (TorchRL, one φ for all)",
           "ippo": "IPPO (TorchRL, one φ for all)"}
"""The compared methods: run folder (and key) → label."""
NO_UPDATE = ("agents", "mappo", "ippo")
"""The methods also measured without adaptation (label + ``NO_UPDATE_SUFFIX``)."""
NO_UPDATE_SUFFIX = ", no update"
METHOD_KEYS = {**{label: key for key, label in METHODS.items()},
               **{METHODS[key] + NO_UPDATE_SUFFIX: f"{key} (no update)" for key in NO_UPDATE}}
"""Every row label of the table → its method key (``agents``, ``agents (no update)``, ...)."""
TABLE_COLUMNS = ("method", "agent", "data_collected", "data_collected_ci", "success_rate",
                 "success_rate_ci", "reward", "reward_ci", "episodes", "cause_goal",
                 "cause_collision_collector", "cause_collision_intruder", "cause_lost",
                 "cause_deadline")
ENDINGS = ("goal", "collision_collector", "collision_intruder", "lost", "deadline")


def variants(scn: Scenario) -> dict[str, tuple[Scenario, str]]:
    """``{key: (scenario, algo)}`` of every method of ``METHODS``."""
    per_agent = scn if scn.agents else scn.replace(agents={"datacollectors": "fomaml"})
    alone = {k: v for k, v in scn.train.items() if k != "train_team_reward"}  # no team alone
    single = scn.replace(world=scn.world.replace(collectors=1), agents={}, train=alone)
    return {"agents": (per_agent, "agents"), "fomaml": (scn, "fomaml"),
            "joint": (scn, "joint"), "single": (single, "fomaml"), "mappo": (scn, "mappo"),
            "ippo": (scn, "ippo")}


def matched_iterations(scn: Scenario, agents_checkpoint: Path) -> int:
    """The PPO iterations (``[train] ppo_envs × ppo_steps`` row-slots each) that play at least
    as many row-slots as the per-agent run of ``agents_checkpoint`` did (its ``env_steps``)."""
    state = load_checkpoint(agents_checkpoint).learner_state or {}
    tc = scn.train_config("mappo")
    per = tc.ppo_envs * tc.ppo_steps
    return max(1, -(-int(state.get("env_steps", 0)) // per))


def collector_rows(res) -> dict[str, dict[str, np.ndarray]]:
    """``{agent: per-task metrics}`` of an ``EvalResult``: every collector's own, with the
    collision split (one collector: all its collisions were with intruders)."""
    if res.per_agent:
        return dict(res.per_agent)
    rows = dict(res.per_task)
    rows.setdefault("cause_collision_collector", np.zeros_like(rows["cause_collision"]))
    rows.setdefault("cause_collision_intruder", rows["cause_collision"])
    return {"datacollector_0": rows}


def summarise(label: str, res, episodes: int) -> list[dict]:
    """The method's table rows: the team (data and reward summed over collectors per task,
    success over collector-episodes), then each collector; means and 95 % CIs over tasks."""
    per = collector_rows(res)
    team = {"data_collected": sum(r["data_collected"] for r in per.values()),
            "reward": sum(r["reward"] for r in per.values()),
            "success_rate": res.per_task["success_rate"]}
    team.update({f"cause_{c}": sum(r[f"cause_{c}"] for r in per.values()) for c in ENDINGS})
    out = []
    for agent, rows in {"team": team, **per}.items():
        row = {"method": label, "agent": agent, "episodes": episodes * (len(per) if agent ==
                                                                         "team" else 1)}
        for m in ("data_collected", "success_rate", "reward"):
            row[m], row[m + "_ci"] = float(np.mean(rows[m])), ci95(rows[m])
        row.update({f"cause_{c}": int(np.sum(rows[f"cause_{c}"])) for c in ENDINGS})
        out.append(row)
    return out


def reproduce_collectors(scn: Scenario, out: Path, *, seed: int | None = None,
                         progress: bool = True, argv: list[str] | None = None,
                         log=print, threads=None) -> dict:
    """Train, compare and report the ``METHODS`` on ``scn`` into ``out`` (module docstring)."""
    t_all = time.perf_counter()
    methods = variants(scn)
    for s, algo in methods.values():  # every method's learner, before anything is trained
        check_learner_settings(s, algo)
    ensure_folder(out)
    timings: dict[str, float] = {}
    loaded = {}
    for key, (s, algo) in methods.items():
        d = out / key
        t0 = time.perf_counter()
        budget = matched_iterations(s, out / "agents" / CHECKPOINT) if key in (
            "mappo", "ippo") else None
        res = train(s, algo, d, iterations=budget, seed=seed,
                    resume=(d / CHECKPOINT).is_file(), progress=progress, log=log,
                    threads=threads)
        timings[f"train {key}"] = time.perf_counter() - t0
        log(f"{key}: {res.iterations} iterations, {res.seconds:.1f} s of training in all")
        loaded[key] = load_for(d / CHECKPOINT, s)
    ev, loss_cfg = scn.eval, scn.loss_config()
    tasks = scn.task_set("eval")
    t0 = time.perf_counter()
    table = []
    for key, ld in loaded.items():
        for updates in (ev.updates, 0) if key in NO_UPDATE and ev.updates else (ev.updates,):
            res = evaluate(ld.cfg, tasks, ld.play, updates=updates, episodes=ev.episodes,
                           lr=ev.lr, eval_episodes=ev.eval_episodes, seed=ev.seed,
                           greedy=ev.greedy, loss_cfg=loss_cfg)
            label = METHODS[key] + ("" if updates else NO_UPDATE_SUFFIX)
            rows = summarise(label, res, ev.eval_episodes * len(tasks))
            table += rows
            log(f"{label}: team data {rows[0]['data_collected']:.2f}, success "
                f"{100 * rows[0]['success_rate']:.1f} %, collisions with collectors "
                f"{rows[0]['cause_collision_collector']}, with intruders "
                f"{rows[0]['cause_collision_intruder']}")
    timings["evaluation"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    task = scn.task_set("figure")[1]
    captions = trajectory_figure(scn, loaded, task, out / "fig_trajectories.png")
    timings["figure"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all
    write_csv(out / "table.csv", table, TABLE_COLUMNS)
    write_json(out / "timings.json", {"timings": timings})
    doc = {"scenario": scn.name, "preset": scn.preset, "table": table,
           "figure": {"task": task.to_dict(), "after": captions}}
    write_json(out / "report.json", doc)
    write_text(out / "report.md", report_markdown(scn, table, captions, timings, argv,
                                                   len(tasks)))
    log(f"wall time {timings['total']:.1f} s; wrote {out / 'report.md'}, {out / 'table.csv'}, "
        "fig_trajectories.png")
    return doc


def trajectory_figure(scn: Scenario, loaded: dict, task, path: Path) -> dict[str, str]:
    """Every method adapted to ``task`` (``[eval]`` updates), then one greedy episode: the
    reward during adaptation and each method's collectors (one colour each) in one figure.
    Returns each method's caption (every collector's ending and data)."""
    ev = scn.eval
    curves, trajs, captions = {}, {}, {}
    for key, ld in loaded.items():
        res = adapt(ld.cfg, [task], ld.play, updates=ev.updates, episodes=ev.episodes,
                    lr=ev.lr, seed=ev.seed, loss_cfg=scn.loss_config())
        rec = Trajectories()
        p = rollout(ld.cfg, [task], res.params, 1, protocol_streams(ev.seed)[1], greedy=True,
                    recorder=rec)  # the measurement's stream, as evaluate's
        captions[key] = "; ".join(f"{CAUSES[int(p.cause[0, c])]} {p.data_collected[0, c]:.2f}"
                                  for c in range(ld.cfg.collectors))
        curves[METHODS[key]] = res.curve[:, 0]
        pos, pres = rec.positions[0, 0], rec.present[0, 0]
        if ld.cfg.collectors < scn.world.collectors:  # the single collector: pad the others
            pos, pres = _pad_collectors(pos, pres, ld.cfg.collectors, scn.world.collectors)
        causes = [CAUSES[int(p.cause[0, c])] for c in range(ld.cfg.collectors)]
        trajs[METHODS[key]] = (pos, pres, captions[key], causes)
    plots.adaptation_figure(
        scn.world, task, curves, trajs, path, collector_colors=plots.AGENT_COLORS,
        title=f"{scn.name}: Task II ({task.n_gns} GNs around ({task.cluster_center[0]:.0f}, "
              f"{task.cluster_center[1]:.0f}) m) after {ev.updates} adaptation updates; "
              "each collector one colour, intruders red")
    return captions


def _pad_collectors(pos: np.ndarray, pres: np.ndarray, have: int, want: int):
    """Positions ``[T+1, U, 2]`` of a world with ``have`` collectors laid out for ``want``
    (the missing collectors absent), so that one figure draws both worlds alike."""
    T1 = pos.shape[0]
    pad = want - have
    pos = np.concatenate([pos[:, :have], np.zeros((T1, pad, 2)), pos[:, have:]], 1)
    pres = np.concatenate([pres[:, :have], np.zeros((T1, pad), bool), pres[:, have:]], 1)
    return pos, pres


def report_markdown(scn: Scenario, table: list[dict], captions: dict, timings: dict,
                    argv: list[str] | None, n_tasks: int) -> str:
    ev, C = scn.eval, scn.world.collectors
    now = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    cmd = "uavswarm " + " ".join(shlex.quote(a) for a in argv) if argv else "(library call)"
    lines = [f"# {C} collectors on scenario `{scn.name}`", "", scn.description, "",
             f"- command: `{cmd}`", f"- preset: `{scn.preset or 'none (the scenario sizes)'}`",
             f"- date: {now}",
             f"- wall time: **{timings['total']:.1f} s** ({timings['total'] / 60:.1f} min)", "",
             "## Team and collectors", "",
             f"{n_tasks} unseen tasks; per task and per collector: adapt {ev.updates} updates × "
             f"{ev.episodes} episodes (lr {ev.lr:g}) from the initialisation, each collector "
             f"from its own rows only, then {ev.eval_episodes} "
             f"{'greedy' if ev.greedy else 'sampled'} episodes, the same for every method; "
             "mean ± 95 % CI over tasks (Student's t). *team*: data and reward summed over the "
             "collectors, success over collector-episodes; endings are counts of "
             "collector-episodes (a collision with another collector among the partners "
             "counts under *with collectors*).", ""]
    md = [{"method": r["method"], "agent": r["agent"],
           "data": plus_minus(r["data_collected"], r["data_collected_ci"]),
           "success (%)": plus_minus(r["success_rate"], r["success_rate_ci"], 100, 1),
           "reward": plus_minus(r["reward"], r["reward_ci"], digits=1),
           **{e.replace("cause_", "").replace("collision_", "hit "): r[e]
              for e in TABLE_COLUMNS[9:]}} for r in table]
    lines += [markdown_table(md, list(md[0])), ""]
    lines += ["## Trajectories after adaptation", "",
              "Task II: the reward during adaptation and one greedy episode per method "
              "(collector 0 blue, 1 orange, 2 green, 3 purple; intruders red):", "",
              "![trajectories](fig_trajectories.png)", ""]
    lines += [f"- {METHODS[k]}: {v}" for k, v in captions.items()]
    lines += ["", "## Time", "",
              markdown_table([{"phase": k, "seconds": f"{v:.1f}"} for k, v in timings.items()],
                             ["phase", "seconds"]), "",
              "## Settings", "", "```toml", dump_toml(scn.to_dict()).rstrip(), "```", ""]
    return "\n".join(lines)

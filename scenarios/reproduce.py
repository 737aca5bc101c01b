"""``uavswarm reproduce``: every method of the paper trained and compared on one scenario.

1. Training, each into ``DIR/<algo>/`` (resumed when a checkpoint is already there, so an
   interrupted reproduce continues): meta-DRL (``fomaml``), joint learning (``joint``), joint
   learning that knows the cluster centre (``joint-center``) and vanilla DRL on Task I.
2. Fig. 2 (``fig2_validation.png``): validation reward against iterations — meta-DRL after
   ``validation_updates`` adaptation updates; joint learning and joint-center played directly
   (no update), as the paper plots them; joint learning adapted as a dashed extra.
3. Figs. 3–4 (``fig3_task1.png``, ``fig4_task2.png``): in Task I and Task II, the mean episode
   reward during the ``[eval] updates`` adaptation updates of meta-DRL (lr α), joint learning
   (lr 0 and lr α) and vanilla DRL (lr α), and each one's greedy trajectory after adaptation.
4. Table II (``table2.csv``, ``report.json``, ``report.md``) on the ``n_eval`` unseen tasks,
   beside the paper's numbers, plus the row the paper lacks: a randomly initialised policy
   adapted with the same updates ("from scratch"); the command ends with the table read in one
   sentence (:func:`reading`), which ``report.md`` repeats under the table.

The clock readings (seconds per phase) go to ``timings.json``, and ``report.md`` shows them
with the date: every other file the command writes is the same bytes in identical runs.

With several collectors (``[world] collectors`` > 1: ``two_collectors``, ``four_collectors``)
``reproduce`` writes the comparison of ``scenarios.reproduce_collectors`` instead; with ``[agents]
opponents`` (``pursuing_intruders_meta``) the meta-learning intruders' study table of
``scenarios.reproduce_intruder_meta``, and with an ``[adversary]`` table (``pursuing_adversary``)
the adversarial intruders' of ``scenarios.reproduce_adversary``.

Decision (docs/model.md §5): every Table II row without "no update" adapts with the Table II
protocol, vanilla DRL included (the paper does not say; its Figs. 3–4 adapt it too).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

from agents.adapt import adapt, ci95, evaluate, protocol_streams
from agents.config import requested_threads
from agents.policy import PolicySpec, init_params
from agents.rollout import Trajectories, rollout
from uavswarm.core import CAUSES
from uavswarm.tasks import Task

from . import plots
from .checkpoints import collision_mask, load_for
from .report import fmt_row, markdown_table, text_table, write_csv, write_json
from .reproduce_adversary import reproduce_adversary
from .reproduce_collectors import reproduce_collectors
from .reproduce_intruder_meta import reproduce_intruder_meta
from .runfolder import ensure_folder, hold, write_text
from .scenario import Scenario, dump_toml, load_scenario
from .train import CHECKPOINT, read_metrics, train

METHODS = ("fomaml", "joint", "joint-center", "vanilla")
PAPER_TABLE2 = {
    "meta-DRL": (2.14, 0.8360, 173.36),
    "joint (no update)": (1.11, 0.9657, 93.42),
    "joint (adapt)": (1.81, 0.8013, 139.50),
    "joint knows centre (no update)": (2.13, 0.8955, 178.69),
    "vanilla": (0.78, 0.1875, -0.54),
}
"""Table II of the paper: data collected, success rate (fraction), reward."""
TABLE2_COLUMNS = ("method", "data_collected", "success_rate", "reward")


def machine_info() -> dict[str, str]:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            names = [line.split(":", 1)[1].strip() for line in fh if
                     line.startswith("model name")]
        if names:
            cpu = names[0]
    except OSError:
        pass
    try:
        avail = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        avail = os.cpu_count()
    return {"platform": platform.platform(), "cpu": cpu,
            "cores": f"{avail} usable of {os.cpu_count()}",
            "torch threads": str(torch.get_num_threads()), "python": sys.version.split()[0],
            "numpy": np.__version__, "torch": torch.__version__}


def reproduce(scn: Scenario, out: Path, *, seed: int | None = None, progress: bool = True,
              argv: list[str] | None = None, log=print, threads=None) -> dict:
    """The paper's §V on ``scn`` (module docstring); with several collectors the comparison of
    ``scenarios.reproduce_collectors`` (per-agent, shared and joint learning against one
    collector); with ``[agents] opponents`` the meta-learning intruders of
    ``scenarios.reproduce_intruder_meta``, and with an ``[adversary]`` table too the
    adversarial intruders of ``scenarios.reproduce_adversary``.  ``threads``: the torch thread
    count asked for, given to every training (``scenarios.train.train``: a resumed one
    continues on its checkpoint's count)."""
    if scn.adversary:  # adversarial intruders against a pool of collectors
        return reproduce_adversary(scn, out, seed=seed, progress=progress, argv=argv, log=log)
    if scn.agents.get("opponents"):  # intruders meta-learning against collector policies
        return reproduce_intruder_meta(scn, out, seed=seed, progress=progress, argv=argv,
                                       log=log)
    if scn.world.collectors > 1:
        return reproduce_collectors(scn, out, seed=seed, progress=progress, argv=argv, log=log,
                                    threads=threads)
    t_all = time.perf_counter()
    ensure_folder(out)
    timings: dict[str, float] = {}
    # 1. training -----------------------------------------------------------------------
    for algo in METHODS:
        d = out / algo
        resume = (d / CHECKPOINT).is_file()
        t0 = time.perf_counter()
        res = train(scn, algo, d, seed=seed, resume=resume, progress=progress, log=log,
                    threads=threads)
        timings[f"train {algo}"] = time.perf_counter() - t0
        log(f"{algo}: {res.iterations} iterations, {res.seconds:.1f} s of training in all")
    ck = {algo: load_for(out / algo / CHECKPOINT, scn) for algo in METHODS}
    sets = scn.task_sets()
    ev = scn.eval
    tc_seed = scn.train_config("fomaml", seed=seed).seed
    loss_cfg = scn.loss_config()
    # 2. Fig. 2 ---------------------------------------------------------------------------
    t0 = time.perf_counter()
    up = scn.run.validation_updates

    def series(algo: str, key: str):
        rows = [r for r in read_metrics(out / algo / "metrics.jsonl") if key in r]
        return [r["iteration"] for r in rows], [r[key] for r in rows]

    fig2 = {f"meta-DRL (adapted, {up} updates)": series("fomaml", "val_reward"),
            "joint (no update)": series("joint", "val_reward_no_update"),
            "joint-center (no update)": series("joint-center", "val_reward_no_update"),
            f"joint (adapted, {up} updates)": series("joint", "val_reward")}
    plots.validation_figure(
        fig2, out / "fig2_validation.png",
        title=f"Fig. 2: validation on {scn.tasks.n_validation} unseen tasks ({scn.name})")
    # 3. Figs. 3-4 ------------------------------------------------------------------------
    lr = ev.lr
    fig_methods = [(f"meta-DRL (lr {lr:g})", "fomaml", lr), ("joint (lr 0)", "joint", 0.0),
                   (f"joint (lr {lr:g})", "joint", lr), (f"vanilla (lr {lr:g})", "vanilla", lr)]
    figs_doc = {}
    for i, (task, fname) in enumerate(zip(sets["figure"], ("fig3_task1.png",
                                                            "fig4_task2.png"))):
        name = ("Task I", "Task II")[i]
        curves, trajs, doc = {}, {}, {}
        for label, algo, m_lr in fig_methods:
            c = ck[algo]
            res = adapt(c.cfg, [task], c.phi, updates=ev.updates, episodes=ev.episodes,
                        lr=m_lr, seed=ev.seed, loss_cfg=loss_cfg)
            curves[label] = res.curve[:, 0]
            rec = Trajectories()
            p = rollout(c.cfg, [task], res.params, 1, protocol_streams(ev.seed)[1], greedy=True,
                        recorder=rec)  # not an adaptation episode's intruders again
            cause = CAUSES[int(p.cause[0, 0])]
            caption = (f"{cause}, data {p.data_collected[0, 0]:.2f}, "
                       f"reward {p.episode_return[0, 0]:.0f}")
            trajs[label] = (rec.positions[0, 0], rec.present[0, 0], caption, [cause])
            doc[label] = {"curve": res.curve[:, 0].tolist(), "after": caption}
        plots.adaptation_figure(
            ck["fomaml"].cfg, task, curves, trajs, out / fname,
            title=f"Fig. {3 + i}: {name} ({task.n_gns} GNs around "
                  f"({task.cluster_center[0]:.0f}, {task.cluster_center[1]:.0f}) m)")
        figs_doc[name] = {"task": task.to_dict(), "methods": doc}
    timings["figures 2-4"] = time.perf_counter() - t0
    # 4. Table II -------------------------------------------------------------------------
    t0 = time.perf_counter()
    tasks: list[Task] = sets["eval"]
    scratch_spec = PolicySpec.for_collector(scn.world, ck["fomaml"].spec.hidden)
    scratch = init_params(scratch_spec, 1, seed=tc_seed + 1)
    U = ev.updates
    rows_spec = [
        ("meta-DRL", f"meta-DRL (adapt, lr {lr:g})", ck["fomaml"].cfg, ck["fomaml"].phi, U),
        ("joint (no update)", "joint learning (no update)", ck["joint"].cfg, ck["joint"].phi,
         0),
        ("joint (adapt)", f"joint learning (adapt, lr {lr:g})", ck["joint"].cfg,
         ck["joint"].phi, U),
        ("joint knows centre (no update)", "joint learning knows cluster centre (no update)",
         ck["joint-center"].cfg, ck["joint-center"].phi, 0),
        ("vanilla", f"vanilla DRL (adapt, lr {lr:g})", ck["vanilla"].cfg, ck["vanilla"].phi, U),
        ("scratch", f"from scratch (random init, adapt, lr {lr:g})", scn.world, scratch, U),
    ]
    table = []
    for key, label, cfg, phi, updates in rows_spec:
        r = evaluate(cfg, tasks, phi, updates=updates, episodes=ev.episodes, lr=lr,
                     eval_episodes=ev.eval_episodes, seed=ev.seed, greedy=ev.greedy,
                     loss_cfg=loss_cfg, collision_mask=collision_mask(scn, phi),
                     adapt_intruder_paths=scn.adapt_paths())
        s = r.summary()
        per_task = {m: r.per_task[m].tolist() for m in ("data_collected", "success_rate",
                                                        "reward")}
        table.append({"key": key, "method": label, **s, "updates": updates,
                      "per_task": per_task})
        log(f"Table II: {label}: reward {s['reward']:.1f}, success "
            f"{100 * s['success_rate']:.1f} %, data {s['data_collected']:.2f}")
    timings["table II"] = time.perf_counter() - t0
    write_csv(out / "table2.csv", table, TABLE2_COLUMNS)
    wall = time.perf_counter() - t_all
    timings["total"] = wall
    info = machine_info()
    write_json(out / "timings.json", {"wall_seconds": wall, "timings": timings})
    doc = {"scenario": scn.name, "preset": scn.preset, "machine": info,
           "table2": [{**r, "paper": dict(zip(TABLE2_COLUMNS[1:], PAPER_TABLE2[r["key"]]))
                       if r["key"] in PAPER_TABLE2 else None} for r in table],
           "figures": figs_doc, "fig2": {k: {"iterations": v[0], "reward": v[1]}
                                         for k, v in fig2.items()}}
    write_json(out / "report.json", doc)
    write_text(out / "report.md", report_markdown(scn, table, fig2, timings, info, argv,
                                                   len(tasks)))
    log("")
    log(text_table([{"method": r["method"], **fmt_row(r)} for r in table],
                   ["method", "data collected", "success (%)", "reward"]))
    log(f"\nwall time {wall:.1f} s; wrote {out / 'report.md'}, {out / 'table2.csv'}, "
        f"fig2_validation.png, fig3_task1.png, fig4_task2.png")
    log(reading(table))
    return doc


READING_NAMES = {"meta-DRL": "meta-DRL", "joint (no update)": "joint learning",
                 "joint (adapt)": "joint learning",
                 "joint knows centre (no update)": "joint learning knowing the centre",
                 "vanilla": "vanilla DRL", "scratch": "from scratch"}
"""The words :func:`reading` names each Table II row by (its ``key``); a row of another key is
named by its ``method``."""


def reading(table: list[dict]) -> str:
    """Table II in one sentence, computed from ``table`` alone (its rows' ``key``,
    ``data_collected``, ``success_rate`` and, when present, ``updates``): every row's data
    collected per episode and success rate (in %, as the tables write it), in the table's
    order, then which method collects the most.  A row is "adapted" when it adapts
    (``updates`` > 0, else a key without "no update"), "without update" otherwise; a method
    named twice in a row is named once.  When every trained row (all but "from scratch")
    has the same numbers, the sentence says so instead: the methods fly one policy."""
    if not table:
        return "Table II: no rows"
    parts, last = [], None
    for r in table:
        name, mode = _named(r)
        who = mode if name == last else f"{name} {mode}".rstrip()
        parts.append(f"{who} {r['data_collected']:.2f} ({100 * r['success_rate']:.1f} %)")
        last = name
    text = "Table II (data collected per episode, success): " + ", ".join(parts)
    trained = [r for r in table if r["key"] != "scratch"]
    same = {(r["data_collected"], r["success_rate"], r.get("reward")) for r in trained}
    if len(trained) > 1 and len(same) == 1:
        return f"{text}; all {len(trained)} trained rows are identical: the methods fly one policy"
    best = max(r["data_collected"] for r in table)
    top = [r for r in table if r["data_collected"] == best]
    names = [" ".join(_named(r)).rstrip() for r in top]
    names = " and ".join([", ".join(names[:-1]), names[-1]] if len(names) > 1 else names)
    text += f"; {names} collect{'s' if len(top) == 1 else ''} the most"
    meta = next((r for r in table if r["key"] == "meta-DRL"), None)
    if meta is not None and meta not in top:
        text += f", meta-DRL {best - meta['data_collected']:.2f} less"
    return text


def _named(r: dict) -> tuple[str, str]:
    """A Table II row's method and mode in :func:`reading`: "adapted" when the row adapts
    (``updates`` > 0; without that key, a key without "no update"), "without update" when it
    does not, nothing for "from scratch"."""
    name = READING_NAMES.get(r["key"], r.get("method", r["key"]))
    updates = r.get("updates")
    adapted = updates > 0 if updates is not None else "no update" not in r["key"]
    return name, "" if r["key"] == "scratch" else "adapted" if adapted else "without update"


def claims(table: list[dict]) -> list[tuple[str, str, str]]:
    """The paper's Table II statements, checked on our numbers: ``(claim, mark, detail)``.

    When both rows hold their per-task values (``row["per_task"][metric]``, the same tasks and
    measured episodes: ``agents.adapt.evaluate`` pairs them), the test is on the per-task
    differences: the mark is ``✓`` when the mean difference exceeds the 95 % half-width of
    its Student-t interval, ``✗`` when the opposite holds by that much, ``≈`` otherwise.
    Without per-task values it falls back to the unpaired test: the difference of the means
    against the combined half-widths ``√(ci_a² + ci_b²)``."""
    by = {r["key"]: r for r in table}
    out = []

    def check(text, a, b, key, scale=1.0, unit="", digits=1):
        va, vb = by[a][key], by[b][key]
        pa, pb = (by[x].get("per_task", {}).get(key) for x in (a, b))
        if pa is not None and pb is not None and len(pa) == len(pb) and len(pa) > 1:
            diff = np.asarray(pa, float) - np.asarray(pb, float)
            centre, margin, how = float(diff.mean()), ci95(diff), "paired"
        else:
            centre = va - vb
            margin = float(np.hypot(by[a].get(key + "_ci", 0.0) or 0.0,
                                    by[b].get(key + "_ci", 0.0) or 0.0))
            how = "unpaired"
        mark = "✓" if centre > margin else "✗" if -centre > margin else "≈"
        out.append((text, mark, f"{va * scale:.{digits}f}{unit} vs {vb * scale:.{digits}f}{unit}"
                                f", difference {centre * scale:+.{digits}f} ± "
                                f"{margin * scale:.{digits}f}{unit} {how}"))

    m, jn, ja, jc, v = ("meta-DRL", "joint (no update)", "joint (adapt)",
                        "joint knows centre (no update)", "vanilla")
    check("meta-DRL earns more reward than joint learning without update", m, jn, "reward")
    check("meta-DRL collects more data than joint learning without update", m, jn,
          "data_collected", digits=2)
    check("meta-DRL collects more data than the adapted joint model", m, ja, "data_collected",
          digits=2)
    check("joint learning without update succeeds more often than meta-DRL", jn, m,
          "success_rate", 100, " %")
    check("adapting the joint model beats using it directly", ja, jn, "reward")
    check("meta-DRL beats the adapted joint model", m, ja, "reward")
    ratio = by[jc]["reward"] / by[m]["reward"] if by[m]["reward"] else float("nan")
    close = bool(np.isfinite(ratio) and abs(ratio - 1) <= 0.2)
    out.append(("joint learning that knows the centre comes close to meta-DRL (within 20 %)",
                "✓" if close else "✗", f"{by[jc]['reward']:.1f} vs {by[m]['reward']:.1f}"))
    for k in (m, jn, ja, jc):
        check(f"vanilla DRL is worse than {k}", k, v, "reward")
    if "scratch" in by:
        check("(ours) meta-DRL's initialisation beats adapting from scratch", m, "scratch",
              "reward")
    return out


def report_markdown(scn: Scenario, table: list[dict], fig2: dict, timings: dict,
                    info: dict, argv: list[str] | None, n_tasks: int) -> str:
    ev, run = scn.eval, scn.run
    now = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    cmd = "uavswarm " + " ".join(shlex.quote(a) for a in argv) if argv else "(library call)"
    lines = [f"# Reproduction of the paper's §V on scenario `{scn.name}`", "",
             f"{scn.description}", "",
             f"- command: `{cmd}`", f"- preset: `{scn.preset or 'default (paper sizes)'}`",
             f"- date: {now}",
             f"- wall time: **{timings['total']:.1f} s** ({timings['total'] / 60:.1f} min)", ""]
    if scn.preset:
        lines += [f"> Preset `{scn.preset}` shrinks every size (see the settings below): it "
                  "checks that the whole pipeline runs, its numbers are not expected to "
                  "reproduce the paper's.", ""]
    lines += ["## Table II", "",
              f"{n_tasks} unseen tasks; per task: adapt {ev.updates} updates × {ev.episodes} "
              f"episodes (lr {ev.lr:g}) from the initialisation (none for \"no update\"), then "
              f"{ev.eval_episodes} {'greedy' if ev.greedy else 'sampled'} episodes; mean ± 95 % "
              "CI over tasks (Student's t). Paper numbers from its Table II.", ""]
    md = []
    for r in table:
        p = PAPER_TABLE2.get(r["key"])
        pm = fmt_row(r)
        md.append({"method": r["method"], "data (ours)": pm["data collected"],
                   "data (paper)": f"{p[0]:.2f}" if p else "—",
                   "success % (ours)": pm["success (%)"],
                   "success % (paper)": f"{100 * p[1]:.2f}" if p else "—",
                   "reward (ours)": pm["reward"],
                   "reward (paper)": f"{p[2]:.2f}" if p else "—"})
    lines += [markdown_table(md, list(md[0])), "", reading(table) + ".", ""]
    lines += ["Endings of the evaluation episodes (all tasks):", "",
              markdown_table([{"method": r["method"], **{c: r[f"cause_{c}"] for c in
                                                         ("goal", "collision", "lost",
                                                          "deadline")}} for r in table],
                             ["method", "goal", "collision", "lost", "deadline"]), ""]
    lines += ["## The paper's claims, on these numbers", ""]
    lines += ["✓ holds, ✗ the opposite holds, ≈ not distinguishable at 95 %: every row is "
              "measured on the same tasks and episodes, so each claim is tested on the per-task "
              "differences (mean ± the 95 % half-width of their Student-t interval).", ""]
    lines += [f"- {mark} {text} ({detail})" for text, mark, detail in claims(table)]
    lines += ["", "## Figures", "",
              f"Fig. 2 — validation reward on {scn.tasks.n_validation} unseen tasks every "
              f"{run.validate_every} iterations (meta-DRL after {run.validation_updates} "
              "updates, joint learning directly):", "", "![Fig. 2](fig2_validation.png)", "",
              "Figs. 3–4 — reward during adaptation in Task I and Task II, and the trajectories "
              "after adaptation (collector blue/coloured, intruders red, GNs green, final area "
              "shaded):", "", "![Fig. 3](fig3_task1.png)", "", "![Fig. 4](fig4_task2.png)", ""]
    lines += ["## Time and machine", "",
              markdown_table([{"phase": k, "seconds": f"{v:.1f}"} for k, v in timings.items()],
                             ["phase", "seconds"]), "",
              markdown_table([{"": k, "value": v} for k, v in info.items()], ["", "value"]),
              ""]
    lines += ["## Notes", "",
              "- Validation (Fig. 2) follows the Table II protocol: adapt with sampled actions, "
              "then measure greedy episodes.",
              "- Every Table II row without \"no update\" adapts, vanilla DRL included "
              "(docs/model.md §5; the paper does not say).",
              "- Task I and Task II are two tasks of the task distribution drawn from "
              "`[tasks] seed`, chosen to differ (another number of GNs, centres ≥ L/3 apart); "
              "vanilla DRL trains on Task I.",
              f"- Joint learning's optimiser: `{scn.train.get('joint_optimizer', 'adam')}` "
              "(`[train] joint_optimizer`; see `agents.learners.joint` for why Adam is the "
              "default).",
              "", "## Settings", "", "```toml", dump_toml(scn.to_dict()).rstrip(), "```", ""]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """``uavswarm reproduce SCENARIO ...`` (``scenarios.cli``): into ``--out``, by default
    ``runs/<scenario>/reproduce`` (``reproduce-<preset>`` with ``--preset``)."""
    scn = load_scenario(args.scenario, args.overrides, args.preset)
    default = Path("runs", scn.name, "reproduce" + (f"-{args.preset}" if args.preset else ""))
    with hold(args.out or default) as out:
        reproduce(scn, out, seed=args.seed, progress=not args.quiet, argv=args.argv,
                  threads=requested_threads(args.threads))
    return 0

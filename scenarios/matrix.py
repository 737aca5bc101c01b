"""``uavswarm matrix``: the collision study matrix of a scenario's ``[matrix]`` table,
collectors (rows) × intruder policies (columns) × one factor of the world.

The table::

    [matrix]
    factor = "sensing_range"          # a [world] field: sensing_range, intruders, intruder_step
    values = [5.0, 10.0, 15.0]
    tasks = 50                        # per task seed, drawn from it
    episodes = 10                     # per task
    seeds = [0]                       # task seeds
    baseline = "random walk"          # the column every other is paired against

    [matrix.collectors]               # a row: label = its members (several learner seeds)
    "FOMAML" = ["runs/a/s0/checkpoint.pt", "runs/a/s1/checkpoint.pt", "runs/a/s2/checkpoint.pt"]
    "avoider" = ["avoider"]           # a built-in collector

    [matrix.intruder_policies]        # a column: label = its members (intruder policies: scripted
    "random walk" = ["random_walk"]   # names, checkpoints, import paths; several: adversary seeds)
    "adversary" = ["runs/adv/s0/intruders.pt", "runs/adv/s1/intruders.pt"]

Every cell (row, column, factor value) plays every member of the row against every member of
the column on the same tasks (``tasks`` drawn from each seed in the factor's world) and the same
episode seeds, so that under the same intruders every row meets the same starts, and every
column of one row the same starts as the baseline column (the intruders' starts are drawn
before anything acts).  Learned collectors are played greedily, without adaptation; learned
intruders sample their actions.  A cell's mean and 95 % CI are over its samples, one per
(row member, column member, task); ``seed_ci`` is the 95 % CI over the row members' own means
(the spread across learner seeds).  The paired difference of a cell against the baseline
column is taken per (row member, column member, task) against the same row member and task
under the baseline, with its 95 % CI.

Written: ``matrix.csv`` (one row per cell and metric: collision rate, data collected, success),
``matrix.md`` and ``matrix.png`` (per row, the collision rate and the data collected against
the factor, one line per column).
"""

from __future__ import annotations

import argparse
import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from agents.baselines import BUILTIN_COLLECTORS, baseline_collector, intruder_policy
from agents.policy import TorchPolicy
from agents.rollout import rollout
from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import Core
from uavswarm.tasks import TaskSampler

from . import plots
from .checkpoints import load_for
from .report import markdown_table, mean_ci, plus_minus, write_csv
from .runfolder import check_outputs, hold, write_text
from .scenario import Scenario, dump_toml, load_scenario
from .sections import MATRIX_METRICS as METRICS
from .sections import Matrix, parse_matrix

COLUMNS = ("collector", "intruders", "factor", "value", "metric", "n", "members", "mean",
           "ci", "seed_ci", "diff", "diff_ci")
FILES = ("matrix.csv", "matrix.md", "matrix.png")


def _collector(entry: str, scn: Scenario):
    """``(world, MakeCollector)`` of a row member: a built-in collector, or a checkpoint's φ
    played greedily in the scenario's world (with its ``knows_center``)."""
    if entry in BUILTIN_COLLECTORS:
        return scn.world, partial(baseline_collector, entry)
    if not entry.endswith(".pt"):
        raise ConfigError(f"[matrix.collectors] entry {entry!r}: a built-in collector "
                          f"({', '.join(BUILTIN_COLLECTORS)}) or a collector checkpoint (.pt)")
    ld = load_for(entry, scn)
    if ld.agents is not None:
        raise ConfigError(f"[matrix.collectors] {entry!r} is a per-agent run; the matrix plays "
                          "one collector policy")
    pol = TorchPolicy(ld.phi, ld.spec, greedy=True)
    return ld.cfg, lambda cfg, core: pol


def _intruder_policy(spec: str, world: WorldConfig):
    """The intruder policy of column member ``spec`` (``agents.baselines.intruder_policy``, a
    checkpoint's sampled); ``random_walk`` is the core's own walk (``rollout``'s
    ``intruder_policies=None``), the walk of the study's random-walk cells."""
    return None if spec == "random_walk" else intruder_policy(spec, world, greedy=False)


def _world(base: WorldConfig, factor: str, value: Any) -> WorldConfig:
    return base.replace(**{factor: value})


def _play(world: WorldConfig, make, intruder_policies, m: Matrix) -> dict[str, np.ndarray]:
    """Every seed's tasks of one (collector member, intruder member) in ``world``: ``{metric:
    [tasks × seeds]}`` per-task means."""
    out: dict[str, list] = {k: [] for k in METRICS}
    for s in m.seeds:
        tasks = TaskSampler(world).sample(m.tasks, seed=s)
        core = Core(world, len(tasks) * m.episodes)
        res = rollout(world, tasks, make(world, core), m.episodes, np.random.default_rng([s, 1]),
                      intruder_policies=intruder_policies, core=core).per_task()
        for k, key in METRICS.items():
            out[k] += list(res[key])
    return {k: np.asarray(v, np.float64) for k, v in out.items()}


def run_matrix(scn: Scenario, out: Path, *, progress: bool = False, log=print) -> list[dict]:
    """Play the matrix and write ``matrix.csv``, ``matrix.md`` and ``matrix.png``."""
    m = parse_matrix(scn.matrix)
    check_outputs(out, FILES)
    t0 = time.perf_counter()
    rows_worlds = {label: [_collector(e, scn) for e in entries]
                   for label, entries in m.collectors.items()}
    samples: dict[tuple, dict[str, np.ndarray]] = {}
    cells = [(r, c, v) for v in m.values for r in m.collectors for c in m.intruder_policies]
    for r, c, v in tqdm(cells, desc="matrix", unit="cell", disable=not progress):
        for i, (world, make) in enumerate(rows_worlds[r]):
            w = _world(world, m.factor, v)
            for j, spec in enumerate(m.intruder_policies[c]):
                pol = _intruder_policy(spec, w)
                samples[(r, c, v, i, j)] = _play(w, make, pol, m)
    rows = []
    for r, c, v in cells:
        n_i, n_j = len(m.collectors[r]), len(m.intruder_policies[c])
        for metric in METRICS:
            x = np.concatenate([samples[(r, c, v, i, j)][metric] for i in range(n_i)
                                for j in range(n_j)])
            base = np.concatenate([samples[(r, m.baseline, v, i, 0)][metric]
                                   for i in range(n_i) for _ in range(n_j)])
            per_member = [np.mean([samples[(r, c, v, i, j)][metric].mean() for j in range(n_j)])
                          for i in range(n_i)]
            mean, ci = mean_ci(list(x))
            diff, dci = mean_ci(list(x - base)) if c != m.baseline else (float("nan"),) * 2
            rows.append({"collector": r, "intruders": c, "factor": m.factor, "value": v,
                         "metric": metric, "n": len(x), "members": f"{n_i}x{n_j}",
                         "mean": mean, "ci": ci,
                         "seed_ci": mean_ci(per_member)[1] if n_i > 1 else float("nan"),
                         "diff": diff, "diff_ci": dci})
    seconds = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "matrix.csv", rows, COLUMNS)
    matrix_figure(rows, m, out / "matrix.png", title=f"collision study matrix: {scn.name}")
    write_text(out / "matrix.md", _markdown(scn, m, rows, seconds))
    log(f"wall time {seconds:.1f} s; wrote {out / 'matrix.csv'}, {out / 'matrix.md'}, "
        f"{out / 'matrix.png'}")
    return rows


def _cell_text(row: dict, pct: bool) -> str:
    scale, digits = (100, 1) if pct else (1, 2)
    text = plus_minus(row["mean"], row["ci"], scale, digits)
    if np.isfinite(row["diff"]):
        sign = "+" if row["diff"] >= 0 else ""
        text += f" ({sign}{plus_minus(row['diff'], row['diff_ci'], scale, digits)})"
    return text


def _markdown(scn: Scenario, m: Matrix, rows: list[dict], seconds: float) -> str:
    lines = [f"# Collision study matrix: {scn.name}", "",
             f"- factor: `{m.factor}` = {list(m.values)}; {m.tasks} tasks per seed × seeds "
             f"{list(m.seeds)} × {m.episodes} episodes per task; collectors greedy without "
             "adaptation, learned intruders sampled",
             "- each cell: mean ± 95 % CI over (collector member × intruder member × task); in "
             f"brackets the paired difference against `{m.baseline}` on the same tasks and "
             "collector member, ± its 95 % CI",
             *[f"- row `{r}`: {', '.join(f'`{e}`' for e in es)}" for r, es in
               m.collectors.items()],
             *[f"- column `{c}`: {', '.join(f'`{e}`' for e in es)}" for c, es in
               m.intruder_policies.items()], ""]
    for metric, title, pct in (("collision_rate", "Collision rate (%)", True),
                               ("data_collected", "Data collected", False),
                               ("success_rate", "Success (%)", True)):
        lines += [f"## {title}", ""]
        table = []
        for r in m.collectors:
            for v in m.values:
                cells = {x["intruders"]: _cell_text(x, pct) for x in rows
                         if x["collector"] == r and x["value"] == v and x["metric"] == metric}
                table.append({"collector": r, m.factor: v, **cells})
        lines += [markdown_table(table, ["collector", m.factor, *m.intruder_policies]), ""]
    lines += ["![matrix](matrix.png)", "", f"Wall time: {seconds:.1f} s.", "", "Scenario:", "",
              "```toml", dump_toml(scn.to_dict()).rstrip(), "```", ""]
    return "\n".join(lines)


def matrix_figure(rows: list[dict], m: Matrix, path: Path, title: str = "") -> Path:
    """Per collector (columns of panels): the collision rate in % (top) and the data collected
    (bottom) against the factor, one line per intruder policy (its own colour, line style and
    marker: ``plots.styles``), mean ± 95 % CI; one legend below the panels."""
    names = list(m.collectors)
    fig, axes = plots.figure(3.2 * len(names), 6.1, 2, len(names), sharey="row")
    x = np.arange(len(m.values), dtype=float)
    st = plots.styles([str(c) for c in m.intruder_policies])
    for j, r in enumerate(names):
        for k, c in enumerate(m.intruder_policies):
            s = st[str(c)]
            for ax, metric, scale in ((axes[0, j], "collision_rate", 100),
                                      (axes[1, j], "data_collected", 1)):
                sub = [next(q for q in rows if q["collector"] == r and q["intruders"] == c
                            and q["value"] == v and q["metric"] == metric) for v in m.values]
                y = np.array([q["mean"] for q in sub]) * scale
                e = np.nan_to_num(np.array([q["ci"] for q in sub])) * scale
                ax.errorbar(x + 0.08 * (k - (len(m.intruder_policies) - 1) / 2), y, yerr=e,
                            color=s["color"], ls=s["ls"], marker=s["marker"], mfc="none",
                            capsize=3, label=str(c))
        axes[0, j].set_title(r, fontsize=9)
        for ax, ylabel in zip(axes[:, j], ("collision rate (%)", "data collected per episode")):
            ax.set_xticks(x, [str(v) for v in m.values], fontsize=8)
            ax.grid(alpha=0.3)
            ax.set_xlabel(m.factor, fontsize=8)
            ax.set_ylabel(ylabel, fontsize=8)
    axes[0, 0].set_ylim(bottom=0)
    plots.shared_legend(fig, axes.ravel(), title="intruder policy", title_fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    return plots.save(fig, path)


def run(args: argparse.Namespace) -> int:
    """``uavswarm matrix SCENARIO`` (``scenarios.cli``): into ``--out``, by default
    ``runs/<scenario>/matrix``."""
    scn = load_scenario(args.scenario, args.overrides, args.preset)
    with hold(args.out or Path("runs", scn.name, "matrix")) as out:
        run_matrix(scn, out, progress=not args.quiet)
    return 0


__all__ = ["matrix_figure", "run", "run_matrix"]

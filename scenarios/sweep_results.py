"""The results of a sweep across seeds: ``sweep.md``, ``sweep.csv`` and their companions.

Every number here is a mean over the sweep's seeds of each seed's own number (its mean over
tasks), with the 95 % interval of that mean *across seeds* (Student's t with n_seeds - 1
degrees of freedom, ``agents.adapt.ci95``; empty for one seed): the spread that another seed of
the learners would show, which a single run's interval over tasks does not contain.

==========================  ======================================================================
``sweep.csv``               per grid point and method (Table II's rows for ``reproduce``, with
                            several collectors the team and per-collector rows of its
                            ``table.csv``; the algo for ``train``, with several collectors its
                            team and per-collector rows): n_seeds, seeds, then data
                            collected, success rate (a fraction) and reward, each with ``_ci``;
                            with several collectors also the lost, hit-collector and
                            hit-intruder shares of the collector-episodes (``ENDING_RATES``)
``sweep_seeds.csv``         the same numbers per seed (one row per cell and method)
``sweep_claims.csv``        ``reproduce`` of one collector: per grid point, each claim of the
                            report (:func:`scenarios.reproduce.claims`, tested in each seed on its
                            per-task differences) and in how many seeds it holds (✓), the
                            opposite holds (✗) or neither is distinguishable at 95 % (≈)
``sweep_table2.png``        ``reproduce`` and ``train``: per method, every seed's value as a
                            point and the mean across seeds with its interval
``sweep_study.csv``         ``study``: per grid point and study cell (the columns naming it in
                            ``study.csv``: factor, value, ...), each metric's mean and interval
                            across seeds (each seed's study cell is the mean over its tasks)
``sweep.md``                all of it as tables, and every cell's status, time and error; a
                            ``reproduce`` sweep's starts with Table II across seeds beside the
                            paper's values (:func:`table2_md`, the layout of ``report.md``)
==========================  ======================================================================

``python -m scenarios.sweep_results OUT`` prints that Table II again from ``OUT/sweep.csv``
(``--grid POINT`` for one grid point), as markdown to paste (the README's headline table).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.adapt import EvalResult, ci95

from . import plots
from .report import fmt_row, markdown_table, write_csv
from .reproduce import PAPER_TABLE2, claims
from .reproduce_collectors import ENDINGS, METHOD_KEYS, summarise
from .runfolder import write_text

METRICS = ("data_collected", "success_rate", "reward")
ENDING_RATES = {"lost_rate": "cause_lost", "collector_collision_rate": "cause_collision_collector",
                "intruder_collision_rate": "cause_collision_intruder"}
"""With several collectors, each row also gives these endings as a share of its
collector-episodes (the count of the ending over the count of every ending: each
collector-episode ends exactly one way, ``reproduce_collectors.ENDINGS``)."""
LABELS = {"data_collected": "data collected", "success_rate": "success (%)", "reward": "reward",
          "collision_rate": "collision (%)", "lost_rate": "lost (%)",
          "collector_collision_rate": "hit collector (%)",
          "intruder_collision_rate": "hit intruder (%)"}
YLABELS = {"data_collected": "data collected per episode", "success_rate": "success (%)",
           "reward": "mean episode reward"}
"""The y axis of each metric's panel in :func:`table2_figure`."""
SCALE = {"data_collected": (1.0, 2), "success_rate": (100.0, 1), "reward": (1.0, 1)}
"""How each metric is printed: factor (a fraction as %) and decimals."""
STUDY_SHOWN = ("collision_rate", "success_rate", "data_collected", "reward")
"""The study metrics in ``sweep.md`` (``sweep_study.csv`` has every metric of ``study.csv``)."""
MARKS = {"✓": "holds", "✗": "opposite", "≈": "undecided"}


@dataclass
class CellResult:
    """One cell as the sweep ends: ``done``, ``failed`` (with its error) or ``unfinished``."""

    id: str
    seed: int
    grid: str
    algo: str | None
    out: Path
    status: str
    seconds: float | None = None
    error: str | None = None
    rows: list[dict[str, Any]] = field(default_factory=list)
    """Its per-method numbers (``key``, ``method``, the metrics); empty unless done."""
    claims: list[tuple[str, str, str]] = field(default_factory=list)
    study: list[dict[str, Any]] = field(default_factory=list)
    table2: bool = True
    """A reproduce cell's rows are Table II's (False: a several-collector table's, no
    claims)."""


# ------------------------------------------------------------------------------ reading
def table2_rows(out: Path) -> list[dict[str, Any]]:
    """The rows of a reproduce cell (``report.json``): Table II's (per-task values included),
    or with several collectors (``scenarios.reproduce_collectors``) every row of its
    ``table.csv``, a team row and a row per collector for every method, keyed
    ``<method key>/<agent>`` (``reproduce_collectors.METHOD_KEYS``: e.g. ``agents/team``,
    ``fomaml/datacollector_1``, ``mappo (no update)/team``) and named ``<method>: <agent>``."""
    doc = json.loads((out / "report.json").read_text())
    if "table2" in doc:
        return doc["table2"]
    if "table" not in doc:
        raise KeyError(f"{out / 'report.json'} holds neither Table II ('table2') nor a "
                       "several-collector table ('table')")
    return [{**r, "key": f"{METHOD_KEYS.get(r['method'], r['method'])}/{r['agent']}",
             "method": f"{r['method']}: {r['agent']}"} for r in doc["table"]]


def is_table2(rows: Sequence[Mapping[str, Any]]) -> bool:
    """Rows read by :func:`table2_rows` are Table II's (not a several-collector table's)."""
    return not any("agent" in r for r in rows)


def ending_rates(row: Mapping[str, Any]) -> dict[str, float]:
    """:data:`ENDING_RATES` of a several-collector row (its ``cause_<ending>`` counts); ``{}``
    for a row without them (one collector's Table II)."""
    if not all(f"cause_{e}" in row for e in ENDINGS):
        return {}
    n = sum(float(row[f"cause_{e}"]) for e in ENDINGS)
    return {r: float(row[c]) / n if n else math.nan for r, c in ENDING_RATES.items()}


def evaluate_rows(out: Path, algo: str | None) -> list[dict[str, Any]]:
    """The rows of a train cell (its ``evaluate/evaluate.json``): one row, keyed by the algo;
    with several collectors a team row and a row per collector, keyed ``<algo>/<agent>``,
    summed and shared out as in the several-collector reproduction's table
    (``reproduce_collectors.summarise``: team data and reward summed over the collectors per
    task, success over collector-episodes), with :data:`ENDING_RATES`."""
    doc = json.loads((out / "evaluate" / "evaluate.json").read_text())
    key, method = algo or doc.get("method", "checkpoint"), doc.get("method", algo)
    if len(doc.get("per_agent") or {}) < 2:
        return [{"key": key, "method": method, **{m: doc["summary"][m] for m in METRICS}}]
    res = EvalResult(_arrays(doc["per_task"]),
                     per_agent={a: _arrays(rows) for a, rows in doc["per_agent"].items()})
    # episodes=0: the rows' episode count is not read here (the endings' counts give the shares)
    return [{"key": f"{key}/{r['agent']}", "method": f"{method}: {r['agent']}",
             **{m: r[m] for m in METRICS}, **ending_rates(r)}
            for r in summarise(method, res, 0)]


def _arrays(rows: Mapping[str, Sequence[float]]) -> dict[str, np.ndarray]:
    return {k: np.asarray(v, np.float64) for k, v in rows.items()}


def _study_rows(out: Path) -> list[dict[str, Any]]:
    """The rows of a study cell's ``study.csv``: ``id``, the columns that name the study cell
    (factor, value, and whichever others it has, e.g. the collector), then every metric (a
    column with a ``_ci`` beside it) as a float (NaN where empty)."""
    with open(out / "study.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        cols = list(reader.fieldnames or [])
        metrics = [c for c in cols if c + "_ci" in cols]
        ids = [c for c in cols if c not in metrics and not c.endswith("_ci") and c != "n"]
        return [{"id": {c: r[c] for c in ids},
                 **{m: float(r[m]) if r[m] else math.nan for m in metrics}} for r in reader]


def headline(command: str, out: Path) -> dict[str, float]:
    """The numbers a finished cell reports to Tune (its CSV / TensorBoard logs):
    ``<method>/<metric>`` for reproduce and train, the study cells' count for study."""
    if command == "study":
        return {"study_cells": float(len(_study_rows(out)))}
    rows = table2_rows(out) if command == "reproduce" else evaluate_rows(out, None)
    return {f"{r['key']}/{m}": float(r[m]) for r in rows for m in METRICS}


def load_cell(command: str, res: CellResult) -> CellResult:
    """Fill a done cell's numbers from its files."""
    if command == "reproduce":
        table = table2_rows(res.out)
        res.rows = [{"key": r["key"], "method": r["method"], **{m: r[m] for m in METRICS},
                     **ending_rates(r)} for r in table]
        res.table2 = is_table2(table)
        res.claims = claims(table) if res.table2 else []
    elif command == "train":
        res.rows = evaluate_rows(res.out, res.algo)
    else:
        res.study = _study_rows(res.out)
    return res


# ------------------------------------------------------------------------------ across seeds
def _grouped(results: Sequence[CellResult], rows_of: Callable[[CellResult], list[dict]],
             key_of: Callable[[dict], tuple]) -> dict[tuple, list[tuple[int, dict]]]:
    """``{(grid, *key_of(row)): [(seed, row), ...]}`` over the done cells, in first-seen order."""
    groups: dict[tuple, list[tuple[int, dict]]] = {}
    for res in results:
        for row in rows_of(res):
            groups.setdefault((res.grid, *key_of(row)), []).append((res.seed, row))
    return groups


def _summary(members: list[tuple[int, dict]], metrics: Sequence[str]) -> dict[str, Any]:
    """n_seeds, the seeds, and each metric's mean and 95 % half-width across the seeds."""
    out: dict[str, Any] = {"n_seeds": len(members),
                           "seeds": " ".join(str(s) for s, _ in members)}
    for m in metrics:  # over the seeds where the metric is defined (a rate of no events isn't)
        v = np.array([row[m] for _, row in members], dtype=np.float64)
        v = v[np.isfinite(v)]
        out[m], out[m + "_ci"] = (float(v.mean()) if v.size else math.nan), ci95(v)
    return out


def table_across(results: Sequence[CellResult]) -> list[dict[str, Any]]:
    """One row per grid point and method: its Table II numbers across seeds."""
    groups = _grouped(results, lambda r: r.rows, lambda row: (row["key"],))
    return [{"grid": grid, "key": key, "method": members[0][1]["method"],
             **_summary(members, row_metrics([row for _, row in members]))}
            for (grid, key), members in groups.items()]


def row_metrics(rows: Sequence[Mapping]) -> tuple[str, ...]:
    """:data:`METRICS`, then the :data:`ENDING_RATES` that every one of ``rows`` has (all of
    them with several collectors, none for Table II)."""
    return METRICS + tuple(r for r in ENDING_RATES if rows and all(r in row for row in rows))


def claims_across(results: Sequence[CellResult]) -> list[dict[str, Any]]:
    """Per grid point and claim: the seeds where it holds, its opposite holds, neither."""
    groups = _grouped(results, lambda r: [{"claim": t, "mark": mk} for t, mk, _ in r.claims],
                      lambda row: (row["claim"],))
    rows = []
    for (grid, claim), members in groups.items():
        marks = [row["mark"] for _, row in members]
        rows.append({"grid": grid, "claim": claim, "n_seeds": len(marks),
                     **{name: marks.count(mk) for mk, name in MARKS.items()}})
    return rows


def study_across(results: Sequence[CellResult]) -> list[dict[str, Any]]:
    """Per grid point and study cell (its ``id`` columns: factor, value and the collector,
    the study's own or one of its baselines): each metric across seeds."""
    groups = _grouped(results, lambda r: r.study, lambda row: tuple(row["id"].items()))
    return [{"grid": grid, **dict(ids), **_summary(members, [k for k in members[0][1]
                                                              if k != "id"])}
            for (grid, *ids), members in groups.items()]


# ------------------------------------------------------------------------------ writing
def _pm(mean: float, ci: float, metric: str) -> str:
    scale, digits = SCALE.get(metric, (100.0, 1) if metric.endswith("_rate") else (1.0, 2))
    half = "" if not math.isfinite(ci) else f" ± {ci * scale:.{digits}f}"
    return f"{mean * scale:.{digits}f}{half}"


def _md_rows(rows: Sequence[Mapping], first: Sequence[str], metrics: Sequence[str]
             ) -> list[dict[str, Any]]:
    return [{**{c: r[c] for c in first},
             **{LABELS.get(m, m): _pm(r[m], r[m + "_ci"], m) for m in metrics}} for r in rows]


def table2_md(rows: Sequence[Mapping]) -> str:
    """Table II across seeds beside the paper's, in the layout of a reproduction's
    ``report.md``: per method (the rows of one grid point of ``sweep.csv``, or of
    :func:`table_across`), the seeds it is over, then for data, success (%) and reward our
    mean ± its 95 % interval across seeds and the paper's value
    (``scenarios.reproduce.PAPER_TABLE2``; "—" for a method the paper does not have)."""
    md = []
    for r in rows:
        p, pm = PAPER_TABLE2.get(r["key"]), fmt_row(r)
        md.append({"method": r["method"], "seeds": r["n_seeds"],
                   "data (ours)": pm["data collected"],
                   "data (paper)": f"{p[0]:.2f}" if p else "—",
                   "success % (ours)": pm["success (%)"],
                   "success % (paper)": f"{100 * p[1]:.2f}" if p else "—",
                   "reward (ours)": pm["reward"], "reward (paper)": f"{p[2]:.2f}" if p else "—"})
    return markdown_table(md, list(md[0]) if md else ["method"])


def _table2_section(table: Sequence[Mapping]) -> list[str]:
    """``sweep.md``'s first section (reproduce): :func:`table2_md` per grid point."""
    n = max((r["n_seeds"] for r in table), default=0)
    lines = [f"## Table II across seeds ({n} seeds)", "",
             "Per method, the mean over seeds of each seed's mean over the unseen tasks, ± the "
             "95 % interval across seeds (Student's t); the paper's numbers from its Table II.",
             ""]
    groups = _by_grid(table)
    for grid, group in groups.items():
        lines += [*([f"Grid point: {grid}", ""] if len(groups) > 1 or grid != "(none)" else []),
                  table2_md(group), ""]
    return lines


def read_table(path: Path) -> list[dict[str, Any]]:
    """The rows of a sweep's ``sweep.csv`` (``path`` the file or the sweep's folder), metrics
    and ``n_seeds`` as numbers (NaN where empty): what :func:`table2_md` takes."""
    path = path / "sweep.csv" if path.is_dir() else path
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    nums = [m + s for m in METRICS for s in ("", "_ci")]
    return [{**r, "n_seeds": int(r["n_seeds"]),
             **{c: float(r[c]) if r[c] else math.nan for c in nums}} for r in rows]


def _by_grid(rows: Sequence[Mapping]) -> dict[str, list[Mapping]]:
    out: dict[str, list[Mapping]] = {}
    for r in rows:
        out.setdefault(r["grid"], []).append(r)
    return out


def _cells_md(results: Sequence[CellResult]) -> str:
    rows = [{"cell": r.id, "seed": r.seed, "grid": r.grid, "status": r.status,
             "seconds": "" if r.seconds is None else f"{r.seconds:.1f}",
             "error": (r.error or "").replace("|", "/")} for r in results]
    return markdown_table(rows, ["cell", "seed", "grid", "status", "seconds", "error"])


def write_results(out: Path, command: str, header: Sequence[str],
                  results: Sequence[CellResult]) -> dict[str, Any]:
    """Write every file of the module docstring that applies to ``command``; returns the rows
    (``table``, ``claims``, ``study``)."""
    done = [r for r in results if r.status == "done"]
    table, claims_rows, study = table_across(done), claims_across(done), study_across(done)
    lines = [*header[:1], ""]
    paper = command == "reproduce" and all(r.table2 for r in done)
    if paper:  # sweep.md starts with the table the README shows
        lines += _table2_section(table)
    lines += ["## This sweep", *header[1:], ""]
    if command == "study":
        lines += _write_study(out, study)
    else:
        lines += _write_table(out, command, done, table, paper)
    if paper:
        write_csv(out / "sweep_claims.csv", claims_rows,
                  ["grid", "claim", "n_seeds", *MARKS.values()])
        lines += _claims_md(claims_rows)
    if table:
        table2_figure(done, table, out / "sweep_table2.png")
        lines += ["## Figure", "", "Every seed's value (points) and the mean across seeds with "
                  "its 95 % interval:", "", "![across seeds](sweep_table2.png)", ""]
    lines += ["## Cells", "", _cells_md(results), ""]
    write_text(out / "sweep.md", "\n".join(lines))
    return {"table": table, "claims": claims_rows, "study": study}


def _write_table(out: Path, command: str, done: Sequence[CellResult],
                 table: Sequence[Mapping], paper: bool = False) -> list[str]:
    """``sweep_seeds.csv``, ``sweep.csv`` and their section of ``sweep.md`` (none for Table
    II, ``paper``: it is the first section)."""
    metrics = row_metrics(table)
    several = len(metrics) > len(METRICS)  # the ending shares: several collectors
    write_csv(out / "sweep_seeds.csv", [{"grid": r.grid, "seed": r.seed, "cell": r.id, **row}
                                        for r in done for row in r.rows],
              ["grid", "seed", "cell", "key", "method", *metrics])
    write_csv(out / "sweep.csv", table, ["grid", "key", "method", "n_seeds", "seeds",
                                         *[m + s for m in metrics for s in ("", "_ci")]])
    if paper:  # its table is the first section (_table2_section)
        return []
    title = ("Several collectors across seeds (team and per-collector rows)"
             if several else "uavswarm evaluate across seeds")
    what = "Mean over seeds of each seed's mean over the unseen tasks" + (
        " (an ending's share: of each seed's collector-episodes)" if several else "")
    return _stats_md(title, what, table, ["method", "n_seeds"], metrics)


def _write_study(out: Path, study: Sequence[Mapping]) -> list[str]:
    """``sweep_study.csv`` (the columns of the cells' ``study.csv``) and its section."""
    first = study[0] if study else {}
    metrics = [c for c in first if c + "_ci" in first]
    ids = [c for c in first if c not in ("grid", "n_seeds", "seeds", *metrics)
           and not c.endswith("_ci")]
    write_csv(out / "sweep_study.csv", study, ["grid", *ids, "n_seeds", "seeds",
                                               *[m + s for m in metrics for s in ("", "_ci")]])
    return _stats_md("Collision study across seeds", "Per study cell, the mean over seeds of "
                     "each seed's mean over its tasks", study, [*ids, "n_seeds"],
                     [m for m in STUDY_SHOWN if m in metrics])


def _stats_md(title: str, what: str, rows: Sequence[Mapping], first: Sequence[str],
              metrics: Sequence[str]) -> list[str]:
    """A section of ``sweep.md``: one table per grid point of the rows' means ± intervals."""
    lines = [f"## {title}", "", f"{what}; ± is the 95 % interval across seeds (Student's t).",
             ""]
    for grid, group in _by_grid(rows).items():
        md = _md_rows(group, first, metrics)
        lines += [f"Grid point: {grid}", "", markdown_table(md, list(md[0])), ""]
    return lines


def _claims_md(rows: Sequence[Mapping]) -> list[str]:
    lines = ["## The report's claims across seeds", "",
             "Each seed tests each claim on its per-task differences (see its report.md): "
             "holds (✓), the opposite holds (✗), not distinguishable at 95 % (≈).", ""]
    for grid, group in _by_grid(rows).items():
        lines += [f"Grid point: {grid}", ""]
        lines += [f"- {r['claim']}: {r['holds']} of {r['n_seeds']} seeds"
                  + (f" (opposite in {r['opposite']}, undecided in {r['undecided']})"
                     if r["holds"] < r["n_seeds"] else "") for r in group]
        lines.append("")
    return lines


def table2_figure(done: Sequence[CellResult], table: Sequence[Mapping], path: Path) -> Path:
    """Three panels (data collected per episode, success %, reward): per method (the x axis,
    each in its colour: ``plots.styles``; each grid point in its colour when there are
    several), each grid point's seeds as points and their mean with its 95 % interval across
    seeds as a diamond; one legend below the panels."""
    keys = list(dict.fromkeys(r["key"] for r in table))
    grids = list(dict.fromkeys(r["grid"] for r in table))
    width = 0.8 / len(grids)
    by_method = plots.styles(keys)
    by_grid = plots.styles(grids) if len(grids) > 1 else {}
    fig, axes = plots.figure(4.2 * len(METRICS), 4.3, 1, len(METRICS))
    for ax, m in zip(axes[0], METRICS):
        scale = SCALE[m][0]
        for g, grid in enumerate(grids):
            x0 = np.arange(len(keys)) - 0.4 + width * (g + 0.5)
            prefix = f"{grid}: " if by_grid else ""
            for i, key in enumerate(keys):
                vals = [row[m] for r in done if r.grid == grid for row in r.rows
                        if row["key"] == key]
                stat = next((r for r in table if r["grid"] == grid and r["key"] == key), None)
                if stat is None:
                    continue
                c = (by_grid.get(grid) or by_method[key])["color"]
                ax.scatter(np.full(len(vals), x0[i]), np.asarray(vals) * scale, s=12,
                           alpha=0.45, color=c, linewidths=0, label=f"{prefix}one seed")
                ci = stat[m + "_ci"] * scale if math.isfinite(stat[m + "_ci"]) else 0.0
                ax.errorbar(x0[i] + width * 0.25, stat[m] * scale, yerr=ci, fmt="D", ms=5,
                            color=c, capsize=3,
                            label=f"{prefix}mean ± 95 % CI across seeds")
        ax.set_xticks(np.arange(len(keys)), keys, rotation=30, ha="right", fontsize=8)
        ax.set_title(LABELS[m])
        ax.set_xlabel("method", fontsize=8)
        ax.set_ylabel(YLABELS[m], fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    plots.shared_legend(fig, axes[0])
    fig.suptitle(f"across {max(r['n_seeds'] for r in table)} seeds")
    return plots.save(fig, path)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m scenarios.sweep_results OUT [--grid POINT]``: print a reproduce sweep's
    Table II across seeds beside the paper's, as markdown (:func:`table2_md` of
    ``OUT/sweep.csv``, one table per grid point), e.g. for the README."""
    p = argparse.ArgumentParser(prog="python -m scenarios.sweep_results",
                                description=main.__doc__.split(": ", 1)[1])
    p.add_argument("out", type=Path, help="the sweep's folder (or its sweep.csv)")
    p.add_argument("--grid", default=None, metavar="POINT",
                   help="only this grid point (as in sweep.csv, e.g. world.intruders=3)")
    args = p.parse_args(argv)
    try:
        rows = read_table(args.out)
    except (OSError, KeyError, ValueError) as e:
        p.error(f"{args.out}: not a reproduce sweep's sweep.csv ({e})")
    groups = _by_grid(r for r in rows if args.grid in (None, r["grid"]))
    if not groups:
        p.error(f"--grid {args.grid!r}: not in {args.out}; there: "
                f"{', '.join(dict.fromkeys(r['grid'] for r in rows))}")
    for grid, group in groups.items():
        print(*([f"Grid point: {grid}", ""] if len(groups) > 1 else []), table2_md(group),
              "", sep="\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

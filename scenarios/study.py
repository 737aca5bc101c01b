"""The multi-agent collision study behind ``uavswarm study``.

One factor at a time is swept around the scenario's world — the number of intruders, their
step, the sensing range (0 m: blind), the collision check (``swept``/``endpoint``) and the
intruders' policy (the paper's random walk, the scripted :class:`~agents.baselines.Pursuer`, or
``learned``: any policy of ``--intruder-policy``, a checkpoint's sampled or the user's own code,
read by ``agents.baselines.intruder_policy``) — and every cell is played over every seed:
``tasks`` tasks drawn from the seed, ``episodes`` episodes each, greedy collector.

The collector is a checkpoint's φ played directly, without adaptation (``--checkpoint``), or a
built-in collector (``[study] collector``): ``straight`` flies straight at the final area and
avoids nothing (its collision rate is the traffic's exposure), ``random`` turns at random,
``avoider`` flies straight but turns away from what it senses (``agents.baselines.Avoider``),
``oracle`` is the privileged nearest-GN collector (``agents.baselines.NearestGNOracle``, played
on the cell's core; it avoids nothing).  ``[study] baselines`` adds built-in collectors to
every cell, one row each, on the same seeds: under the random walk every collector of a cell
meets the same intruder starts and walks (the core draws them whatever the collector does).

Every rate is a fraction of episodes; a cell's mean and 95 % CI are over its tasks × seeds
(per-task means as the samples, Student's t).  An *encounter* is a slot in which the
collector flew while sensing another UAV (``agents.rollout.count_encounters``); a task's
collisions per encounter are its collisions ÷ its encounters, averaged over the tasks that
had an encounter (none has at 0 m: the column is then empty), so that avoiding what is sensed
is told apart from meeting less traffic.  A collision in a slot whose observation showed no
UAV (``agents.adapt.unsensed_collisions``: a UAV beyond the sensing range at the slot's start
that reached the collector within the slot) is *unsensed*; the sensed collisions per encounter
leave those out, and so measure the avoidance of what is sensed alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from agents.adapt import unsensed_collisions
from agents.baselines import Pursuer, baseline_collector, intruder_policy
from agents.policy import TorchPolicy
from agents.protocol import Policy
from agents.rollout import rollout
from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import Core
from uavswarm.tasks import TaskSampler

from . import plots
from .checkpoints import collision_mask, load_for
from .report import markdown_table, mean_ci, plus_minus, text_table, write_csv
from .runfolder import check_outputs, hold, write_text
from .scenario import Scenario, StudyConfig, dump_toml, load_scenario

FACTORS = ("intruders", "intruder_step", "sensing_range", "collision_check", "intruder_policy")
METRICS = ("collision_rate", "success_rate", "data_collected", "lost_rate", "deadline_rate",
           "reward", "encounters", "collisions_per_encounter", "unsensed_collision_rate",
           "sensed_collisions_per_encounter")
COLUMNS = ("factor", "value", "collector", "n",
           *[m + s for m in METRICS for s in ("", "_ci")])
PER_TASK = {"collision_rate": "cause_collision", "success_rate": "success_rate",
            "data_collected": "data_collected", "lost_rate": "cause_lost",
            "deadline_rate": "cause_deadline", "reward": "reward", "encounters": "encounters"}
"""Each study metric but collisions per encounter and the ``Rollout.per_task`` metric it is."""
BASELINE_TEXT = {"straight": "built-in 'straight': turns towards the final area, avoids nothing",
                 "random": "built-in 'random': a uniform turn every slot",
                 "avoider": "built-in 'avoider': towards the final area, turning away from the "
                            "UAVs it senses (own observation only)",
                 "oracle": "built-in 'oracle' (privileged: reads the GNs from the core): nearest "
                           "GN with data, then home; avoids nothing"}
MD_COLUMNS = ("factor", "value", "collector", "n", "collision (%)",
              "collisions per encounter (%)", "unsensed collision (%)",
              "sensed collisions per encounter (%)", "encounters", "success (%)",
              "data collected", "lost (%)", "reward")


MakeCollector = Callable[[WorldConfig, Core], Policy]
"""Builds a collector for a cell's world and the core it is played on."""


@dataclass
class Players:
    """Who plays in the study: the world, the collectors (``{name: builder}``, the collector
    first, then the baselines), a line describing each, and the learned intruder policy
    (None without one)."""

    world: WorldConfig
    collectors: dict[str, MakeCollector]
    who: dict[str, str]
    learned: Policy | None = None


def run_study(scn: Scenario, out: Path, *, checkpoint: str | None = None,
              intruder_checkpoint: str | None = None, seeds: list[int] | None = None,
              progress: bool = False, log=print) -> list[dict[str, Any]]:
    """Run the sweep; writes ``study.csv``, ``study.md`` and ``study.png`` into ``out``."""
    check_outputs(out, ("study.csv", "study.md", "study.png"),
                  inputs=[checkpoint, intruder_checkpoint])
    t0 = time.perf_counter()
    st = scn.study
    seeds = list(st.seeds) if seeds is None else seeds
    icp = intruder_checkpoint or st.intruder_checkpoint or None
    players = _players(scn, checkpoint, icp)
    notes = [f"intruder_policy 'learned': {icp}"] if icp and "learned" in st.intruder_policy \
        else []
    if "learned" in st.intruder_policy and players.learned is None:
        notes.append("intruder_policy 'learned' skipped: no --intruder-policy given")
    rows = _sweep(st, players, seeds, progress)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "study.csv", rows, COLUMNS)
    plots.study_figure(rows, out / "study.png", title=f"collision study on {scn.name!r} "
                       f"({', '.join(players.collectors)})")
    md_rows = [_markdown_row(r) for r in rows]
    write_text(out / "study.md", _markdown(scn, players, seeds, notes, md_rows,
                                            time.perf_counter() - t0))
    for n in notes:
        log(f"note: {n}")
    for name, text in players.who.items():
        log(f"collector {name}: {text}")
    log(text_table(md_rows, MD_COLUMNS))
    log(f"wrote {out / 'study.csv'}, {out / 'study.md'}, {out / 'study.png'}")
    return rows


def _players(scn: Scenario, checkpoint: str | None, icp: str | None) -> Players:
    """The collector (a checkpoint's φ played greedily, or the built-in one), the built-in
    baselines, and the ``learned`` intruder policy of ``icp`` (a checkpoint's sampled), refused
    unless it fits the world."""
    if checkpoint:
        ld = load_for(checkpoint, scn)
        if ld.agents is not None:  # the study plays one policy for every collector
            raise ConfigError(f"{checkpoint} is a per-agent run with {len(ld.groups)} collector "
                              "groups; the study plays one policy for every collector: use "
                              "`uavswarm evaluate`, which plays each group's φ")
        mask = collision_mask(scn, ld.phi)
        phi = TorchPolicy(ld.phi, ld.spec, greedy=True, collision_mask=mask)
        players = Players(ld.cfg, {"checkpoint": lambda cfg, core: phi},
                          {"checkpoint": f"{checkpoint} ({ld.label}), φ played directly (no "
                                         "adaptation), greedy"
                                         + (f", collision mask {mask:g}" if mask else "")})
    else:
        players = Players(scn.world, {}, {})
    for name in (() if checkpoint else (scn.study.collector,)) + scn.study.baselines:
        players.collectors.setdefault(name, partial(baseline_collector, name))
        players.who.setdefault(name, BASELINE_TEXT[name])
    if icp:
        players.learned = intruder_policy(icp, players.world, greedy=False)
    return players


def _sweep(st: StudyConfig, players: Players, seeds: list[int],
           progress: bool) -> list[dict[str, Any]]:
    """One row per (factor, value, collector): the factor set in the base world (or the
    intruders' policy chosen), played over every seed; cells with the same world and
    intruder policy are played once."""
    cells = [(f, v) for f in FACTORS for v in getattr(st, f)
             if not (f == "intruder_policy" and v == "learned" and players.learned is None)]
    cache: dict[tuple, dict] = {}
    rows = []
    for f, v in tqdm(cells, desc="study", unit="cell", leave=False, disable=not progress):
        cfg = players.world if f == "intruder_policy" else players.world.replace(**{f: v})
        policy = v if f == "intruder_policy" else "random_walk"
        for name, make in players.collectors.items():
            key = (repr(sorted(cfg.to_dict().items())), policy, name)
            if key not in cache:
                cache[key] = _cell(cfg, st, make, policy, players.learned, seeds)
            rows.append({"factor": f, "value": v, "collector": name, **cache[key]})
    return rows


def _cell(cfg: WorldConfig, st: StudyConfig, make: MakeCollector, policy: str,
          learned: Policy | None, seeds: list[int]) -> dict[str, float]:
    """Every seed's ``st.tasks`` tasks × ``st.episodes`` episodes in world ``cfg`` with the
    collector of ``make`` and the intruders' ``policy``; the mean and 95 % CI of each metric
    over the per-task means."""
    intruder_policies = {"random_walk": None, "pursuer": Pursuer(cfg), "learned": learned}[policy]
    per_task: dict[str, list[float]] = {m: [] for m in METRICS}
    for s in seeds:
        tasks = TaskSampler(cfg).sample(st.tasks, seed=s)
        core = Core(cfg, len(tasks) * st.episodes)
        played = rollout(cfg, tasks, make(cfg, core), st.episodes,
                         np.random.default_rng([s, 1]), intruder_policies=intruder_policies,
                         core=core)
        res = played.per_task()
        for m, key in PER_TASK.items():
            per_task[m] += list(res[key])
        per_task["collisions_per_encounter"] += list(per_encounter(res))
        unseen = unsensed_collisions(played) / st.episodes
        per_task["unsensed_collision_rate"] += list(unseen)
        per_task["sensed_collisions_per_encounter"] += list(per_encounter(
            {"encounters": res["encounters"], "cause_collision": res["cause_collision"] - unseen}))
    cell: dict[str, float] = {"n": len(per_task["reward"])}
    for m, vals in per_task.items():
        cell[m], cell[m + "_ci"] = mean_ci(vals)
    return cell


def per_encounter(per_task: dict[str, np.ndarray]) -> np.ndarray:
    """[K] each task's collisions per encounter (``Rollout.per_task`` metrics: the
    collision fraction ÷ the encounters per episode); NaN for a task without encounters."""
    enc = np.asarray(per_task["encounters"], dtype=np.float64)
    coll = np.asarray(per_task["cause_collision"], dtype=np.float64)
    return coll / np.where(enc > 0, enc, np.nan)


def _pm(r: dict, m: str, pct: bool = False) -> str:
    """``mean ± ci`` of metric ``m`` of a study row (in % with ``pct``)."""
    return plus_minus(r[m], r[m + "_ci"], 100.0 if pct else 1.0, 1 if pct else 2)


def _markdown_row(r: dict) -> dict[str, Any]:
    cpe, spe = r["collisions_per_encounter"], r["sensed_collisions_per_encounter"]
    return {"factor": r["factor"], "value": r["value"], "collector": r["collector"],
            "n": r["n"], "collision (%)": _pm(r, "collision_rate", True),
            "collisions per encounter (%)": _pm(r, "collisions_per_encounter", True)
            if math.isfinite(cpe) else "–",
            "unsensed collision (%)": _pm(r, "unsensed_collision_rate", True),
            "sensed collisions per encounter (%)": _pm(r, "sensed_collisions_per_encounter",
                                                       True) if math.isfinite(spe) else "–",
            "encounters": _pm(r, "encounters"),
            "success (%)": _pm(r, "success_rate", True),
            "data collected": _pm(r, "data_collected"),
            "lost (%)": _pm(r, "lost_rate", True), "reward": _pm(r, "reward")}


def _markdown(scn: Scenario, players: Players, seeds: list[int], notes: list[str],
              md_rows: list[dict], seconds: float) -> str:
    """``study.md``: what was played, the table, the figure, the wall time, the scenario."""
    st = scn.study
    base_keys = {k: getattr(players.world, k) for k in FACTORS[:-1]}
    text = [f"# Collision study: {scn.name}", "",
            *[f"- collector {name}: {who}" for name, who in players.who.items()],
            f"- base world: {base_keys}, intruders walk randomly unless the factor is "
            "intruder_policy",
            f"- each cell: seeds {seeds} x {st.tasks} tasks (drawn from the seed) x "
            f"{st.episodes} episodes; n = tasks x seeds; ± is the 95% CI over them "
            "(Student's t); every collector of a cell plays the same seeds",
            "- encounters: slots per episode in which the collector flew while sensing another "
            "UAV; collisions per encounter: a task's collisions ÷ its encounters, over the "
            "tasks with an encounter (– where none had one); unsensed collision: the episodes "
            "ending in a collision in a slot whose observation showed no UAV (one beyond the "
            "sensing range at the slot's start: no observation tells of it); sensed collisions "
            "per encounter: the other collisions ÷ the encounters (what avoiding what is "
            "sensed can lower)",
            *[f"- note: {n}" for n in notes], "",
            markdown_table(md_rows, MD_COLUMNS), "", "![study](study.png)", "",
            f"Wall time: {seconds:.1f} s.", "",
            "Scenario:", "", "```toml", dump_toml(scn.to_dict()).rstrip(), "```", ""]
    return "\n".join(text)


def run(args: argparse.Namespace) -> int:
    """``uavswarm study SCENARIO ...`` (``scenarios.cli``): into ``--out``, by default
    ``runs/<scenario>/study``; ``--collector`` replaces ``[study] collector``, ``--seed`` the
    ``[study] seeds``."""
    scn = load_scenario(args.scenario, args.overrides, args.preset)
    if args.collector:
        scn = scn.replace(study=dataclasses.replace(scn.study, collector=args.collector))
    with hold(args.out or Path("runs", scn.name, "study")) as out:
        run_study(scn, out, checkpoint=args.checkpoint,
                  intruder_checkpoint=args.intruder_policy,
                  seeds=None if args.seed is None else [args.seed], progress=not args.quiet)
    return 0

"""The multi-agent collision study behind ``uavswarm study``.

One factor at a time is swept around the scenario's world — the number of intruders, their
step, the sensing range, the collision check (``swept``/``endpoint``) and the intruders'
policy (the paper's random walk, the scripted :class:`~agents.baselines.Pursuer`, or a learned
policy from ``--intruder-checkpoint``) — and every cell is played over every seed: ``tasks``
tasks drawn from the seed, ``episodes`` episodes each, greedy collector.

The collector is a checkpoint's φ played directly, without adaptation (``--checkpoint``), or a
built-in baseline (``[study] collector``): ``straight`` flies straight at the final area and
avoids nothing (its collision rate is the traffic's exposure), ``random`` turns at random.

Every rate is a fraction of episodes; a cell's mean and 95 % CI are over its tasks × seeds
(per-task means as the samples, Student's t).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.protocol import Policy
from uavswarm.config import ConfigError, WorldConfig
from uavswarm.tasks import TaskSampler

from .evaluation import load_for, markdown_table, plus_minus, text_table, write_csv
from .runfolder import check_outputs
from .scenario import Scenario, StudyConfig, dump_toml

FACTORS = ("intruders", "intruder_step", "sensing_range", "collision_check", "intruder_policy")
METRICS = ("collision_rate", "success_rate", "data_collected", "lost_rate", "deadline_rate",
           "reward")
COLUMNS = ("factor", "value", "n", *[m + s for m in METRICS for s in ("", "_ci")])
PER_TASK = {"collision_rate": "cause_collision", "success_rate": "success_rate",
            "data_collected": "data_collected", "lost_rate": "cause_lost",
            "deadline_rate": "cause_deadline", "reward": "reward"}
"""Each study metric and the ``Rollout.per_task`` metric it is."""
BASELINE_TEXT = {"straight": "built-in baseline 'straight': turns towards the final area, "
                             "avoids nothing",
                 "random": "built-in baseline 'random': a uniform turn every slot"}
MD_COLUMNS = ("factor", "value", "n", "collision (%)", "success (%)", "data collected",
              "lost (%)", "reward")


@dataclass
class Players:
    """Who plays in the study: the collector, its world, a line describing it, and the
    learned intruder policy (None without one)."""

    world: WorldConfig
    collector: Policy
    who: str
    learned: Policy | None = None


def run_study(scn: Scenario, out: Path, *, checkpoint: str | None = None,
              intruder_checkpoint: str | None = None, seeds: list[int] | None = None,
              progress: bool = False, log=print) -> list[dict[str, Any]]:
    """Run the sweep; writes ``study.csv``, ``study.md`` and ``study.png`` into ``out``."""
    from . import plots
    check_outputs(out, ("study.csv", "study.md", "study.png"),
                  inputs=[checkpoint, intruder_checkpoint])
    t0 = time.perf_counter()
    st = scn.study
    seeds = list(st.seeds) if seeds is None else seeds
    players = _players(scn, checkpoint, intruder_checkpoint or st.intruder_checkpoint or None)
    notes = []
    if "learned" in st.intruder_policy and players.learned is None:
        notes.append("intruder_policy 'learned' skipped: no --intruder-checkpoint given")
    rows = _sweep(st, players, seeds, progress)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "study.csv", rows, COLUMNS)
    kind = "checkpoint" if checkpoint else st.collector
    plots.study_figure(rows, out / "study.png",
                       title=f"collision study on {scn.name!r} ({kind} collector)")
    md_rows = [_markdown_row(r) for r in rows]
    (out / "study.md").write_text(_markdown(scn, players, seeds, notes, md_rows,
                                            time.perf_counter() - t0))
    for n in notes:
        log(f"note: {n}")
    log(f"collector: {players.who}")
    log(text_table(md_rows, MD_COLUMNS))
    log(f"wrote {out / 'study.csv'}, {out / 'study.md'}, {out / 'study.png'}")
    return rows


def _players(scn: Scenario, checkpoint: str | None, icp: str | None) -> Players:
    """The collector (a checkpoint's φ played greedily, or the built-in baseline) and the
    learned intruder policy of ``icp`` (sampled), refused unless it fits the world."""
    from agents.baselines import baseline_collector
    from agents.policy import PolicySpec, TorchPolicy
    if checkpoint:
        ld = load_for(checkpoint, scn)
        players = Players(ld.cfg, TorchPolicy(ld.phi, ld.spec, greedy=True),
                          f"checkpoint {checkpoint} ({ld.label}), φ played directly (no "
                          "adaptation), greedy")
    else:
        collector = scn.study.collector
        players = Players(scn.world, baseline_collector(collector, scn.world),
                          BASELINE_TEXT[collector])
    if icp:
        from agents.checkpoint import CheckpointError, load_checkpoint, policy_from_checkpoint
        load_checkpoint(icp)  # a missing or corrupt file keeps its own error
        try:
            players.learned = policy_from_checkpoint(
                icp, greedy=False, expect_layout=PolicySpec.for_intruder(players.world))
        except CheckpointError as e:
            raise ConfigError(f"{icp} is not an intruder policy for this world: {e}") from None
    return players


def _sweep(st: StudyConfig, players: Players, seeds: list[int],
           progress: bool) -> list[dict[str, Any]]:
    """One row per (factor, value): the factor set in the base world (or the intruders'
    policy chosen), played over every seed; cells with the same world and intruder policy
    are played once."""
    from tqdm import tqdm
    cells = [(f, v) for f in FACTORS for v in getattr(st, f)
             if not (f == "intruder_policy" and v == "learned" and players.learned is None)]
    cache: dict[tuple, dict] = {}
    rows = []
    for f, v in tqdm(cells, desc="study", unit="cell", leave=False, disable=not progress):
        cfg = players.world if f == "intruder_policy" else players.world.replace(**{f: v})
        policy = v if f == "intruder_policy" else "random_walk"
        key = (repr(sorted(cfg.to_dict().items())), policy)
        if key not in cache:
            cache[key] = _cell(cfg, st, players, policy, seeds)
        rows.append({"factor": f, "value": v, **cache[key]})
    return rows


def _cell(cfg: WorldConfig, st: StudyConfig, players: Players, policy: str,
          seeds: list[int]) -> dict[str, float]:
    """Every seed's ``st.tasks`` tasks × ``st.episodes`` episodes in world ``cfg`` with the
    intruders' ``policy``; the mean and 95 % CI of each metric over the per-task means."""
    from agents.adapt import ci95
    from agents.baselines import Pursuer
    from agents.rollout import rollout
    intruders = {"random_walk": None, "pursuer": Pursuer(cfg), "learned": players.learned}[policy]
    per_task: dict[str, list[float]] = {m: [] for m in METRICS}
    for s in seeds:
        tasks = TaskSampler(cfg).sample(st.tasks, seed=s)
        res = rollout(cfg, tasks, players.collector, st.episodes, np.random.default_rng([s, 1]),
                      intruders=intruders).per_task()
        for m, key in PER_TASK.items():
            per_task[m] += list(res[key])
    cell: dict[str, float] = {"n": len(per_task["reward"])}
    for m, vals in per_task.items():
        cell[m] = float(np.mean(vals))
        cell[m + "_ci"] = ci95(np.asarray(vals))
    return cell


def _pm(r: dict, m: str, pct: bool = False) -> str:
    """``mean ± ci`` of metric ``m`` of a study row (in % with ``pct``)."""
    return plus_minus(r[m], r[m + "_ci"], 100.0 if pct else 1.0, 1 if pct else 2)


def _markdown_row(r: dict) -> dict[str, Any]:
    return {"factor": r["factor"], "value": r["value"], "n": r["n"],
            "collision (%)": _pm(r, "collision_rate", True),
            "success (%)": _pm(r, "success_rate", True),
            "data collected": _pm(r, "data_collected"),
            "lost (%)": _pm(r, "lost_rate", True), "reward": _pm(r, "reward")}


def _markdown(scn: Scenario, players: Players, seeds: list[int], notes: list[str],
              md_rows: list[dict], seconds: float) -> str:
    """``study.md``: what was played, the table, the figure, the wall time, the scenario."""
    st = scn.study
    base_keys = {k: getattr(players.world, k) for k in FACTORS[:-1]}
    text = [f"# Collision study: {scn.name}", "",
            f"- collector: {players.who}",
            f"- base world: {base_keys}, intruders walk randomly unless the factor is "
            "intruder_policy",
            f"- each cell: seeds {seeds} x {st.tasks} tasks (drawn from the seed) x "
            f"{st.episodes} episodes; n = tasks x seeds; ± is the 95% CI over them "
            "(Student's t)",
            *[f"- note: {n}" for n in notes], "",
            markdown_table(md_rows, MD_COLUMNS), "", "![study](study.png)", "",
            f"Wall time: {seconds:.1f} s.", "",
            "Scenario:", "", "```toml", dump_toml(scn.to_dict()).rstrip(), "```", ""]
    return "\n".join(text)

"""The multi-agent collision study behind ``uavswarm study``.

One factor at a time is swept around the scenario's world — the number of intruders, their
step, the sensing range, the collision check (``swept``/``endpoint``) and the intruders'
policy (the paper's random walk, the scripted :class:`~scenarios.play.Pursuer`, or a learned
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
from pathlib import Path
from typing import Any

import numpy as np

from uavswarm.config import ConfigError
from uavswarm.tasks import TaskSampler

from .evaluation import load_for, markdown_table, write_csv
from .play import Pursuer, baseline_collector, play
from .runfolder import check_outputs
from .scenario import Scenario, dump_toml

FACTORS = ("intruders", "intruder_step", "sensing_range", "collision_check", "intruder_policy")
METRICS = ("collision_rate", "success_rate", "data_collected", "lost_rate", "deadline_rate",
           "reward")
COLUMNS = ("factor", "value", "n", *[m + s for m in METRICS for s in ("", "_ci")])


def run_study(scn: Scenario, out: Path, *, checkpoint: str | None = None,
              intruder_checkpoint: str | None = None, seeds: list[int] | None = None,
              progress: bool = False, log=print) -> list[dict[str, Any]]:
    """Run the sweep; writes ``study.csv``, ``study.md`` and ``study.png`` into ``out``."""
    from agents.adapt import ci95
    from agents.policy import PolicySpec, TorchPolicy

    from . import plots
    check_outputs(out, ("study.csv", "study.md", "study.png"),
                  inputs=[checkpoint, intruder_checkpoint])
    t0 = time.perf_counter()
    st = scn.study
    seeds = list(st.seeds) if seeds is None else seeds
    if checkpoint:
        ld = load_for(checkpoint, scn)
        base = ld.cfg
        collector = TorchPolicy(ld.phi, ld.spec, greedy=True)
        who = f"checkpoint {checkpoint} ({ld.label}), φ played directly (no adaptation), greedy"
    else:
        base = scn.world
        collector = baseline_collector(st.collector, base)
        who = {"straight": "built-in baseline 'straight': turns towards the final area, "
                           "avoids nothing",
               "random": "built-in baseline 'random': a uniform turn every slot"}[st.collector]
    icp = intruder_checkpoint or st.intruder_checkpoint or None
    learned = None
    if icp:
        from agents.checkpoint import CheckpointError, load_checkpoint, policy_from_checkpoint
        load_checkpoint(icp)  # a missing or corrupt file keeps its own error
        try:
            learned = policy_from_checkpoint(icp, greedy=False,
                                             expect_layout=PolicySpec.for_intruder(base))
        except CheckpointError as e:
            raise ConfigError(f"{icp} is not an intruder policy for this world: {e}") from None
    policies = {"random_walk": None, "pursuer": "pursuer", "learned": learned}
    notes = []
    if "learned" in st.intruder_policy and learned is None:
        notes.append("intruder_policy 'learned' skipped: no --intruder-checkpoint given")
    cells: list[tuple[str, Any]] = []
    for f in FACTORS:
        for v in getattr(st, f):
            if f == "intruder_policy" and v == "learned" and learned is None:
                continue
            cells.append((f, v))
    cache: dict[tuple, dict] = {}
    rows = []
    from tqdm import tqdm
    for f, v in tqdm(cells, desc="study", unit="cell", leave=False, disable=not progress):
        cfg = base if f == "intruder_policy" else base.replace(**{f: v})
        ipol_name = v if f == "intruder_policy" else "random_walk"
        key = (repr(sorted(cfg.to_dict().items())), ipol_name)
        if key not in cache:
            per_task = {m: [] for m in METRICS}
            for s in seeds:
                tasks = TaskSampler(cfg).sample(st.tasks, seed=s)
                ipol = policies[ipol_name]
                intr = Pursuer(cfg) if ipol == "pursuer" else ipol
                res = play(cfg, tasks, collector, st.episodes, np.random.default_rng([s, 1]),
                           intruders=intr)
                per_task["collision_rate"] += list(res.cause_rate("collision"))
                per_task["lost_rate"] += list(res.cause_rate("lost"))
                per_task["deadline_rate"] += list(res.cause_rate("deadline"))
                per_task["success_rate"] += list(res.success.mean(1))
                per_task["data_collected"] += list(res.data_collected.mean(1))
                per_task["reward"] += list(res.episode_return.mean(1))
            cell = {"n": len(per_task["reward"])}
            for m, vals in per_task.items():
                cell[m] = float(np.mean(vals))
                cell[m + "_ci"] = ci95(np.asarray(vals))
            cache[key] = cell
        rows.append({"factor": f, "value": v, **cache[key]})
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "study.csv", rows, COLUMNS)
    kind = "checkpoint" if checkpoint else st.collector
    plots.study_figure(rows, out / "study.png",
                       title=f"collision study on {scn.name!r} ({kind} collector)")

    def pm(r, m, pct=False):
        v, ci = r[m], r[m + "_ci"]
        s = 100.0 if pct else 1.0
        d = 1 if pct else 2
        ci_s = "" if not np.isfinite(ci) else f" ± {ci * s:.{d}f}"
        return f"{v * s:.{d}f}{ci_s}"

    md_rows = [{"factor": r["factor"], "value": r["value"], "n": r["n"],
                "collision (%)": pm(r, "collision_rate", True),
                "success (%)": pm(r, "success_rate", True),
                "data collected": pm(r, "data_collected"),
                "lost (%)": pm(r, "lost_rate", True), "reward": pm(r, "reward")}
               for r in rows]
    cols = ["factor", "value", "n", "collision (%)", "success (%)", "data collected",
            "lost (%)", "reward"]
    base_keys = {k: getattr(base, k) for k in FACTORS[:-1]}
    text = [f"# Collision study: {scn.name}", "",
            f"- collector: {who}",
            f"- base world: {base_keys}, intruders walk randomly unless the factor is "
            "intruder_policy",
            f"- each cell: seeds {seeds} x {st.tasks} tasks (drawn from the seed) x "
            f"{st.episodes} episodes; n = tasks x seeds; ± is the 95% CI over them "
            "(Student's t)",
            *[f"- note: {n}" for n in notes], "",
            markdown_table(md_rows, cols), "", "![study](study.png)", "",
            f"Wall time: {time.perf_counter() - t0:.1f} s.", "",
            "Scenario:", "", "```toml", dump_toml(scn.to_dict()).rstrip(), "```", ""]
    (out / "study.md").write_text("\n".join(text))
    for n in notes:
        log(f"note: {n}")
    log(f"collector: {who}")
    from .evaluation import text_table
    log(text_table(md_rows, cols))
    log(f"wrote {out / 'study.csv'}, {out / 'study.md'}, {out / 'study.png'}")
    return rows

"""``uavswarm reproduce`` for a scenario whose ``[agents]`` table names ``opponents``
(``pursuing_intruders_meta``): intruders that meta-learn an initialisation adapting to a new
collector policy, and the study table of a fixed, held-out collector against them.

1. **Training.** The intruder group(s) of ``[agents]`` (fomaml, maml or reptile) meta-learn
   against the ``opponents`` pool (``agents.learners.intruders.IntruderMeta``): every task of
   a meta-iteration is a GN layout of the training set flown by one opponent drawn from the
   pool; ``[train]`` gives K (``meta_batch``), I, E, the learning rates and ``iterations``;
   ``[train.loss]`` the intruders' loss.  The result is ``DIR/intruders.pt``: an
   ``agents.checkpoint`` file of the first intruder group's φ with the learner's state.  A
   run that finds one there trained with the same scenario and ``[train]`` settings reuses
   it; anything else is trained afresh.
2. **The study table.** On the scenario's ``n_eval`` unseen tasks, every held-out collector of
   ``test_opponents`` (none of them in the pool) flies ``[eval] eval_episodes`` episodes per
   task against four kinds of intruders, all else equal (the same tasks, the same seed, hence
   the same intruder starts): the paper's random walk, the scripted ``Pursuer`` (heads for the
   nearest UAV it senses), the learned φ played as it is (sampled), and φ adapted to that
   collector (``agents.learners.intruders.adapt_intruders``: ``[eval] updates`` Adam(``[eval]
   lr``) updates of ``[eval] episodes`` episodes per task, from the intruders' own rows only).
   Every rate is a fraction of the collector's episodes; mean and 95 % CI over the tasks'
   means (Student's t); the paired difference adapted − φ over the tasks, with its 95 % CI.

Written: ``report.md``, ``table.csv`` (one row per held-out collector and intruder kind),
``curve.csv`` (the collision rate during each adaptation update), ``metrics.csv`` (one row
per meta-iteration) and ``intruders.pt``, which ``uavswarm study pursuing_intruders
--intruder-checkpoint DIR/intruders.pt`` plays as its ``learned`` intruders.
"""

from __future__ import annotations

import datetime
import json
import shlex
import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from agents.baselines import Pursuer, baseline_collector
from agents.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from agents.learners.intruders import IntruderMeta, adapt_intruders
from agents.policy import TorchPolicy
from agents.rollout import rollout
from uavswarm.config import ConfigError, plain
from uavswarm.core import Core

from .checkpoints import load_for
from .report import markdown_table, mean_ci, plus_minus, write_csv
from .runfolder import check_outputs, ensure_folder, write_text
from .scenario import Scenario, dump_toml
from .sections import parse_opponents
from .study import per_encounter

INTRUDER_FILE = "intruders.pt"
FILES = ("report.md", "table.csv", "curve.csv", "metrics.csv", INTRUDER_FILE)
REPO_ROOT = Path(__file__).resolve().parents[1]
"""Where an opponent's relative checkpoint path is looked up when the working folder lacks it."""
KINDS = ("random walk", "pursuer (scripted)", "learned φ (no update)", "adapted")
METRICS = {"collision_rate": "cause_collision", "success_rate": "success_rate",
           "data_collected": "data_collected", "encounters": "encounters"}
"""Each column of the table and the ``Rollout.per_task`` metric it is."""
COLUMNS = ("collector", "intruders", "n_tasks", "episodes",
           *[m + s for m in METRICS for s in ("", "_ci")], "collisions_per_encounter",
           "collisions_per_encounter_ci", "updates")


def opponent_path(entry: str) -> Path:
    """A checkpoint entry of ``opponents``: absolute, else from the working folder, else from
    the repository root; a missing file is an error naming the entry."""
    p = Path(entry)
    for cand in ([p] if p.is_absolute() else [p, REPO_ROOT / p]):
        if cand.is_file():
            return cand
    raise ConfigError(f"opponent {entry!r}: no checkpoint there (looked in the working folder "
                      f"and in {REPO_ROOT})")


def opponent_label(entry: str) -> str:
    """A short name: a built-in collector's own, a checkpoint's two parent folders
    (``docs/results/paper_adapt/fomaml/checkpoint.pt`` → ``paper_adapt/fomaml``)."""
    if not entry.endswith(".pt"):
        return entry
    p = Path(entry)
    return "/".join(p.parts[-3:-1]) if p.name == "checkpoint.pt" else p.stem


def opponents(entries: tuple[str, ...], scn: Scenario) -> dict[str, Any]:
    """``{label: MakeCollector}`` of ``entries``: a built-in collector, or a collector
    checkpoint's φ played greedily (refused unless it reads this world's observation as it
    is: no cluster centre, one collector policy)."""
    out: dict[str, Any] = {}
    for e in entries:
        if not e.endswith(".pt"):
            out[opponent_label(e)] = partial(baseline_collector, e)
            continue
        ld = load_for(opponent_path(e), scn)
        if ld.cfg.knows_center != scn.world.knows_center or ld.agents is not None:
            raise ConfigError(f"opponent {e!r} reads another observation than this world's "
                              "(the cluster centre, or per-agent groups): the opponents share "
                              "one world")
        pol = TorchPolicy(ld.phi, ld.spec, greedy=True)
        out[opponent_label(e)] = lambda cfg, core, pol=pol: pol
    if len(out) != len(entries):
        raise ConfigError(f"opponents {list(entries)} give the same name twice: "
                          f"{list(out)}")
    return out


def train_meta_intruders(scn: Scenario, out: Path, seed: int | None, progress: bool, log
                    ) -> tuple[Any, list[dict], float]:
    """Step 1 of the module docstring: the trained ``IntruderMeta`` (reused from
    ``out/intruders.pt`` when it is this run's, finished), its metric rows (empty when
    reused) and the seconds spent."""
    t0 = time.perf_counter()
    pool, _ = parse_opponents(scn.agents)
    tc = scn.train_config("agents", seed=seed)
    learner = IntruderMeta(scn.world, scn.task_set("train"), tc, groups=scn.agent_groups(),
                           opponents=opponents(pool, scn))
    path = out / INTRUDER_FILE
    run = json.dumps(plain({"scenario": scn.to_dict(), "train": tc.to_dict()}, json=True),
                     sort_keys=True)  # what the checkpoint must have been trained with
    if path.is_file():
        try:  # another observation layout (e.g. --set world.sensed_frame=...) is refused here
            ck = load_checkpoint(path, learner.spec)
        except CheckpointError as e:
            log(f"not reusing {path}: {e}; training afresh")
            ck = None
        if ck is not None and ck.meta.get("run") == run:
            learner.load_state_dict(ck.learner_state)
            log(f"reusing {path} ({learner.iteration} meta-iterations)")
            return learner, [], 0.0
    rows = []
    for _ in tqdm(range(scn.run.iterations), desc="meta-intruders", unit="it",
                  disable=not progress):
        rows.append(learner.step())
    save_checkpoint(path, spec=learner.spec, cfg=learner.cfg, params=learner.phi,
                    learner_state=learner.state_dict(), scenario=scn.to_dict(),
                    meta={"algo": f"intruders {learner.groups[0].algo}",
                          "iteration": learner.iteration, "role": "intruder",
                          "opponents": learner.opponents, "run": run})
    return learner, rows, time.perf_counter() - t0


def measure(scn: Scenario, tasks: list, make, *, seed: int, intruder_policies=None,
            intruder_params=None) -> dict[str, np.ndarray]:
    """``[eval] eval_episodes`` episodes per task of the collector ``make`` against the given
    intruder policies or parameters (the random walk by default): ``Rollout.per_task`` metrics, and
    ``collisions_per_encounter``."""
    E = scn.eval.eval_episodes
    core = Core(scn.world, len(tasks) * E)
    res = rollout(scn.world, tasks, make(scn.world, core), E, np.random.default_rng([seed, 1]),
                  intruder_policies=intruder_policies, intruder_params=intruder_params,
                  core=core).per_task()
    res["collisions_per_encounter"] = per_encounter(res)
    return res


def study_rows(name: str, per: dict[str, dict], n_tasks: int, ev) -> list[dict]:
    """The study table's rows of collector ``name``: one per intruder kind of ``per`` (its
    ``measure`` results), each metric's mean and 95 % interval over the tasks."""
    rows = []
    for k, res in per.items():
        row = {"collector": name, "intruders": k, "n_tasks": n_tasks,
               "episodes": ev.eval_episodes, "updates": ev.updates if k == KINDS[3] else 0}
        for m, key in (*METRICS.items(), ("collisions_per_encounter",) * 2):
            row[m], row[m + "_ci"] = mean_ci(list(res[key]))
        rows.append(row)
    return rows


def study_table(scn: Scenario, learner, log) -> tuple[list[dict], list[dict], dict]:
    """Step 2 of the module docstring: the table's rows, the adaptation curves' rows and
    ``{collector: {"adapted − φ": (mean, ci), "φ − random walk": (mean, ci)}}``, the paired
    differences of the collision rate over the tasks."""
    _, held = parse_opponents(scn.agents)
    ev, phi = scn.eval, learner.intruder_params()
    tasks = scn.task_set("eval")
    rows, curve, gain = [], [], {}
    for name, make in opponents(held, scn).items():
        theta, c = adapt_intruders(scn.world, tasks, phi, make, updates=ev.updates,
                                   episodes=ev.episodes, lr=ev.lr, seed=ev.seed,
                                   loss_cfg=scn.loss_config())
        curve += [{"collector": name, "update": u, "collision_rate": float(c[u].mean()),
                   "collision_rate_ci": mean_ci(list(c[u]))[1]} for u in range(len(c))]
        played = {KINDS[0]: {}, KINDS[1]: {"intruder_policies": Pursuer(scn.world)},
                  KINDS[2]: {"intruder_params": phi},
                  KINDS[3]: {"intruder_params": theta}}
        per = {k: measure(scn, tasks, make, seed=ev.seed, **kw) for k, kw in played.items()}
        rows += study_rows(name, per, len(tasks), ev)
        hit = {k: per[k]["cause_collision"] for k in KINDS}
        gain[name] = {"adapted − φ": mean_ci(list(hit[KINDS[3]] - hit[KINDS[2]])),
                      "φ − random walk": mean_ci(list(hit[KINDS[2]] - hit[KINDS[0]]))}
        log(f"{name}: " + ", ".join(f"{k} {100 * r['collision_rate']:.1f} %"
                                    for k, r in zip(per, rows[-4:])))
    return rows, curve, gain


def reproduce_intruder_meta(scn: Scenario, out: Path, *, seed: int | None = None,
                            progress: bool = True, argv: list[str] | None = None,
                            log=print) -> dict:
    """Train the intruders and write the study table into ``out`` (module docstring)."""
    t_all = time.perf_counter()
    check_outputs(out, FILES)
    ensure_folder(out)
    learner, metrics, t_train = train_meta_intruders(scn, out, seed, progress, log)
    t0 = time.perf_counter()
    rows, curve, gain = study_table(scn, learner, log)
    timings = {"training": t_train, "study table": time.perf_counter() - t0,
               "total": time.perf_counter() - t_all}
    write_csv(out / "table.csv", rows, COLUMNS)
    write_csv(out / "curve.csv", curve, ("collector", "update", "collision_rate",
                                         "collision_rate_ci"))
    if metrics:
        write_csv(out / "metrics.csv", metrics, sorted({k for r in metrics for k in r}))
    write_text(out / "report.md", report_markdown(scn, learner, rows, curve, gain, timings,
                                                   argv))
    log(f"wall time {timings['total']:.1f} s; wrote {out / 'report.md'}, {out / 'table.csv'}, "
        f"{out / INTRUDER_FILE}")
    return {"table": rows, "curve": curve, "gain": gain, "timings": timings}


def report_markdown(scn: Scenario, learner, rows: list[dict], curve: list[dict],
                    gain: dict, timings: dict, argv: list[str] | None) -> str:
    tc, ev = learner.tc, scn.eval
    cmd = "uavswarm " + " ".join(shlex.quote(a) for a in argv) if argv else "(library call)"
    now = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    g = learner.groups[0]
    step = tc.reptile_lr if g.algo == "reptile" else tc.meta_lr
    md = [{"collector": r["collector"], "intruders": r["intruders"],
           "collision (%)": plus_minus(r["collision_rate"], r["collision_rate_ci"], 100, 1),
           "collisions per encounter (%)": plus_minus(r["collisions_per_encounter"],
                                                      r["collisions_per_encounter_ci"], 100, 1),
           "encounters": plus_minus(r["encounters"], r["encounters_ci"]),
           "success (%)": plus_minus(r["success_rate"], r["success_rate_ci"], 100, 1),
           "data": plus_minus(r["data_collected"], r["data_collected_ci"])} for r in rows]
    lines = [f"# Intruders that meta-learn: scenario `{scn.name}`", "", scn.description, "",
             f"- command: `{cmd}`", f"- preset: `{scn.preset or 'none (the scenario sizes)'}`",
             f"- date: {now}", f"- wall time: {timings['total']:.1f} s (training "
             f"{timings['training']:.1f} s, study table {timings['study table']:.1f} s)", "",
             "## Training", "",
             f"Intruder group `{g.name}` (intruders {list(g.indices)}) learns with **{g.algo}**: "
             f"{scn.run.iterations} meta-iterations of K = {tc.meta_batch} tasks, each a "
             f"training GN layout flown by one collector drawn from the pool "
             f"{learner.opponents}; I = {tc.inner_updates}, E = {tc.episodes} episodes, "
             f"α = {tc.inner_lr:g}, meta step {step:g} ({tc.meta_optimizer}); the "
             "intruders' reward is "
             f"'{scn.world.intruder_reward}' (+{-scn.world.collision_penalty:g} for hitting a "
             "collector), their loss their own rows only.", "",
             "## Study table", "",
             f"{rows[0]['n_tasks']} unseen tasks × {ev.eval_episodes} episodes of each held-out "
             f"collector (none of them in the pool), the same tasks and seed ({ev.seed}) for "
             f"every row. *adapted*: φ after {ev.updates} Adam updates (lr {ev.lr:g}) of "
             f"{ev.episodes} episodes per task against that collector, from the intruders' own "
             "experience. Learned intruders sample their actions. Mean ± 95 % CI over the "
             "tasks (Student's t).", "",
             markdown_table(md, list(md[0])), ""]
    lines.append("Paired differences of the collision rate over the same tasks (points, "
                 "mean ± 95 % CI):")
    lines.append("")
    for name, diffs in gain.items():
        lines.append(f"- {name}: " + "; ".join(f"{d} {plus_minus(m, ci, 100, 1)}"
                                               for d, (m, ci) in diffs.items()))
    lines += ["", "Collision rate of the collector during the adaptation updates (mean over "
              "tasks):", "",
              markdown_table([{"collector": c["collector"], "update": c["update"],
                               "collision (%)": plus_minus(c["collision_rate"],
                                                           c["collision_rate_ci"], 100, 1)}
                              for c in curve], ["collector", "update", "collision (%)"]), "",
              "Play the learned intruders in the collision study:", "",
              "```", "uavswarm study pursuing_intruders --intruder-checkpoint "
              "<this folder>/intruders.pt", "```", "",
              "## Settings", "", "```toml", dump_toml(scn.to_dict()).rstrip(), "```", ""]
    return "\n".join(lines)

"""``uavswarm reproduce`` for a scenario with an ``[adversary]`` table (``pursuing_adversary``):
adversarial intruders trained against a pool of collectors, and the study table of the
held-out collectors against them.

1. **The pools.** ``[agents] opponents`` is the training pool (built-in collectors and collector
   checkpoints), ``test_opponents`` the held-out collectors.  A held-out collector is never in
   the training pool: an entry of both lists that names the same built-in collector, the same
   file or a checkpoint with the same parameters (a copy under another path) is refused before
   anything runs, and so is a league whose exploiter starts from a held-out collector.
2. **Training** (``agents.learners.adversary.Adversaries``): the ``[agents]`` intruder groups
   meta-learn against the pool with the ``[adversary]`` shaping, critic, speed curriculum and
   league; ``[train]`` gives K, I, E, the learning rates and ``iterations``.  The state is
   written to ``DIR/intruders.pt`` every ``checkpoint_every`` iterations and at the end
   (atomically; Ctrl-C or SIGTERM saves the last completed iteration and stops), and a run
   that finds one there made with the same scenario, settings and seed continues from it
   (bit-exact: iteration n draws from ``(seed, n)``); one made otherwise is trained afresh.
3. **The study table.** On the scenario's ``n_eval`` unseen tasks every held-out collector
   flies ``[eval] eval_episodes`` episodes per task against the random walk, the scripted
   ``Pursuer``, the learned φ (sampled, no update) and φ adapted to it
   (``adapt_adversaries``: ``[eval] updates`` Adam(``[eval] lr``) updates of ``[eval]
   episodes`` episodes per task with the training signal, the trained critic fixed), all on the
   same tasks and seed.  Means ± 95 % CI over the tasks; paired differences over the tasks
   (the goals of the report: φ against 2× and 3× the random walk's rate and against the
   pursuer, adapted against φ).

Written: ``report.md``, ``table.csv``, ``diffs.csv`` (the paired differences), ``curve.csv``
(the collision rate during each adaptation update), ``metrics.jsonl``/``metrics.csv`` (one row
per iteration), ``timings.json`` (the clock readings, apart: the files above are the same bytes
in identical runs), ``training.png`` (the training collision rate, all tasks and per pool
member) and ``intruders.pt`` (plays in ``uavswarm study … --intruder-policy``).  With ``[adversary]
seeds`` and no ``--seed``, every seed goes to ``OUT/seed<S>/`` and ``OUT`` gets the summary
across them: ``report.md`` (the held-out collectors' collision rates, mean ± 95 % CI over the
seeds, and every goal seed by seed), ``seeds.csv`` and ``adversary.png``.
"""

from __future__ import annotations

import copy
import datetime
import hashlib
import json
import shlex
import signal
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from agents.adapt import ci95
from agents.baselines import Pursuer
from agents.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from agents.learners.adversary import Adversaries, adapt_adversaries
from uavswarm.config import ConfigError, plain

from . import plots
from .checkpoints import load_for
from .report import markdown_table, mean_ci, plus_minus, write_csv
from .reproduce_intruder_meta import (
    KINDS,
    METRICS,
    measure,
    opponent_path,
    opponents,
    study_rows,
)
from .runfolder import check_outputs, ensure_folder, replacing, write_text
from .scenario import Scenario, dump_toml
from .sections import parse_opponents
from .train import CLOCK_KEYS, TIMINGS, Timings, TrainingInterrupted

INTRUDER_FILE = "intruders.pt"
FILES = ("report.md", "table.csv", "diffs.csv", "curve.csv", "metrics.csv", "metrics.jsonl",
         "training.png", TIMINGS, INTRUDER_FILE)
SUMMARY_FILES = ("report.md", "seeds.csv", "adversary.png")
COLUMNS = ("collector", "intruders", "n_tasks", "episodes",
           *[m + s for m in METRICS for s in ("", "_ci")], "collisions_per_encounter",
           "collisions_per_encounter_ci", "updates")
DIFFS = {"φ − random walk": (KINDS[2], KINDS[0], 1.0),
         "φ − 2 × random walk": (KINDS[2], KINDS[0], 2.0),
         "φ − 3 × random walk": (KINDS[2], KINDS[0], 3.0),
         "φ − pursuer": (KINDS[2], KINDS[1], 1.0),
         "adapted − φ": (KINDS[3], KINDS[2], 1.0),
         "adapted − random walk": (KINDS[3], KINDS[0], 1.0),
         "adapted − 2 × random walk": (KINDS[3], KINDS[0], 2.0),
         "adapted − 3 × random walk": (KINDS[3], KINDS[0], 3.0),
         "adapted − pursuer": (KINDS[3], KINDS[1], 1.0)}
"""Each paired difference of the collision rate: ``a − f·b`` per task."""


# ------------------------------------------------------------------------------ the pools
def fingerprint(entry: str) -> str:
    """What a pool entry plays: ``builtin:<name>`` for a built-in collector, the SHA-256 of a
    checkpoint's parameters (names, shapes and bytes, in name order) for a ``.pt`` file, so
    that a copy of a checkpoint under another path has the same fingerprint."""
    if not entry.endswith(".pt"):
        return f"builtin:{entry}"
    ck = load_checkpoint(opponent_path(entry))
    h = hashlib.sha256()
    for name in sorted(ck.params):
        v = ck.params[name].detach().contiguous().cpu()
        h.update(f"{name}{tuple(v.shape)}{v.dtype}".encode())
        h.update(v.numpy().tobytes())
    return "sha256:" + h.hexdigest()


def check_pools(scn: Scenario) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(pool, held out)`` of ``[agents]``, refused with one line when a held-out collector is
    in the pool under any name (module docstring, 1.) or the league's exploiter is not a
    checkpoint of the pool."""
    pool, held = parse_opponents(scn.agents)
    if not pool:
        raise ConfigError(f"scenario {scn.name!r}: [adversary] needs [agents] opponents and "
                          "test_opponents")
    prints = {e: fingerprint(e) for e in (*pool, *held)}
    for h in held:
        same = [p for p in pool if prints[p] == prints[h]]
        if same:
            what = "parameters" if h.endswith(".pt") else "collector"
            raise ConfigError(f"held-out collector {h!r} is in the training pool as "
                              f"{same[0]!r} (the same {what}): a held-out collector must be "
                              "unseen in training")
    adv = scn.adversary_config()
    if adv.league_every:
        if adv.exploiter not in pool or not adv.exploiter.endswith(".pt"):
            raise ConfigError(f"[adversary] exploiter = {adv.exploiter!r}: the exploiter starts "
                              "from a collector checkpoint of [agents] opponents")
    return pool, held


def _exploiter_start(scn: Scenario, entry: str):
    """``(params, spec)`` of the pool checkpoint the league's exploiter starts from."""
    ld = load_for(opponent_path(entry), scn)
    return ld.phi, ld.spec


# ------------------------------------------------------------------------------ training
def build(scn: Scenario, seed: int | None):
    """The ``Adversaries`` learner of the scenario (fresh)."""
    pool, _ = check_pools(scn)
    adv = scn.adversary_config()
    tc = scn.train_config("agents", seed=seed)
    return Adversaries(scn.world, scn.task_set("train"), tc, groups=scn.agent_groups(),
                       opponents=opponents(pool, scn), adversary=adv,
                       exploiter=_exploiter_start(scn, adv.exploiter) if adv.league_every
                       else None)


def run_signature(scn: Scenario, learner) -> str:
    """What a checkpoint must have been trained with to be continued: the scenario's tables
    that training reads (``[world]``, ``[tasks]``, ``[train]`` but ``iterations``, so that a
    longer run continues a shorter one, ``[agents]`` but ``test_opponents``, ``[adversary]``
    but ``seeds``; not ``[eval]`` nor the held-out collectors, which only the study table
    reads) and the learner's settings (its seed among them)."""
    doc = {k: v for k, v in scn.to_dict().items() if k in ("world", "tasks", "train", "agents")}
    doc["train"] = {k: v for k, v in doc["train"].items() if k != "iterations"}
    doc["agents"] = {k: v for k, v in doc["agents"].items() if k != "test_opponents"}
    adv = scn.adversary_config().to_dict()  # parsed: a default written out is the same
    doc["adversary"] = {k: v for k, v in adv.items() if k != "seeds"}
    return json.dumps(plain({"scenario": doc, "train": learner.tc.to_dict()}, json=True),
                      sort_keys=True)


@contextmanager
def _signals_stop():
    """SIGINT and SIGTERM raise ``KeyboardInterrupt`` in the main thread while inside (the
    loop then saves the last completed iteration); yields a list that holds the signal."""
    got: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield got
        return

    def stop(signum, frame):
        got.append(signum)
        raise KeyboardInterrupt

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield got
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _save(path: Path, learner, scn: Scenario, run: str, timings: Timings, seconds: float
          ) -> None:
    """The checkpoint, then the clock readings up to its iteration (``timings.json``)."""
    g = learner.groups[0]
    save_checkpoint(path, spec=learner.spec, cfg=learner.cfg, params=learner.phi,
                    learner_state=learner.state_dict(), scenario=scn.to_dict(),
                    meta={"algo": f"adversary {g.algo}", "iteration": learner.iteration,
                          "role": "intruder", "opponents": list(learner.fixed), "run": run})
    timings.rows = [r for r in timings.rows if r["iteration"] <= learner.iteration]
    timings.save(seconds)


def _read_rows(path: Path, upto: int) -> list[dict]:
    rows = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue  # a torn last line of a killed writer
            if r.get("iteration", 0) <= upto:
                rows.append(r)
    return rows


def train_adversaries(scn: Scenario, out: Path, seed: int | None, progress: bool, log
                      ) -> tuple[Any, list[dict], float]:
    """Step 2 of the module docstring: the trained learner (continued from ``out/intruders.pt``
    when it is this run's), every metric row and the seconds of training in all.  The clock
    readings go to ``timings.json`` (``scenarios.train.Timings``), not into the metrics or the
    checkpoint, so that identical runs write identical bytes there."""
    learner = build(scn, seed)
    path, total = out / INTRUDER_FILE, scn.run.iterations
    run = run_signature(scn, learner)
    timings = Timings(out)
    if path.is_file():
        try:
            ck = load_checkpoint(path, learner.spec)
        except CheckpointError as e:
            log(f"not continuing {path}: {e}; training afresh")
            ck = None
        if ck is not None and ck.meta.get("run") == run and ck.learner_state:
            learner.load_state_dict(ck.learner_state)
            timings = Timings(out, upto=learner.iteration, log=log)
            log(f"continuing {path} from iteration {learner.iteration}")
        elif ck is not None:
            log(f"{path} was trained with other settings; training afresh")
    prior = timings.seconds or 0.0
    rows = _read_rows(out / "metrics.jsonl", learner.iteration)
    with replacing(out / "metrics.jsonl") as tmp:
        tmp.write_text("".join(json.dumps(plain(r, json=True)) + "\n" for r in rows))
    t0 = time.perf_counter()
    snapshot = copy.deepcopy(learner.state_dict())
    bar = tqdm(total=total, initial=min(learner.iteration, total), desc="adversaries",
               unit="it", disable=not progress)
    try:
        with _signals_stop() as got, open(out / "metrics.jsonl", "a") as fh:
            try:
                while learner.iteration < total:
                    row = learner.step()
                    clock = {k: row.pop(k) for k in CLOCK_KEYS if k in row}
                    snapshot = copy.deepcopy(learner.state_dict())
                    timings.add(learner.iteration, clock.get("seconds"),
                                prior + time.perf_counter() - t0)
                    rows.append(row)
                    fh.write(json.dumps(plain(row, json=True)) + "\n")
                    fh.flush()
                    bar.update(1)
                    if learner.iteration % scn.run.checkpoint_every == 0:
                        _save(path, learner, scn, run, timings, prior + time.perf_counter() - t0)
            except KeyboardInterrupt:
                learner.load_state_dict(snapshot)
                _save(path, learner, scn, run, timings, prior + time.perf_counter() - t0)
                raise TrainingInterrupted(learner.iteration, path,
                                          got[-1] if got else signal.SIGINT) from None
    finally:
        bar.close()
    seconds = prior + time.perf_counter() - t0
    _save(path, learner, scn, run, timings, seconds)
    return learner, rows, seconds


# ------------------------------------------------------------------------------ the study
def study_table(scn: Scenario, learner, log) -> tuple[list[dict], list[dict], list[dict]]:
    """Step 3 of the module docstring: the table's rows, the adaptation curves' rows and the
    paired differences' rows."""
    _, held = check_pools(scn)
    ev, phi = scn.eval, learner.intruder_params()
    tasks = scn.task_set("eval")
    rows, curve, diffs = [], [], []
    for name, make in opponents(held, scn).items():
        theta, c = adapt_adversaries(scn.world, tasks, phi, make, updates=ev.updates,
                                     episodes=ev.episodes, lr=ev.lr, seed=ev.seed,
                                     loss_cfg=scn.loss_config(), adversary=learner.adv,
                                     critic=learner.critic)
        curve += [{"collector": name, "update": u, "collision_rate": float(c[u].mean()),
                   "collision_rate_ci": mean_ci(list(c[u]))[1]} for u in range(len(c))]
        played = {KINDS[0]: {}, KINDS[1]: {"intruder_policies": Pursuer(scn.world)},
                  KINDS[2]: {"intruder_params": phi}, KINDS[3]: {"intruder_params": theta}}
        per = {k: measure(scn, tasks, make, seed=ev.seed, **kw) for k, kw in played.items()}
        rows += study_rows(name, per, len(tasks), ev)
        hit = {k: per[k]["cause_collision"] for k in KINDS}
        for label, (a, b, f) in DIFFS.items():
            mean, ci = mean_ci(list(hit[a] - f * hit[b]))
            diffs.append({"collector": name, "difference": label, "mean": mean, "ci": ci,
                          "holds": bool(mean - ci > 0)})
        log(f"{name}: " + ", ".join(f"{k} {100 * per[k]['cause_collision'].mean():.1f} %"
                                    for k in KINDS))
    return rows, curve, diffs


def reproduce_adversary(scn: Scenario, out: Path, *, seed: int | None = None,
                        progress: bool = True, argv: list[str] | None = None,
                        log=print) -> dict:
    """Check the pools, train the adversaries and write the study table into ``out``; with
    ``[adversary] seeds`` (and no ``seed``) every seed into ``out/seed<S>/``, one after the
    other, then the summary across them (``report.md``, ``seeds.csv``, ``adversary.png``)."""
    seeds = scn.adversary_config().seeds
    if seed is not None or not seeds:
        return _one_run(scn, out, seed, progress, argv, log)
    t0 = time.perf_counter()
    check_outputs(out, SUMMARY_FILES)
    ensure_folder(out)
    runs = {}
    for s in seeds:
        log(f"== learner seed {s}")
        runs[s] = _one_run(scn, out / f"seed{s}", s, progress, argv, log)
    rows, goals = summarize(runs)
    write_csv(out / "seeds.csv", rows, ("seed", "collector", "intruders", "collision_rate",
                                        "collision_rate_ci", "data_collected",
                                        "success_rate"))
    seeds_figure(rows, out / "adversary.png", title=f"{scn.name}: held-out collectors, "
                 f"learner seeds {list(seeds)}")
    write_text(out / "report.md", summary_markdown(scn, runs, rows, goals, argv,
                                                   time.perf_counter() - t0))
    log(f"wrote {out / 'report.md'}, {out / 'seeds.csv'}, {out / 'adversary.png'}")
    return {"runs": runs, "seeds": rows, "goals": goals}


def _one_run(scn: Scenario, out: Path, seed: int | None, progress: bool,
             argv: list[str] | None, log) -> dict:
    """One learner seed: training, the study table and its files into ``out``."""
    t_all = time.perf_counter()
    pool, held = check_pools(scn)
    check_outputs(out, FILES, inputs=[opponent_path(e) for e in (*pool, *held)
                                      if e.endswith(".pt")])
    ensure_folder(out)
    learner, metrics, t_train = train_adversaries(scn, out, seed, progress, log)
    t0 = time.perf_counter()
    rows, curve, diffs = study_table(scn, learner, log)
    timings = {"training": t_train, "study table": time.perf_counter() - t0,
               "total": time.perf_counter() - t_all}
    write_csv(out / "table.csv", rows, COLUMNS)
    write_csv(out / "diffs.csv", diffs, ("collector", "difference", "mean", "ci", "holds"))
    write_csv(out / "curve.csv", curve, ("collector", "update", "collision_rate",
                                         "collision_rate_ci"))
    if metrics:
        write_csv(out / "metrics.csv", metrics, sorted({k for r in metrics for k in r}))
        training_figure(metrics, learner.opponents, out / "training.png",
                        title=f"{scn.name}, learner seed {learner.tc.seed}")
    write_text(out / "report.md", report_markdown(scn, learner, rows, curve, diffs, timings,
                                                   argv))
    log(f"wall time {timings['total']:.1f} s; wrote {out / 'report.md'}, {out / 'table.csv'}, "
        f"{out / INTRUDER_FILE}")
    return {"table": rows, "curve": curve, "diffs": diffs, "timings": timings,
            "seed": learner.tc.seed, "iterations": learner.iteration}


# ------------------------------------------------------------------------------ across seeds
def summarize(runs: dict[int, dict]) -> tuple[list[dict], list[dict]]:
    """The per-seed rows (collision rate, data, success of every held-out collector and
    intruder kind) and the goals: every paired difference with the seeds in which its CI is
    above 0."""
    rows = [{"seed": s, "collector": r["collector"], "intruders": r["intruders"],
             "collision_rate": r["collision_rate"], "collision_rate_ci": r["collision_rate_ci"],
             "data_collected": r["data_collected"], "success_rate": r["success_rate"]}
            for s, run in runs.items() for r in run["table"]]
    goals = []
    first = next(iter(runs.values()))["diffs"]
    for d in first:
        per = {s: next(x for x in run["diffs"] if x["collector"] == d["collector"]
                       and x["difference"] == d["difference"]) for s, run in runs.items()}
        goals.append({"collector": d["collector"], "difference": d["difference"],
                      "per_seed": per, "holds": sum(bool(x["holds"]) for x in per.values())})
    return rows, goals


def _across(values: list[float]) -> tuple[float, float]:
    v = np.asarray(values, np.float64)
    return float(v.mean()), ci95(v)


def summary_markdown(scn: Scenario, runs: dict[int, dict], rows: list[dict], goals: list[dict],
                     argv: list[str] | None, seconds: float) -> str:
    cmd = "uavswarm " + " ".join(shlex.quote(a) for a in argv) if argv else "(library call)"
    seeds = list(runs)
    held = list(dict.fromkeys(r["collector"] for r in rows))
    table = []
    for c in held:
        for k in KINDS:
            v = [r["collision_rate"] for r in rows if r["collector"] == c and r["intruders"] == k]
            m, ci = _across(v)
            table.append({"collector": c, "intruders": k,
                          "collision (%), mean ± 95 % CI over seeds": plus_minus(m, ci, 100, 1),
                          **{f"seed {s}": f"{100 * x:.1f}" for s, x in zip(seeds, v)}})
    gmd = [{"collector": g["collector"], "paired difference (points)": g["difference"],
            **{f"seed {s}": plus_minus(x["mean"], x["ci"], 100, 1) for s, x in
               g["per_seed"].items()},
            "CI above 0 in": f"{g['holds']} of {len(seeds)} seeds"} for g in goals]
    train = {s: run["timings"]["training"] for s, run in runs.items()}
    lines = [f"# Adversarial intruders across learner seeds: scenario `{scn.name}`", "",
             scn.description, "", f"- command: `{cmd}`",
             f"- learner seeds: {seeds}, each in `seed<S>/` (its own report.md, table.csv, "
             "diffs.csv, training.png, intruders.pt)",
             "- training wall time per seed: " + ", ".join(
                 f"seed {s} {t / 60:.1f} min ({runs[s]['iterations']} iterations)"
                 for s, t in train.items()),
             f"- this command's wall time: {seconds / 60:.1f} min (seeds already trained are "
             "not trained again)", "",
             "## Collision rate of the held-out collectors", "",
             "Each seed's rate is its mean over the study table's tasks (its report gives the "
             "CI over tasks); the mean ± 95 % CI here is over the seeds (Student's t).", "",
             markdown_table(table, list(table[0])), "", "![adversary](adversary.png)", "",
             "## The goals, seed by seed", "",
             "Paired differences of the collision rate over each seed's tasks, mean ± 95 % CI "
             "over the tasks; the last column counts the seeds whose CI lies above 0.", "",
             markdown_table(gmd, list(gmd[0])), ""]
    return "\n".join(lines)


def seeds_figure(rows: list[dict], path: Path, title: str = "") -> Path:
    """Per held-out collector (panels): the collision rate (%) under each intruder kind (the
    x axis, one colour each), the mean over the seeds as a bar and every seed as a dot with its
    95 % CI over tasks; one legend below the panels (in black: the colours are the kinds')."""
    held = list(dict.fromkeys(r["collector"] for r in rows))
    fig, axes = plots.figure(2.8 * len(held), 4.2, 1, len(held), sharey=True)
    st = plots.styles(list(KINDS))
    for ax, c in zip(axes[0], held):
        for i, k in enumerate(KINDS):
            mine = [r for r in rows if r["collector"] == c and r["intruders"] == k]
            y = np.array([r["collision_rate"] for r in mine]) * 100
            e = np.nan_to_num(np.array([r["collision_rate_ci"] for r in mine])) * 100
            s = st[k]
            ax.bar(i, y.mean(), color=s["color"], alpha=0.45, label="mean over the seeds")
            ax.errorbar(i + np.linspace(-0.2, 0.2, len(y)), y, yerr=e, fmt="o",
                        color=s["color"], ms=3, capsize=2,
                        label="one seed, 95 % CI over its tasks")
        ax.set_xticks(range(len(KINDS)), [k.split(" (")[0] for k in KINDS], rotation=30,
                      fontsize=7)
        ax.set_title(c, fontsize=8)
        ax.grid(alpha=0.3, axis="y")
        ax.set_xlabel("intruders", fontsize=8)
        ax.set_ylabel("collision rate (%)", fontsize=8)
    plots.shared_legend(fig, axes[0])
    if title:
        fig.suptitle(title, fontsize=9)
    return plots.save(fig, path)


def training_figure(metrics: list[dict], opponents: list[str], path: Path,
                    title: str = "") -> Path:
    """The collectors' collision rate (%) in every iteration's last rollout (a running mean
    over 25 iterations): all tasks (the widest line, at the bottom), and each pool member's
    tasks (one colour and line style each)."""
    fig, axes = plots.figure(6.4, 3.8)
    ax = axes[0, 0]
    it = np.array([r["iteration"] for r in metrics], float)

    window = np.ones(min(25, len(metrics)))

    def smooth(v):
        v = np.asarray(v, float)
        ok = np.isfinite(v)
        num = np.convolve(np.where(ok, v, 0), window, "same")
        den = np.convolve(ok.astype(float), window, "same")
        return np.where(den > 0, num / np.maximum(den, 1), np.nan)

    drawn = {}
    for name in opponents:
        key = f"collision_vs_{name}"
        v = [np.nan if r.get(key) is None else r[key] for r in metrics]
        if np.isfinite(np.asarray(v, float)).any():
            drawn[name] = v
    st = plots.styles(["all tasks", *drawn])
    ax.plot(it, 100 * smooth([r["cause_collision"] for r in metrics]), lw=2.4, zorder=2,
            color=st["all tasks"]["color"], ls=st["all tasks"]["ls"], label="all tasks")
    for i, (name, v) in enumerate(drawn.items()):
        ax.plot(it, 100 * smooth(v), color=st[name]["color"], ls=st[name]["ls"], lw=1.0,
                alpha=0.8, label=name, zorder=3 + i)
    ax.set_xlabel("iteration")
    ax.set_ylabel("collision rate in training (%)")
    ax.grid(alpha=0.3)
    plots.legend(ax, fontsize=6, ncol=2)
    if title:
        ax.set_title(title, fontsize=9)
    return plots.save(fig, path)


def _algo_text(algo: str, tc) -> str:
    if tc.inner_updates == 1 and algo in ("fomaml", "maml"):
        return f"{algo} with I = 1, i.e. no inner loop: a policy-gradient step on the pool"
    return algo


def _baseline_text(learner) -> str:
    loss = learner.tc.loss
    if learner.critic is not None:
        return "the centralised critic V(global state, own observation)"
    if loss.value_baseline == "linear":
        return "the per-task linear value fit"
    return "the per-slot mean return" if loss.baseline else "none"


def report_markdown(scn: Scenario, learner, rows: list[dict], curve: list[dict],
                    diffs: list[dict], timings: dict, argv: list[str] | None) -> str:
    tc, ev, adv = learner.tc, scn.eval, learner.adv
    cmd = "uavswarm " + " ".join(shlex.quote(a) for a in argv) if argv else "(library call)"
    now = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    g = learner.groups[0]
    md = [{"collector": r["collector"], "intruders": r["intruders"],
           "collision (%)": plus_minus(r["collision_rate"], r["collision_rate_ci"], 100, 1),
           "collisions per encounter (%)": plus_minus(r["collisions_per_encounter"],
                                                      r["collisions_per_encounter_ci"], 100, 1),
           "encounters": plus_minus(r["encounters"], r["encounters_ci"]),
           "success (%)": plus_minus(r["success_rate"], r["success_rate_ci"], 100, 1),
           "data": plus_minus(r["data_collected"], r["data_collected_ci"])} for r in rows]
    dmd = [{"collector": d["collector"], "paired difference (points)": d["difference"],
            "mean ± 95 % CI": plus_minus(d["mean"], d["ci"], 100, 1),
            "above 0": "yes" if d["holds"] else "no"} for d in diffs]
    league = (f"a league: an exploiter starting from `{adv.exploiter}` learns against the "
              f"intruders (Adam {adv.exploiter_lr:g}) and a snapshot of it joins the pool every "
              f"{adv.league_every} iterations (at most {adv.league_max})"
              if adv.league_every else "no league")
    speed = (f"the intruders' step from {adv.speed_start:g} m to {scn.world.intruder_step:g} m "
             f"over {adv.speed_iterations} iterations" if adv.speed_iterations else
             f"the intruders' step {scn.world.intruder_step:g} m throughout")
    lines = [f"# Adversarial intruders: scenario `{scn.name}`", "", scn.description, "",
             f"- command: `{cmd}`", f"- preset: `{scn.preset or 'none (the scenario sizes)'}`",
             f"- learner seed: {tc.seed}", f"- date: {now}",
             f"- wall time: {timings['total']:.1f} s (training {timings['training']:.1f} s, "
             f"study table {timings['study table']:.1f} s)", "",
             "## Training", "",
             f"Intruder group `{g.name}` learns with **{_algo_text(g.algo, tc)}** for "
             f"{learner.iteration} iterations of K = {tc.meta_batch} tasks (I = "
             f"{tc.inner_updates}, E = "
             f"{tc.episodes}, α = {tc.inner_lr:g}, meta step {tc.meta_lr:g} "
             f"({tc.meta_optimizer})), each task a training GN layout flown by one collector of "
             f"the pool {learner.fixed}; {league}; {speed}. Reward: +"
             f"{-scn.world.collision_penalty:g} for a hit, plus the shaping "
             f"{adv.close_weight:g} × closing + {adv.cpa_weight:g} × collision course "
             f"(horizon {adv.cpa_horizon:g} slots); baseline: {_baseline_text(learner)}"
             f" (loss: γ = {tc.loss.gamma:g}, GAE λ = {tc.loss.gae_lambda:g}, entropy "
             f"{tc.loss.entropy_coef:g}).", "",
             "## Study table", "",
             f"{rows[0]['n_tasks']} unseen tasks × {ev.eval_episodes} episodes of each held-out "
             f"collector (none of them in the pool), the same tasks and seed ({ev.seed}) for "
             f"every row. *adapted*: φ after {ev.updates} Adam updates (lr {ev.lr:g}) of "
             f"{ev.episodes} episodes per task against that collector with the training signal "
             "(shaped reward, the trained critic fixed). Learned intruders sample their "
             "actions. Mean ± 95 % CI over the tasks (Student's t).", "",
             markdown_table(md, list(md[0])), "",
             "Paired differences of the collision rate over the same tasks:", "",
             markdown_table(dmd, list(dmd[0])), "",
             "Collision rate of the collector during the adaptation updates:", "",
             markdown_table([{"collector": c["collector"], "update": c["update"],
                              "collision (%)": plus_minus(c["collision_rate"],
                                                          c["collision_rate_ci"], 100, 1)}
                             for c in curve], ["collector", "update", "collision (%)"]), "",
             "## Settings", "", "```toml", dump_toml(scn.to_dict()).rstrip(), "```", ""]
    return "\n".join(lines)

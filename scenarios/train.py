"""One training run of one learner on a scenario: the loop behind ``uavswarm train``.

What a run writes into its folder ``OUT``:

=========================  ======================================================================
``scenario.toml``          the resolved scenario (every table, preset and ``--set`` applied)
``tasks_train.json`` ...   the task sets (``train``, ``validation``, ``eval``, ``figure``: Task I
                           and Task II), from ``[tasks] seed`` (``uavswarm.load_tasks`` reads them)
``metrics.jsonl``, ``.csv``  one row per iteration: the learner's metrics, and on validation
                           iterations ``val_reward`` (mean greedy episode reward after
                           ``validation_updates`` adaptation updates on each validation task,
                           Fig. 2) and ``val_reward_no_update`` (φ played directly: how the paper
                           plots joint learning), with the data collected and success rate of
                           both (see :func:`validate`)
``checkpoint.pt``          ``agents.checkpoint`` file: φ, the world it plays, the learner's state
``events.*``               TensorBoard scalars, when ``torch.utils.tensorboard`` imports
=========================  ======================================================================

Resumption is bit-exact: a learner's iteration n draws its randomness from ``(seed, n)`` (see
``agents.learners.base``) and the validation from a fixed seed, so a run stopped and resumed
from its checkpoint produces the same φ and the same metrics as an uninterrupted one (on the
same machine and thread count).  Metric rows past the checkpoint (from a run that was killed)
are dropped on resumption.

Ctrl-C: the first one lets the current iteration finish, then saves a checkpoint and stops;
a second one stops at once, saving the state of the last *completed* iteration.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uavswarm.config import ConfigError
from uavswarm.tasks import Task, load_tasks, save_tasks

from .scenario import TASK_SETS, TRAIN_ALGOS, Scenario, dump_toml

CHECKPOINT = "checkpoint.pt"
INTRUDER_CHECKPOINT = "intruders.pt"
"""With ``--algo pursuit``: the learned intruder policy (for ``uavswarm study
--intruder-checkpoint``)."""
VALIDATION_SEED = 7919
"""Seed of every validation (the same intruder walks each time: the curve's changes are φ's)."""
VAL_KEYS = ("val_reward", "val_data_collected", "val_success_rate", "val_reward_no_update",
            "val_data_collected_no_update", "val_success_rate_no_update")


class TrainingInterrupted(Exception):
    """Ctrl-C stopped a run; its checkpoint is saved."""

    def __init__(self, iteration: int, checkpoint: Path) -> None:
        super().__init__(f"interrupted at iteration {iteration}; checkpoint saved to "
                         f"{checkpoint}")
        self.iteration, self.checkpoint = iteration, checkpoint


@dataclass
class TrainResult:
    algo: str
    out: Path
    iterations: int
    seconds: float
    validation: list[dict] = field(default_factory=list)
    checkpoint: Path | None = None


# ------------------------------------------------------------------------------ task sets
def prepare_tasks(scn: Scenario, out: Path, check_existing: bool = False) -> dict[str, list[Task]]:
    """The scenario's task sets, written to ``out/tasks_<set>.json``.  With ``check_existing``
    (resumption), files already there must hold the same tasks."""
    sets = scn.task_sets()
    for name in TASK_SETS:
        path = out / f"tasks_{name}.json"
        if check_existing and path.exists() and load_tasks(path) != sets[name]:
            raise ConfigError(f"{path} holds other tasks than the scenario's [tasks] give now; "
                              "resume with the scenario the run was started with")
        save_tasks(sets[name], path, meta={"scenario": scn.name, "set": name,
                                           "seed": scn.tasks.seed})
    return sets


# ------------------------------------------------------------------------------ metrics
class MetricsLog:
    """Rows streamed to ``metrics.jsonl`` and ``metrics.csv`` (and TensorBoard if present)."""

    def __init__(self, out: Path, keep_until: int | None = None, tensorboard: bool = True):
        self.jsonl, self.csv = out / "metrics.jsonl", out / "metrics.csv"
        rows: list[dict] = []
        if keep_until is not None and self.jsonl.exists():
            with open(self.jsonl) as fh:
                rows = [r for r in (json.loads(line) for line in fh if line.strip())
                        if r.get("iteration", 0) <= keep_until]
        self.rows = rows
        self.header: list[str] | None = None
        with open(self.jsonl, "w") as fh:
            for r in rows:
                fh.write(json.dumps(r) + "\n")
        self.csv.unlink(missing_ok=True)
        for i, r in enumerate(rows):
            self.rows = rows[:i + 1]
            self._csv_row(r)
        self.rows = rows
        self.tb = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # tensorboard is optional
                SummaryWriter = None
            if SummaryWriter is not None:
                self.tb = SummaryWriter(str(out))

    def _csv_row(self, row: dict) -> None:
        """Append a row; a row with a new key rewrites the file with the wider header (the
        first row, a validation before any iteration, lacks the learner's metrics)."""
        keys = [k for k in row if k != "iteration"]
        if self.header is not None and all(k in self.header for k in keys):
            with open(self.csv, "a", newline="") as fh:
                csv.DictWriter(fh, self.header, extrasaction="ignore").writerow(row)
            return
        known = set(self.header or ()) | set(keys)
        self.header = (["iteration"] + sorted(k for k in known if k not in VAL_KEYS
                                               and k != "iteration")
                       + [k for k in VAL_KEYS if k in known])
        with open(self.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, self.header, extrasaction="ignore")
            w.writeheader()
            for r in self.rows:  # the new row is the last of them
                w.writerow(r)

    def write(self, row: dict) -> None:
        self.rows.append(row)
        with open(self.jsonl, "a") as fh:
            fh.write(json.dumps(row) + "\n")
        self._csv_row(row)
        if self.tb is not None:
            for k, v in row.items():
                if k != "iteration" and isinstance(v, (int, float)) and math.isfinite(v):
                    self.tb.add_scalar(k, v, row["iteration"])

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def read_metrics(path: Path) -> list[dict]:
    with open(path) as fh:
        return [json.loads(line) for line in fh if line.strip()]


# ------------------------------------------------------------------------------ validation
def validate(learner, tasks: Sequence[Task], scn: Scenario) -> dict[str, float]:
    """Fig. 2 with the Table II protocol: adapt φ ``validation_updates`` times (sampled
    actions, ``validation_episodes`` per update) on every validation task, then play
    ``validation_episodes`` greedy episodes: ``val_reward``, ``val_data_collected``,
    ``val_success_rate``; and φ itself, greedy, without update (how the paper plots joint
    learning): the ``*_no_update`` keys.  Means over tasks."""
    from agents.adapt import evaluate
    run = scn.run
    out = {}
    for suffix, updates in (("", run.validation_updates), ("_no_update", 0)):
        res = evaluate(learner.cfg, tasks, learner.phi, updates=updates,
                       episodes=run.validation_episodes, lr=run.validation_lr,
                       eval_episodes=run.validation_episodes, seed=VALIDATION_SEED,
                       greedy=True, loss_cfg=scn.loss_config())
        s = res.summary()
        for key in ("reward", "data_collected", "success_rate"):
            out[f"val_{key}{suffix}"] = float(s[key])
    return out


# ------------------------------------------------------------------------------ the run
def _floats(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, (bool, np.bool_)):
            out[k] = bool(v)
        elif isinstance(v, (int, float, np.integer, np.floating)):
            out[k] = float(v) if not isinstance(v, (int, np.integer)) else int(v)
        elif hasattr(v, "item") and getattr(v, "numel", lambda: 0)() == 1:
            out[k] = float(v.item())
        else:
            out[k] = v
    return out


def pursuit_learners(scn: Scenario, tasks: Sequence[Task], tc):
    """``--algo pursuit``: the collector and one shared intruder policy learn side by side
    (``agents.multiagent.DecentralisedLearners``), each with Adam(``vanilla_lr``) on its own
    REINFORCE loss; the intruders' reward is the world's ``intruder_reward`` preset."""
    from agents.multiagent import DecentralisedLearners, pursuit_groups
    cfg = scn.world
    if cfg.intruders == 0:
        raise ConfigError("--algo pursuit needs intruders ([world] intruders = 0)")
    if cfg.intruder_reward == "none":
        raise ConfigError("--algo pursuit needs an intruder reward: set [world] intruder_reward "
                          "to 'pursue' or 'avoid' (e.g. the pursuing_intruders scenario)")
    return DecentralisedLearners(cfg, tasks, pursuit_groups(cfg, lr=tc.vanilla_lr), tc)


def checkpoint_meta(scn: Scenario, algo: str, learner, iterations: int, extra: dict) -> dict:
    return {"algo": algo, "iteration": int(learner.iteration), "iterations": int(iterations),
            "train_config": learner.tc.to_dict(), "scenario_name": scn.name,
            "preset": scn.preset, "tasks_seed": scn.tasks.seed, **extra}


def train(scn: Scenario, algo: str, out: str | Path, *, iterations: int | None = None,
          seed: int | None = None, resume: bool = False, progress: bool = True,
          log: Callable[[str], None] = print, make_learner=None) -> TrainResult:
    """Train ``algo`` on ``scn`` into ``out`` (see the module docstring).

    Args:
        iterations: total iterations (default ``[train] iterations``, or
            ``vanilla_iterations`` for vanilla); on resumption the run continues up to it.
        seed: the learner's seed (default ``[train] seed``).
        resume: continue from ``out/checkpoint.pt``.
        make_learner: the learner factory (default ``agents.learners.make_learner``; tests).

    Raises ``TrainingInterrupted`` after saving a checkpoint on Ctrl-C.
    """
    from agents.checkpoint import load_checkpoint, save_checkpoint
    if make_learner is None:
        from agents.learners import make_learner
    if algo not in TRAIN_ALGOS:
        raise ConfigError(f"--algo must be one of {', '.join(TRAIN_ALGOS)}, got {algo!r}")
    out = Path(out)
    total = scn.run.iterations_for(algo) if iterations is None else int(iterations)
    if total < 0:
        raise ConfigError(f"--iterations must be >= 0, got {total}")
    ckpt_path = out / CHECKPOINT
    if resume and not ckpt_path.is_file():
        raise ConfigError(f"--resume: no checkpoint at {ckpt_path}")
    if not resume and ckpt_path.exists():
        raise ConfigError(f"{ckpt_path} exists: pass --resume to continue that run, or choose "
                          "another --out")
    out.mkdir(parents=True, exist_ok=True)
    # pursuit: TrainConfig knows no such algo; its episodes, K, loss and seed are used as is
    tc = scn.train_config("joint" if algo == "pursuit" else algo, seed=seed)
    sets = prepare_tasks(scn, out, check_existing=resume)
    # Task I (Figs. 3-4) is vanilla DRL's task; every other learner draws from the train set.
    train_tasks = sets["figure"][:1] if algo == "vanilla" else sets["train"]
    learner = (pursuit_learners(scn, train_tasks, tc) if algo == "pursuit"
               else make_learner(scn.world, train_tasks, tc))
    prior_seconds = 0.0
    if resume:
        ck = load_checkpoint(ckpt_path)
        meta = ck.meta or {}
        if meta.get("algo") != algo:
            raise ConfigError(f"{ckpt_path} is a run of --algo {meta.get('algo')}, not {algo}")
        if meta.get("train_config") != tc.to_dict():
            raise ConfigError(f"{ckpt_path} was trained with another [train] configuration; "
                              "resume with the scenario and --seed the run was started with")
        stored = ck.scenario or {}
        for table in ("world", "tasks"):
            if stored.get(table) is not None and stored[table] != scn.to_dict()[table]:
                changed = sorted(k for k in set(stored[table]) | set(scn.to_dict()[table])
                                 if stored[table].get(k) != scn.to_dict()[table].get(k))
                raise ConfigError(f"{ckpt_path} was trained with another [{table}] (differs in "
                                  f"{', '.join(changed)}); resume with the scenario the run "
                                  "was started with")
        if ck.learner_state is None:
            raise ConfigError(f"{ckpt_path} holds no learner state to resume from")
        learner.load_state_dict(ck.learner_state)
        prior_seconds = float(meta.get("train_seconds", 0.0))
        log(f"resuming {algo} from iteration {learner.iteration} of {total} ({ckpt_path})")
    (out / "scenario.toml").write_text(dump_toml(scn.to_dict()))
    metrics = MetricsLog(out, keep_until=learner.iteration if resume else None)
    validation = [{k: r[k] for k in ("iteration", *VAL_KEYS) if k in r}
                  for r in metrics.rows if "val_reward" in r]
    val_tasks = sets["validation"]
    run = scn.run
    t_start = time.perf_counter()

    def elapsed() -> float:
        return prior_seconds + time.perf_counter() - t_start

    def save() -> None:
        meta = checkpoint_meta(scn, algo, learner, total, {"train_seconds": elapsed(),
                                                           "validation": validation})
        if algo == "pursuit":  # the intruders' policy first: the collector's file is the mark
            save_checkpoint(out / INTRUDER_CHECKPOINT, spec=learner.specs["intruders"],
                            cfg=learner.cfg, params=learner.params["intruders"],
                            scenario=scn.to_dict(), meta={**meta, "role": "intruder"})
        save_checkpoint(ckpt_path, spec=learner.spec, cfg=learner.cfg, params=learner.phi,
                        learner_state=learner.state_dict(), scenario=scn.to_dict(), meta=meta)

    stop = {"requested": False}

    def on_sigint(signum, frame):
        if stop["requested"]:
            raise KeyboardInterrupt
        stop["requested"] = True
        log("\nCtrl-C: stopping after this iteration and saving a checkpoint "
            "(press Ctrl-C again to stop now)")

    handler_installed = threading.current_thread() is threading.main_thread()
    old_handler = signal.signal(signal.SIGINT, on_sigint) if handler_installed else None
    bar = None
    try:
        from tqdm import tqdm
        bar = tqdm(total=total, initial=min(learner.iteration, total), desc=f"train {algo}",
                   unit="it", disable=not progress, dynamic_ncols=True, file=sys.stderr)
        snapshot = copy.deepcopy(learner.state_dict())
        last_val = validation[-1]["val_reward"] if validation else float("nan")
        try:
            if learner.iteration == 0 and not validation:
                row = {"iteration": 0, **validate(learner, val_tasks, scn)}
                validation.append(row)
                metrics.write(row)
                last_val = row["val_reward"]
            while learner.iteration < total and not stop["requested"]:
                m = _floats(learner.step())
                it = learner.iteration
                row = {**m, "iteration": it, "wall": elapsed()}
                if it % run.validate_every == 0 or it == total:
                    v = validate(learner, val_tasks, scn)
                    row.update(v)
                    validation.append({"iteration": it, **v})
                    last_val = v["val_reward"]
                metrics.write(row)
                snapshot = copy.deepcopy(learner.state_dict())
                bar.update(1)
                bar.set_postfix(reward=f"{m.get('reward', float('nan')):.1f}",
                                val=f"{last_val:.1f}", refresh=False)
                if it % run.checkpoint_every == 0 and it < total:
                    save()
        except KeyboardInterrupt:
            # Stopped inside an iteration: go back to the last completed one.
            learner.load_state_dict(snapshot)
            stop["requested"] = True
            validation = [v for v in validation if v["iteration"] <= learner.iteration]
        save()
    finally:
        if bar is not None:
            bar.close()
        metrics.close()
        if handler_installed:
            signal.signal(signal.SIGINT, old_handler)
    result = TrainResult(algo=algo, out=out, iterations=learner.iteration, seconds=elapsed(),
                         validation=validation, checkpoint=ckpt_path)
    if stop["requested"] and learner.iteration < total:
        raise TrainingInterrupted(learner.iteration, ckpt_path)
    return result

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
``timings.json``           the clock readings, kept apart so that the files above are the same
                           bytes in identical runs (``sha256sum`` verifies a run): seconds of
                           training in all, and per iteration its seconds and the training
                           seconds at its end (``wall``); written with each checkpoint
``intruders.pt`` ...       the learner's other policies (``extra_policies()``), saved before
                           ``checkpoint.pt``: with ``--algo pursuit`` the learned intruders'
``events.*``               TensorBoard scalars, when ``torch.utils.tensorboard`` imports
=========================  ======================================================================

Resumption is bit-exact: a learner's iteration n draws its randomness from ``(seed, n)`` (see
``agents.learners.base``) and the validation from a fixed seed, so a run stopped and resumed
from its checkpoint produces the same φ and the same metrics as an uninterrupted one on the same
machine. The torch thread count is part of the run (torch splits its sums per thread, so another
count trains to other last bits): the checkpoint records it, a resume continues on it, and a
resume asked for on another count is refused. Metric rows past the checkpoint (from a run that
was killed) are dropped on resumption, and so is a torn last line (the row a killed writer was
appending), with a warning; any other unreadable line is an error naming the file and the line.

Ctrl-C: the first one lets the current iteration finish, then saves a checkpoint and stops;
a second one stops at once, saving the state of the last *completed* iteration.  SIGTERM (what
``timeout``, batch schedulers and Ray send) stops at once like a second Ctrl-C.  A signal that
arrives while a checkpoint is being written waits for the write to finish.

Safety of the folder (``scenarios.runfolder``): the run holds ``OUT`` exclusively (a second
writer fails at once, naming this one's pid); ``metrics.*`` and ``scenario.toml`` are rewritten
through a temporary file and a rename, so a kill at any moment leaves whole files; an
iteration whose parameters come out NaN or infinite stops the run with ``TrainingDiverged``
before anything of it is written, keeping the last good checkpoint.

Every algo goes through the same steps (``train``): the request checked, the folder held, then
(``_start``) the learner built by ``agents.learners.make_learner`` on the task set its class
names (``task_set``) and resumed if asked, then the loop of ``_Run`` under ``_stop_on_signals``.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from agents import learners
from agents.adapt import evaluate
from agents.baselines import intruder_policy
from agents.checkpoint import load_checkpoint, non_finite, save_checkpoint
from agents.config import META_ALGOS, PPO_ALGOS, requested_threads, torch_threads
from agents.learners.base import starting_phi
from agents.learners.ppo import require_torchrl
from agents.mixture import EpisodeMixture
from agents.policy import PolicySpec
from uavswarm.config import ConfigError
from uavswarm.tasks import Task, load_tasks, save_tasks

from . import plots
from .runfolder import check_outputs, hold, os_error, replacing, write_text
from .scenario import TASK_SETS, TRAIN_ALGOS, Scenario, dump_toml, load_scenario

CHECKPOINT = "checkpoint.pt"
TIMINGS = "timings.json"
CLOCK_KEYS = ("seconds",)
"""Keys of a learner's metrics that are clock readings: they go to ``timings.json``."""
VALIDATION_SEED = 7919
"""Seed of every validation (the same intruder walks each time: the curve's changes are φ's)."""
VAL_KEYS = ("val_reward", "val_data_collected", "val_success_rate", "val_reward_no_update",
            "val_data_collected_no_update", "val_success_rate_no_update")


class TrainingInterrupted(Exception):
    """Ctrl-C (``signum`` SIGINT) or SIGTERM stopped a run; its checkpoint is saved."""

    def __init__(self, iteration: int, checkpoint: Path, signum: int = signal.SIGINT) -> None:
        how = ("interrupted" if signum == signal.SIGINT else
               f"stopped by {signal.Signals(signum).name}")
        super().__init__(f"{how} at iteration {iteration}; checkpoint saved to {checkpoint}")
        self.iteration, self.checkpoint, self.signum = iteration, checkpoint, int(signum)


class TrainingDiverged(ConfigError):
    """An iteration produced non-finite parameters; nothing of it was saved."""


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
        with replacing(path) as tmp:
            save_tasks(sets[name], tmp, meta={"scenario": scn.name, "set": name,
                                              "seed": scn.tasks.seed})
    return sets


# ------------------------------------------------------------------------------ metrics
class MetricsLog:
    """Rows streamed to ``metrics.jsonl`` and ``metrics.csv`` (and TensorBoard if present).

    Opening it rewrites both files with ``rows`` (those kept from the run being resumed; none
    for a new run), each through a temporary file and a rename: a run killed at that moment
    leaves the previous files whole.  Rows are then appended one line at a time."""

    def __init__(self, out: Path, rows: Sequence[dict] = (), tensorboard: bool = True):
        self.jsonl, self.csv = out / "metrics.jsonl", out / "metrics.csv"
        self.rows = list(rows)
        self.header: list[str] | None = None
        write_text(self.jsonl, "".join(json.dumps(r) + "\n" for r in self.rows))
        if self.rows:
            self._rewrite_csv(_csv_header(set().union(*self.rows)))
        else:
            self.csv.unlink(missing_ok=True)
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
        self._rewrite_csv(_csv_header(set(self.header or ()) | set(keys)))

    def _rewrite_csv(self, header: list[str]) -> None:
        """``metrics.csv`` anew with ``header`` and every row so far (atomically)."""
        self.header = header
        with replacing(self.csv) as tmp, open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, self.header, extrasaction="ignore")
            w.writeheader()
            for r in self.rows:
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


def _csv_header(keys: set[str]) -> list[str]:
    """``metrics.csv``'s columns for rows with ``keys``: the iteration, the learner's metrics
    (sorted), then the validation's (``VAL_KEYS`` order)."""
    return (["iteration"] + sorted(k for k in keys if k not in VAL_KEYS and k != "iteration")
            + [k for k in VAL_KEYS if k in keys])


def _json_object(line: str) -> dict | None:
    try:
        row = json.loads(line)
    except ValueError:
        return None
    return row if isinstance(row, dict) else None


def read_metrics(path: Path, log: Callable[[str], None] | None = None) -> list[dict]:
    """The rows of a ``metrics.jsonl``.  A last line that is not a JSON object is the row a
    killed writer was appending: it is dropped, with a warning through ``log``; any other such
    line is a ``ConfigError`` naming the file and the line."""
    lines = Path(path).read_text(errors="replace").split("\n")
    numbered = [(n, line) for n, line in enumerate(lines, 1) if line.strip()]
    rows = []
    for n, line in numbered:
        row = _json_object(line)
        if row is not None:
            rows.append(row)
        elif n == numbered[-1][0]:
            if log is not None:
                log(f"warning: {path} line {n} is a torn row (its writer was killed while "
                    "writing it); dropped")
        else:
            raise ConfigError(f"{path} line {n} is not a metrics row (one JSON object per "
                              f"line): {line[:60]!r}")
    return rows


# ------------------------------------------------------------------------------ timings
class Timings:
    """A run's clock readings, ``timings.json``: ``{"train_seconds": s, "iterations":
    [{"iteration": n, "seconds": s, "wall": s}, ...]}`` (an iteration's own seconds, and the
    training seconds in all at its end).  Kept out of the checkpoint and the metrics so that
    identical runs write identical bytes there.  Written atomically with each checkpoint; on
    resumption the entries past the checkpoint are dropped.  A clock file never stops a run:
    an unreadable one is replaced, with a warning."""

    def __init__(self, out: Path, upto: int | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        self.path = out / TIMINGS
        self.rows: list[dict] = []
        if upto is not None and self.path.is_file():
            try:
                rows = json.loads(self.path.read_text())["iterations"]
                self.rows = [r for r in rows if int(r["iteration"]) <= upto]
            except (ValueError, KeyError, TypeError) as e:
                if log is not None:
                    log(f"warning: {self.path} is unreadable ({type(e).__name__}); its "
                        "clock readings are dropped")

    @property
    def seconds(self) -> float | None:
        """The training seconds at the last kept iteration (None when there is none)."""
        return float(self.rows[-1]["wall"]) if self.rows else None

    def add(self, iteration: int, seconds: float | None, wall: float) -> None:
        self.rows.append({"iteration": int(iteration),
                          "seconds": None if seconds is None else float(seconds),
                          "wall": float(wall)})

    def save(self, train_seconds: float) -> None:
        write_text(self.path, json.dumps({"train_seconds": float(train_seconds),
                                          "iterations": self.rows}) + "\n")


# ------------------------------------------------------------------------------ validation
def validate(learner, tasks: Sequence[Task], scn: Scenario) -> dict[str, float]:
    """Fig. 2 with the Table II protocol: adapt φ ``validation_updates`` times (sampled
    actions, ``validation_episodes`` per update) on every validation task, then play
    ``validation_episodes`` greedy episodes: ``val_reward``, ``val_data_collected``,
    ``val_success_rate``; and φ itself, greedy, without update (how the paper plots joint
    learning): the ``*_no_update`` keys.  Means over tasks.  Per-agent learners
    (``--algo agents``) are validated decentralised: every collector plays and adapts its own
    group's φ (``collector_params()``).  Validation plays the scenario's world (with the
    learner's ``knows_center``), as evaluation does, not the learner's training world
    (``train_intruder_count``, ``train_collision_scale`` change only what it trains in)."""
    run = scn.run
    out = {}
    phi = learner.collector_params() if hasattr(learner, "collector_params") else learner.phi
    world = scn.world.replace(knows_center=learner.cfg.knows_center)  # not the training world
    for suffix, updates in (("", run.validation_updates), ("_no_update", 0)):
        res = evaluate(world, tasks, phi, updates=updates,
                       episodes=run.validation_episodes, lr=run.validation_lr,
                       eval_episodes=run.validation_episodes, seed=VALIDATION_SEED,
                       greedy=True, loss_cfg=scn.loss_config(),
                       adapt_intruder_paths=scn.adapt_paths())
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


def checkpoint_meta(scn: Scenario, algo: str, learner, iterations: int, extra: dict) -> dict:
    return {"algo": algo, "iteration": int(learner.iteration), "iterations": int(iterations),
            "train_config": learner.tc.to_dict(), "scenario_name": scn.name,
            "preset": scn.preset, "tasks_seed": scn.tasks.seed, **extra}


def train(scn: Scenario, algo: str, out: str | Path, *, iterations: int | None = None,
          seed: int | None = None, resume: bool = False, progress: bool = True,
          log: Callable[[str], None] = print, make_learner=None,
          threads: int | tuple[str, int] | None = None, intruder_policy: str | None = None,
          intruder_mix: float | None = None) -> TrainResult:
    """Train ``algo`` on ``scn`` into ``out`` (see the module docstring), holding ``out``
    (``scenarios.runfolder.hold``) from the checks to the last write.

    Args:
        iterations: total iterations (default ``[train] iterations``, or
            ``vanilla_iterations`` for vanilla); on resumption the run continues up to it.
        seed: the learner's seed (default ``[train] seed``).
        resume: continue from ``out/checkpoint.pt``.
        make_learner: the learner factory (default ``agents.learners.make_learner``; tests).
        threads: torch's thread count for the run (``("--threads", n)`` names where it was
            asked, for the error).  None: a new run trains on torch's current count, a resumed
            one on the count its checkpoint records.  A resume asked for on another count than
            the recorded one is a ``ConfigError``: it would continue a different run.  The
            count is set for the run and torch's previous one restored after.
        intruder_policy: the intruders the learner trains among (``--intruder-policy``: what
            ``agents.baselines.intruder_policy`` reads, a checkpoint's sampled; default the
            world's random walk), in a fraction ``intruder_mix`` of the training episodes
            (``agents.mixture``; default 1: all); validation keeps the random walk.  Both are
            kept in the checkpoint's meta, and a run resumes only with the same.

    Raises ``TrainingInterrupted`` after saving a checkpoint on Ctrl-C or SIGTERM, and
    ``TrainingDiverged`` when an iteration produces non-finite parameters.
    """
    out = Path(out)
    total = _check_request(scn, algo, out, iterations, resume)
    with hold(out, log=log):
        run = _start(scn, algo, out, total, seed, resume, log, make_learner, threads,
                     (intruder_policy, intruder_mix))
        with torch_threads(run.threads), _stop_on_signals(log) as stop:
            run.loop(stop, progress)
    learner = run.learner
    result = TrainResult(algo=algo, out=out, iterations=learner.iteration,
                         seconds=run.elapsed(), validation=run.validation,
                         checkpoint=run.ckpt_path)
    if stop.requested and learner.iteration < total:
        raise TrainingInterrupted(learner.iteration, run.ckpt_path, stop.signum)
    return result


def _check_request(scn: Scenario, algo: str, out: Path, iterations: int | None,
                   resume: bool) -> int:
    """The run's total iterations, after checking the request: a known algo, iterations >= 0,
    and a checkpoint in ``out`` when resuming (none when not: checked again under the lock, by
    ``_check_fresh``)."""
    if algo not in TRAIN_ALGOS:
        raise ConfigError(f"--algo must be one of {', '.join(TRAIN_ALGOS)}, got {algo!r}")
    if algo == "agents" and not scn.agents:
        raise ConfigError(f"--algo agents needs an [agents] table in scenario {scn.name!r} "
                          "(e.g. datacollectors = \"fomaml\"; see docs/model.md §7)")
    total = scn.run.iterations_for(algo) if iterations is None else int(iterations)
    if total < 0:
        raise ConfigError(f"--iterations must be >= 0, got {total}")
    check_learner_settings(scn, algo)
    ckpt_path = out / CHECKPOINT
    if resume and not ckpt_path.is_file():
        raise ConfigError(f"--resume: no checkpoint at {ckpt_path}")
    _check_fresh(out, resume)
    return total


def check_learner_settings(scn: Scenario, algo: str) -> None:
    """What can be checked of the learner before its folder is touched: its ``TrainConfig``
    for ``algo`` (e.g. a centralised critic for an algo without one) and the policy of
    ``[train] init_checkpoint`` (a file holding this world's collector policy), and that TorchRL
    imports for 'mappo' / 'ippo'."""
    tc = scn.train_config(algo)
    if algo in PPO_ALGOS:
        require_torchrl()
    if tc.init_checkpoint:
        cfg = scn.world.replace(knows_center=scn.world.knows_center or algo == "joint-center")
        starting_phi(tc.init_checkpoint, PolicySpec.for_collector(
            cfg, tc.hidden, tc.collision_hidden, tc.collision_beta))


def _check_fresh(out: Path, resume: bool) -> None:
    """A new run (not ``resume``) refuses a folder holding a checkpoint."""
    ckpt_path = out / CHECKPOINT
    if not resume and ckpt_path.exists():
        raise ConfigError(f"{ckpt_path} exists: pass --resume to continue that run, or choose "
                          "another --out")


def _scenario_text(scn: Scenario, out: Path) -> str | None:
    """The resolved scenario for ``out/scenario.toml``; None when the file holds it already.
    Refused when that file is the scenario being read and would change."""
    path, text = out / "scenario.toml", dump_toml(scn.to_dict())
    if path.is_file() and path.read_text() == text:
        return None
    check_outputs(out, ["scenario.toml"], inputs=[scn.source])
    return text


def _training_intruder_policy(scn: Scenario, spec: str | None, mix: float | None):
    """The ``intruder_policies`` a learner is built with for ``--intruder-policy spec`` (in a
    fraction ``mix`` of the episodes), and the meta entries that record them."""
    if spec is None:
        return None, {}
    policy = intruder_policy(spec, scn.world, greedy=False)
    if mix is not None and mix < 1:
        policy = EpisodeMixture(scn.world, policy, mix)
    return policy, {"intruder_policy": spec, "intruder_mix": 1.0 if mix is None else mix}


def _start(scn: Scenario, algo: str, out: Path, total: int, seed: int | None, resume: bool,
           log: Callable[[str], None], make_learner, threads,
           intruder_policy=(None, None)) -> _Run:
    """Inside the held folder: the checks that read it, then the learner (resumed if asked),
    the task sets, ``scenario.toml`` and the metrics (the rows up to the checkpoint kept)."""
    make_learner = make_learner or learners.make_learner
    _check_fresh(out, resume)
    scenario_text = _scenario_text(scn, out)
    jsonl = out / "metrics.jsonl"
    rows = read_metrics(jsonl, log) if resume and jsonl.is_file() else []
    tc = scn.train_config(algo, seed=seed)
    sets = prepare_tasks(scn, out, check_existing=resume)
    groups = {"groups": scn.agent_groups()} if algo == "agents" else {}
    policy, imeta = _training_intruder_policy(scn, *intruder_policy)
    if policy is not None:
        groups["intruder_policies"] = policy
    learner = make_learner(scn.world, sets[learners.LEARNERS[algo].task_set], tc, **groups)
    prior_seconds, stored_threads = 0.0, None
    timings = Timings(out)
    if resume:
        prior_seconds, stored_threads = _resume(learner, out / CHECKPOINT, scn, algo, imeta)
        timings = Timings(out, upto=learner.iteration, log=log)
        prior_seconds = prior_seconds if timings.seconds is None else timings.seconds
    n_threads = _run_threads(out / CHECKPOINT, stored_threads, threads)
    if resume:
        log(f"resuming {algo} from iteration {learner.iteration} of {total} "
            f"({out / CHECKPOINT}) on {n_threads} torch thread{'s' * (n_threads != 1)}")
    if scenario_text is not None:
        write_text(out / "scenario.toml", scenario_text)
    metrics = MetricsLog(out, [r for r in rows if r.get("iteration", 0) <= learner.iteration])
    return _Run(scn, algo, out, total, learner, sets["validation"], prior_seconds, metrics,
                saved_at=learner.iteration if resume else None, threads=n_threads,
                timings=timings, meta=imeta)


def _run_threads(ckpt_path: Path, stored: int | None, threads) -> int:
    """The torch thread count a run trains on: the one asked for (``threads``: an int, or
    ``(option name, n)``), else the resumed checkpoint's (``stored``), else torch's current
    one.  Asking a resumed run for another count than its checkpoint's is a ``ConfigError``."""
    asked = ("threads", int(threads)) if isinstance(threads, int) else threads
    if asked is None:
        return stored or torch.get_num_threads()
    name, n = asked
    if stored is not None and stored != n:
        raise ConfigError(f"{ckpt_path} was trained on {stored} torch threads, and {name} {n} "
                          "would continue it on another count (torch splits its sums per "
                          "thread: another run, not this one continued); resume with "
                          f"{name} {stored}, or without {name}")
    return n


def _with_defaults(kind, table):
    """A stored table read back through its settings class: keys that a run made before an
    option existed lacks take the option's default (which is the behaviour it ran with), so
    such runs still resume; an unreadable table is returned as it is (and then differs)."""
    try:
        return kind.from_dict(kind.upgraded(table)).to_dict()
    except (ConfigError, TypeError, AttributeError):
        return table


def _resume(learner, ckpt_path: Path, scn: Scenario, algo: str, imeta: dict
            ) -> tuple[float, int | None]:
    """Restore ``learner`` from the checkpoint of the run being resumed, after checking that it
    is a run of the same algo, [train] configuration, [world] and [tasks]; returns the training
    seconds that a checkpoint of an older version recorded (0 otherwise: ``timings.json``
    holds them) and the torch thread count it recorded (None for one that records none)."""
    ck = load_checkpoint(ckpt_path)
    meta = ck.meta or {}
    if meta.get("algo") != algo:
        raise ConfigError(f"{ckpt_path} is a run of --algo {meta.get('algo')}, not {algo}")
    for key in ("intruder_policy", "intruder_mix"):
        if meta.get(key) != imeta.get(key):
            raise ConfigError(f"{ckpt_path} was trained with {key} {meta.get(key)!r}, this "
                              f"run has {imeta.get(key)!r}; resume with the same "
                              "--intruder-policy and --intruder-mix")
    if _with_defaults(type(learner.tc), meta.get("train_config")) != learner.tc.to_dict():
        raise ConfigError(f"{ckpt_path} was trained with another [train] configuration; "
                          "resume with the scenario and --seed the run was started with")
    stored, now = ck.scenario or {}, scn.to_dict()
    for table, kind in (("world", type(scn.world)), ("tasks", type(scn.tasks))):
        if stored.get(table) is not None:
            stored = {**stored, table: {k: v for k, v in _with_defaults(kind, stored[table])
                                        .items() if v is not None or k in stored[table]}}
        if stored.get(table) is not None and stored[table] != now[table]:
            changed = sorted(k for k in set(stored[table]) | set(now[table])
                             if stored[table].get(k) != now[table].get(k))
            raise ConfigError(f"{ckpt_path} was trained with another [{table}] (differs in "
                              f"{', '.join(changed)}); resume with the scenario the run "
                              "was started with")
    if ck.learner_state is None:
        raise ConfigError(f"{ckpt_path} holds no learner state to resume from")
    learner.load_state_dict(ck.learner_state)
    stored = meta.get("threads")
    return float(meta.get("train_seconds", 0.0)), int(stored) if stored else None


class _StopRequest:
    """What signals asked for: ``requested``, stop after the current iteration (the first
    Ctrl-C); ``signum``, the signal to report (SIGTERM once one came, else SIGINT);
    ``shielded``, while a checkpoint is written or a rollback done, when a signal only asks."""

    requested = False
    signum: int = signal.SIGINT
    shielded = False

    @contextmanager
    def shield(self) -> Iterator[None]:
        self.shielded = True
        try:
            yield
        finally:
            self.shielded = False


@contextmanager
def _stop_on_signals(log: Callable[[str], None]) -> Iterator[_StopRequest]:
    """While inside: the first Ctrl-C (SIGINT) sets ``requested``; a second one, or a SIGTERM,
    raises ``KeyboardInterrupt`` (the loop rolls back to the last completed iteration and
    saves), unless ``shielded``.  Only the main thread can handle signals; elsewhere (a run in
    a worker thread) both keep their default and ``requested`` stays False."""
    stop = _StopRequest()

    def on_signal(signum, frame):
        at_once = stop.requested or signum == signal.SIGTERM
        if signum == signal.SIGTERM or not stop.requested:
            stop.signum = signum
        stop.requested = True
        if at_once and not stop.shielded:
            raise KeyboardInterrupt
        log("\nCtrl-C: stopping after this iteration and saving a checkpoint (press Ctrl-C "
            "again to stop now)" if not at_once else
            f"\n{signal.Signals(signum).name}: stopping once this checkpoint is written")

    installed = threading.current_thread() is threading.main_thread()
    old = ({s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
           if installed else {})
    try:
        yield stop
    finally:
        for s, handler in old.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)


class _Run:
    """The loop of one ``train`` call: iterations, validation and checkpoint cadence, the
    rollback to the last completed iteration when a signal lands inside one, the refusal of
    non-finite parameters."""

    def __init__(self, scn: Scenario, algo: str, out: Path, total: int, learner,
                 val_tasks: Sequence[Task], prior_seconds: float, metrics: MetricsLog,
                 saved_at: int | None = None, threads: int = 1,
                 timings: Timings | None = None, meta: dict | None = None) -> None:
        self.scn, self.algo, self.out, self.total, self.learner = scn, algo, out, total, learner
        self.threads, self.timings = threads, timings or Timings(out)
        self.val_tasks, self.prior_seconds, self.metrics = val_tasks, prior_seconds, metrics
        self.ckpt_path, self.saved_at = out / CHECKPOINT, saved_at
        self.meta = dict(meta or {})  # what the run trains among (--intruder-policy)
        self.validation = [{k: r[k] for k in ("iteration", *VAL_KEYS) if k in r}
                           for r in metrics.rows if "val_reward" in r]
        self.last_val = self.validation[-1]["val_reward"] if self.validation else float("nan")
        self.snapshot = copy.deepcopy(learner.state_dict())
        self.t_start = time.perf_counter()

    def elapsed(self) -> float:
        return self.prior_seconds + time.perf_counter() - self.t_start

    def save(self, stop: _StopRequest) -> None:
        """The checkpoint, after the learner's other policies (the collector's file is the
        mark of a complete save), shielded from signals."""
        learner, scenario = self.learner, self.scn.to_dict()
        meta = checkpoint_meta(self.scn, self.algo, learner, self.total,
                               {**self.meta, "validation": self.validation,
                                "threads": self.threads})
        with stop.shield():
            for name, (spec, params, extra) in learner.extra_policies().items():
                save_checkpoint(self.out / name, spec=spec, cfg=learner.cfg, params=params,
                                scenario=scenario, meta={**meta, **extra})
            save_checkpoint(self.ckpt_path, spec=learner.spec, cfg=learner.cfg,
                            params=learner.phi, learner_state=learner.state_dict(),
                            scenario=scenario, meta=meta)
            self.timings.rows = [r for r in self.timings.rows
                                 if r["iteration"] <= learner.iteration]
            self.timings.save(self.elapsed())
        self.saved_at = learner.iteration

    def validate(self, iteration: int) -> dict[str, float]:
        v = validate(self.learner, self.val_tasks, self.scn)
        self.validation.append({"iteration": iteration, **v})
        self.last_val = v["val_reward"]
        return v

    def check_finite(self, iteration: int) -> None:
        """``TrainingDiverged`` when the learner's parameters (φ and its other policies) hold
        a NaN or an infinity after ``iteration``."""
        bad = non_finite(self.learner.phi) + [
            f"{name}:{n}" for name, (_, params, _) in self.learner.extra_policies().items()
            for n in non_finite(params)]
        if not bad:
            return
        kept = (f"{self.ckpt_path} (iteration {self.saved_at}) is kept"
                if self.saved_at is not None else "no checkpoint was saved")
        raise TrainingDiverged(f"iteration {iteration} produced non-finite parameters "
                               f"({', '.join(bad)}); nothing of it was saved and {kept}; is a "
                               "learning rate or a world value too large?")

    def iterate(self) -> dict:
        """One learner step and its metrics row (with a validation every ``validate_every``
        iterations and at the end); the state after it becomes the rollback point."""
        m = _floats(self.learner.step())
        clock = {k: m.pop(k) for k in CLOCK_KEYS if k in m}
        it = self.learner.iteration
        self.check_finite(it)
        row = {**m, "iteration": it}
        if it % self.scn.run.validate_every == 0 or it == self.total:
            row.update(self.validate(it))
        self.metrics.write(row)
        self.timings.add(it, clock.get("seconds"), self.elapsed())
        self.snapshot = copy.deepcopy(self.learner.state_dict())
        return m

    def iterations(self, stop: _StopRequest, bar) -> None:
        """The validation of φ₀ (a new run), then iterations up to ``total`` or a stop request,
        checkpointing every ``checkpoint_every`` iterations."""
        learner = self.learner
        if learner.iteration == 0 and not self.validation:
            self.metrics.write({"iteration": 0, **self.validate(0)})
        while learner.iteration < self.total and not stop.requested:
            m = self.iterate()
            bar.update(1)
            bar.set_postfix(reward=f"{m.get('reward', float('nan')):.1f}",
                            val=f"{self.last_val:.1f}", refresh=False)
            if learner.iteration % self.scn.run.checkpoint_every == 0 \
                    and learner.iteration < self.total:
                self.save(stop)

    def loop(self, stop: _StopRequest, progress: bool) -> None:
        """``iterations``, then save.  A ``KeyboardInterrupt`` inside an iteration first
        restores the learner to the last completed one."""
        with stop.shield():
            bar = tqdm(total=self.total, initial=min(self.learner.iteration, self.total),
                       desc=f"train {self.algo}", unit="it", disable=not progress,
                       dynamic_ncols=True, file=sys.stderr)
        try:
            try:
                self.iterations(stop, bar)
            except KeyboardInterrupt:
                with stop.shield():
                    self.learner.load_state_dict(self.snapshot)
                    stop.requested = True
                    self.validation = [v for v in self.validation
                                       if v["iteration"] <= self.learner.iteration]
            self.save(stop)
        finally:
            bar.close()
            self.metrics.close()


# ------------------------------------------------------------------------------ command line
def run(args: argparse.Namespace) -> int:
    """``uavswarm train SCENARIO --algo A ...`` (``scenarios.cli``): the run into ``--out``
    (default ``runs/<scenario>/<algo>``), its training figure ``training.png``, a summary
    line."""
    scn = load_scenario(args.scenario, args.overrides, args.preset)
    out = args.out or Path("runs", scn.name, args.algo)
    if args.intruder_mix is not None and args.intruder_policy is None:
        raise ConfigError("--intruder-mix needs --intruder-policy")
    check_learner_settings(scn, args.algo)  # before the folder exists: a refusal writes nothing
    with hold(out):
        res = train(scn, args.algo, out, iterations=args.iterations, seed=args.seed,
                    resume=args.resume, progress=not args.quiet, log=print,
                    threads=requested_threads(args.threads),
                    intruder_policy=args.intruder_policy, intruder_mix=args.intruder_mix)
        try:
            plots.training_figure(read_metrics(out / "metrics.jsonl"), out / "training.png",
                                  title=f"{args.algo} on {scn.name}",
                                  xlabel="meta-iteration" if args.algo in META_ALGOS
                                  else "iteration")
        except OSError as e:
            raise ConfigError(f"{os_error(e)}; the training itself is complete "
                              f"({out / 'checkpoint.pt'}, {out / 'metrics.jsonl'}): rerun "
                              "the command with --resume to draw the figure") from None
    last = res.validation[-1] if res.validation else {}
    val = (f"; last validation (iteration {last['iteration']}): reward "
           f"{last['val_reward']:.1f} adapted, {last['val_reward_no_update']:.1f} without "
           "update" if last else "")
    print(f"trained {args.algo} for {res.iterations} iterations in {res.seconds:.1f} s{val}")
    print(f"wrote {out / 'checkpoint.pt'}, {out / 'metrics.jsonl'}, {out / 'metrics.csv'}, "
          f"{out / 'training.png'}")
    return 0

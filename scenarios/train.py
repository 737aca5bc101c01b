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
``intruders.pt`` ...       the learner's other policies (``extra_policies()``), saved before
                           ``checkpoint.pt``: with ``--algo pursuit`` the learned intruders'
``events.*``               TensorBoard scalars, when ``torch.utils.tensorboard`` imports
=========================  ======================================================================

Resumption is bit-exact: a learner's iteration n draws its randomness from ``(seed, n)`` (see
``agents.learners.base``) and the validation from a fixed seed, so a run stopped and resumed
from its checkpoint produces the same φ and the same metrics as an uninterrupted one (on the
same machine and thread count).  Metric rows past the checkpoint (from a run that was killed)
are dropped on resumption, and so is a torn last line (the row a killed writer was appending),
with a warning; any other unreadable line is an error naming the file and the line.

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

from uavswarm.config import ConfigError
from uavswarm.tasks import Task, load_tasks, save_tasks

from .runfolder import check_outputs, hold, replacing, write_text
from .scenario import TASK_SETS, TRAIN_ALGOS, Scenario, dump_toml

CHECKPOINT = "checkpoint.pt"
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
    (``train_intruders``, ``train_collision_scale`` change only what it trains in)."""
    from agents.adapt import evaluate
    run = scn.run
    out = {}
    phi = learner.collector_params() if hasattr(learner, "collector_params") else learner.phi
    world = scn.world.replace(knows_center=learner.cfg.knows_center)  # not the training world
    for suffix, updates in (("", run.validation_updates), ("_no_update", 0)):
        res = evaluate(world, tasks, phi, updates=updates,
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


def checkpoint_meta(scn: Scenario, algo: str, learner, iterations: int, extra: dict) -> dict:
    return {"algo": algo, "iteration": int(learner.iteration), "iterations": int(iterations),
            "train_config": learner.tc.to_dict(), "scenario_name": scn.name,
            "preset": scn.preset, "tasks_seed": scn.tasks.seed, **extra}


def train(scn: Scenario, algo: str, out: str | Path, *, iterations: int | None = None,
          seed: int | None = None, resume: bool = False, progress: bool = True,
          log: Callable[[str], None] = print, make_learner=None,
          intruder_policy: str | None = None, intruder_mix: float | None = None
          ) -> TrainResult:
    """Train ``algo`` on ``scn`` into ``out`` (see the module docstring), holding ``out``
    (``scenarios.runfolder.hold``) from the checks to the last write.

    Args:
        iterations: total iterations (default ``[train] iterations``, or
            ``vanilla_iterations`` for vanilla); on resumption the run continues up to it.
        seed: the learner's seed (default ``[train] seed``).
        resume: continue from ``out/checkpoint.pt``.
        make_learner: the learner factory (default ``agents.learners.make_learner``; tests).
        intruder_policy: the intruders the learner trains among (``--intruder-policy``: a
            spec of ``scenarios.intruder_policy``; default the world's random walk), in a
            fraction ``intruder_mix`` of the training episodes (``agents.mixture``; default 1:
            all); validation keeps the random walk.  Both are kept in the checkpoint's meta,
            and a run resumes only with the same.

    Raises ``TrainingInterrupted`` after saving a checkpoint on Ctrl-C or SIGTERM, and
    ``TrainingDiverged`` when an iteration produces non-finite parameters.
    """
    out = Path(out)
    total = _check_request(scn, algo, out, iterations, resume)
    with hold(out, log=log):
        run = _start(scn, algo, out, total, seed, resume, log, make_learner,
                     (intruder_policy, intruder_mix))
        with _stop_on_signals(log) as stop:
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
                          "(e.g. collectors = \"fomaml\"; see docs/model.md §7)")
    total = scn.run.iterations_for(algo) if iterations is None else int(iterations)
    if total < 0:
        raise ConfigError(f"--iterations must be >= 0, got {total}")
    ckpt_path = out / CHECKPOINT
    if resume and not ckpt_path.is_file():
        raise ConfigError(f"--resume: no checkpoint at {ckpt_path}")
    _check_fresh(out, resume)
    return total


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


def _training_intruders(scn: Scenario, spec: str | None, mix: float | None):
    """The ``intruders`` a learner is built with for ``--intruder-policy spec`` (in a fraction
    ``mix`` of the episodes), and the meta entries that record them."""
    if spec is None:
        return None, {}
    from agents.mixture import EpisodeMixture

    from .intruder_policy import load_intruder_policy
    policy = load_intruder_policy(spec, scn.world).policy
    if mix is not None and mix < 1 or policy is None:
        from agents.protocol import RandomWalkPolicy
        policy = EpisodeMixture(scn.world, policy or RandomWalkPolicy(scn.world),
                                1.0 if mix is None else mix)
    return policy, {"intruder_policy": spec, "intruder_mix": 1.0 if mix is None else mix}


def _start(scn: Scenario, algo: str, out: Path, total: int, seed: int | None, resume: bool,
           log: Callable[[str], None], make_learner, intruders=(None, None)) -> _Run:
    """Inside the held folder: the checks that read it, then the learner (resumed if asked),
    the task sets, ``scenario.toml`` and the metrics (the rows up to the checkpoint kept)."""
    from agents.learners import LEARNERS
    if make_learner is None:
        from agents.learners import make_learner
    _check_fresh(out, resume)
    scenario_text = _scenario_text(scn, out)
    jsonl = out / "metrics.jsonl"
    rows = read_metrics(jsonl, log) if resume and jsonl.is_file() else []
    tc = scn.train_config(algo, seed=seed)
    sets = prepare_tasks(scn, out, check_existing=resume)
    groups = {"groups": scn.agent_groups()} if algo == "agents" else {}
    policy, imeta = _training_intruders(scn, *intruders)
    if policy is not None:
        groups["intruders"] = policy
    learner = make_learner(scn.world, sets[LEARNERS[algo].task_set], tc, **groups)
    prior_seconds = 0.0
    if resume:
        prior_seconds = _resume(learner, out / CHECKPOINT, scn, algo, imeta)
        log(f"resuming {algo} from iteration {learner.iteration} of {total} "
            f"({out / CHECKPOINT})")
    if scenario_text is not None:
        write_text(out / "scenario.toml", scenario_text)
    metrics = MetricsLog(out, [r for r in rows if r.get("iteration", 0) <= learner.iteration])
    return _Run(scn, algo, out, total, learner, sets["validation"], prior_seconds, metrics,
                saved_at=learner.iteration if resume else None, meta=imeta)


def _with_defaults(kind, table):
    """A stored table read back through its settings class: keys that a run made before an
    option existed lacks take the option's default (which is the behaviour it ran with), so
    such runs still resume; an unreadable table is returned as it is (and then differs)."""
    try:
        return kind.from_dict(table).to_dict()
    except (ConfigError, TypeError, AttributeError):
        return table


def _resume(learner, ckpt_path: Path, scn: Scenario, algo: str, imeta: dict) -> float:
    """Restore ``learner`` from the checkpoint of the run being resumed, after checking that it
    is a run of the same algo, [train] configuration, [world] and [tasks]; returns the training
    seconds the run had taken."""
    from agents.checkpoint import load_checkpoint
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
    return float(meta.get("train_seconds", 0.0))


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
                 saved_at: int | None = None, meta: dict | None = None) -> None:
        self.scn, self.algo, self.out, self.total, self.learner = scn, algo, out, total, learner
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
        from agents.checkpoint import save_checkpoint
        learner, scenario = self.learner, self.scn.to_dict()
        meta = checkpoint_meta(self.scn, self.algo, learner, self.total,
                               {**self.meta, "train_seconds": self.elapsed(),
                                "validation": self.validation})
        with stop.shield():
            for name, (spec, params, extra) in learner.extra_policies().items():
                save_checkpoint(self.out / name, spec=spec, cfg=learner.cfg, params=params,
                                scenario=scenario, meta={**meta, **extra})
            save_checkpoint(self.ckpt_path, spec=learner.spec, cfg=learner.cfg,
                            params=learner.phi, learner_state=learner.state_dict(),
                            scenario=scenario, meta=meta)
        self.saved_at = learner.iteration

    def validate(self, iteration: int) -> dict[str, float]:
        v = validate(self.learner, self.val_tasks, self.scn)
        self.validation.append({"iteration": iteration, **v})
        self.last_val = v["val_reward"]
        return v

    def check_finite(self, iteration: int) -> None:
        """``TrainingDiverged`` when the learner's parameters (φ and its other policies) hold
        a NaN or an infinity after ``iteration``."""
        from agents.checkpoint import non_finite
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
        it = self.learner.iteration
        self.check_finite(it)
        row = {**m, "iteration": it, "wall": self.elapsed()}
        if it % self.scn.run.validate_every == 0 or it == self.total:
            row.update(self.validate(it))
        self.metrics.write(row)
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
        from tqdm import tqdm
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

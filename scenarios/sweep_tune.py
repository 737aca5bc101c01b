"""The Ray Tune side of ``uavswarm sweep``: the Tuner, new or restored, and the progress line.

Ray at its top: an optional module, imported by :func:`scenarios.sweep.run_sweep` only once Ray
is connected (``scenarios.sweep_ray``: Ray reads ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER`` when it is
imported).

Every cell is one trial of one ``tune.grid_search`` over the cells' configurations, with
``--cpus-per-trial`` CPUs (``tune.with_resources``), named and foldered by its cell id; the
trainable is ``scenarios.sweep_cells.run_cell`` with the command line it runs the cell's
commands through (``tune.with_parameters``).  The
experiment is ``OUT/tune/<command>-<hash>`` (Tune's ``storage_path`` is ``OUT/tune``): when
``Tuner.can_restore`` finds it, ``Tuner.restore(..., resume_errored=True)`` continues it —
Tune starts the trials that had not terminated and retries the ones that errored, and keeps
the terminated ones.  ``FailureConfig(max_failures)`` retries a trial that raises.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ray import tune
from ray.tune import Callback

from .sweep_cells import CommandLine, run_cell
from .sweep_spec import SweepSpec


def trial_name(trial) -> str:
    """A trial's name and folder: its cell id (``s3_world.intruders=5``)."""
    return trial.config["cell"]["id"]


def _clock(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress(Callback):
    """One line per finished or failed cell, and every ``every`` seconds: cells done (and how
    many of them were already done before this run), running, failed, waiting; the elapsed
    time and, once a cell has been computed in this run, an estimate of the time left (the
    cells left at this run's rate of computed cells)."""

    def __init__(self, total: int, every: float = 30.0) -> None:
        self.total, self.every = total, every
        self.setup()

    def setup(self, **info: Any) -> None:  # called again when a restored sweep starts
        self.t0 = self.last = time.monotonic()
        self.done: set[str] = set()
        self.failed: set[str] = set()
        self.computed = 0
        self.before = 0

    def on_trial_complete(self, iteration: int, trials: list, trial, **info: Any) -> None:
        result = trial.last_result or {}
        (self.done if result.get("status") == "done" else self.failed).add(trial.trial_id)
        if result.get("skipped"):
            self.before += 1
        else:
            self.computed += 1
        self.line(trials)

    def on_trial_error(self, iteration: int, trials: list, trial, **info: Any) -> None:
        self.failed.add(trial.trial_id)
        self.line(trials)

    def on_step_end(self, iteration: int, trials: list, **info: Any) -> None:
        if time.monotonic() - self.last >= self.every:
            self.line(trials)

    def line(self, trials: Sequence) -> None:
        for t in trials:  # a restored sweep's terminated trials, counted once
            if t.status == "TERMINATED" and t.trial_id not in self.done | self.failed:
                ok = (t.last_result or {}).get("status", "done") == "done"
                (self.done if ok else self.failed).add(t.trial_id)
                self.before += ok
        now = time.monotonic()
        self.last = now
        ended = self.done | self.failed
        running = sum(t.status == "RUNNING" and t.trial_id not in ended for t in trials)
        left = self.total - len(self.done) - len(self.failed)
        eta = (f", about {_clock(left * (now - self.t0) / self.computed)} left"
               if self.computed and left else "")
        print(f"sweep {_clock(now - self.t0)}: {len(self.done)}/{self.total} done"
              f"{f' ({self.before} from before)' if self.before else ''}, {running} running, "
              f"{len(self.failed)} failed, {max(left - running, 0)} waiting{eta}", flush=True)


def fit(spec: SweepSpec, configs: Sequence[dict], command_line: CommandLine, *,
        cpus_per_trial: int, max_failures: int, progress: bool,
        log: Callable[[str], None] = print) -> dict[str, str]:
    """Run (or continue) the sweep's Tune experiment, each cell's commands run through
    ``command_line``; returns ``{cell id: error}`` of the trials that ended in an error."""
    storage = spec.out / "tune"
    name = spec.experiment_name(cpus_per_trial, max_failures, progress)
    path = storage / name
    trainable = tune.with_resources(tune.with_parameters(run_cell, command_line=command_line),
                                    {"cpu": cpus_per_trial})
    tuner = _restored(path, trainable, log)
    if tuner is None:
        tuner = tune.Tuner(
            trainable, param_space={"cell": tune.grid_search(list(configs))},
            tune_config=tune.TuneConfig(trial_name_creator=trial_name,
                                        trial_dirname_creator=trial_name),
            run_config=tune.RunConfig(
                name=name, storage_path=str(storage), verbose=0,
                failure_config=tune.FailureConfig(max_failures=max_failures),
                callbacks=[Progress(len(configs))] if progress else []))
    # restoring a sweep warns about every trial that had not reported yet: the cells say it
    logging.getLogger("ray.tune.analysis.experiment_analysis").setLevel(logging.ERROR)
    grid = tuner.fit()
    return {r.config["cell"]["id"]: _one_line(r.error) for r in grid if r.error is not None}


def _restored(path: Path, trainable, log: Callable[[str], None]) -> tune.Tuner | None:
    """The experiment at ``path`` restored, or None (and its folder removed) when there is
    none to restore: never started, killed before Tune saved its state, or unreadable.  The
    cells it had finished are kept either way: they skip themselves."""
    if tune.Tuner.can_restore(path):
        try:
            tuner = tune.Tuner.restore(str(path), trainable, resume_errored=True)
        except Exception as e:  # whatever Tune fails on: start anew
            log(f"sweep: cannot continue the Tune experiment {path} ({e}); starting it anew")
        else:
            log(f"sweep: continuing the Tune experiment {path}")
            return tuner
    shutil.rmtree(path, ignore_errors=True)
    return None


def _one_line(error: BaseException) -> str:
    """The last line of a trial's error that says what went wrong (Ray wraps the cell's
    exception with its traceback)."""
    lines = [ln.strip() for ln in str(error).splitlines() if ln.strip()]
    named = [ln for ln in lines if "CellFailed" in ln or "CellBusy" in ln
             or "Error" in ln.split(":")[0]]
    return (named or lines or [type(error).__name__])[-1]


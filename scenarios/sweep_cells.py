"""One cell of a sweep, run here and now: its command lines, its folder, its record.

A cell runs the project's own command lines in-process, exactly as they would be typed
(:func:`cell_argvs`), through the ``command_line`` it is given (``scenarios.cli.main``), its
stdout and stderr into ``OUT/cells/<cell>/cell.log``.  One that ends well writes ``cell.json``
(``status: done``), the mark that it is finished: a cell started again skips itself when it
finds that mark, and otherwise continues from its checkpoints.  A cell whose command rejects its
input (exit code 2) is recorded as failed; one whose folder another uavswarm process holds
waits for it up to :data:`BUSY_WAIT` seconds, then raises :class:`CellBusy`; any other failure
raises :class:`CellFailed` (Tune retries both).  :func:`run_cell` is the Ray Tune trainable
around :func:`execute_cell`.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import shlex
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from .runfolder import BUSY, RunFolderBusy, hold
from .sweep_results import headline
from .sweep_spec import Cell, SweepError, SweepSpec
from .train import CHECKPOINT

DONE = "cell.json"
"""A cell's mark of completion (and its record: argv, seconds, threads, host, status)."""
LOG = "cell.log"
BUSY_WAIT = 60.0
"""Seconds a cell waits for its folder while another process holds it (polling every second)
before it fails as :class:`CellBusy`: about as long as a killed sweep's Ray workers take to
end."""
CommandLine = Callable[[list[str]], int]
"""What runs one ``uavswarm`` command line and returns its exit code (``scenarios.cli.main``)."""


def cell_config(spec: SweepSpec, cell: Cell, threads: int) -> dict[str, Any]:
    """What a trial receives (Tune's ``config["cell"]``): everything ``run_cell`` needs, plain
    JSON, so that it reaches a worker on another node and lands in Tune's ``params.json``."""
    return {"id": cell.id, "seed": cell.seed, "grid": list(cell.grid), "algo": cell.algo,
            "out": cell.out, "command": spec.command, "scenario": spec.scenario,
            "sets": spec.sets, "preset": spec.preset, "cell_args": spec.cell_args,
            "threads": threads, "cwd": os.getcwd()}


def cell_argvs(cfg: dict[str, Any]) -> list[list[str]]:
    """The ``uavswarm`` command lines of a cell, in order, decided when it (re)starts: ``train``
    resumes when a checkpoint is there (``reproduce`` resumes by itself)."""
    out = Path(cfg["out"])
    common = ["--out", str(out), "--quiet", *([f"--preset={cfg['preset']}"] if cfg["preset"]
                                               else [])]
    common += [f"--set={s}" for s in [*cfg["sets"], *cfg["grid"]]]
    extra = [a.replace("{seed}", str(cfg["seed"])) for a in cfg["cell_args"]]
    head = [cfg["command"], cfg["scenario"], "--seed", str(cfg["seed"])]
    if cfg["command"] != "train":
        return [head + common + extra]
    resume = ["--resume"] if (out / CHECKPOINT).is_file() else []
    return [head + ["--algo", cfg["algo"]] + common + resume + extra,
            ["evaluate", str(out / CHECKPOINT), "--out", str(out / "evaluate"), "--quiet"]]


def read_done(out: Path) -> dict[str, Any] | None:
    """A cell's ``cell.json`` when it says the cell is done, else None."""
    try:
        doc = json.loads((out / DONE).read_text())
    except (OSError, ValueError):
        return None
    return doc if doc.get("status") == "done" else None


def _commands(argvs: list[list[str]]) -> list[list[str]]:
    """Command lines without ``--resume`` (a cell's train line gets it when it restarts)."""
    return [[a for a in line if a != "--resume"] for line in argvs]


def check_not_stale(cfg: dict[str, Any]) -> None:
    """Refuse a cell folder that holds a *finished* cell of other command lines (another
    scenario, ``--preset``, ``--set`` or ``--cell-args`` into the same OUT: the cell ids name
    only seed, algo and grid point), which the sweep would otherwise skip and report as its
    own; a :class:`SweepError` naming the folder and both commands."""
    done = read_done(Path(cfg["out"]))
    if done is None or not done.get("argv"):
        return
    recorded = _commands([line[1:] for line in done["argv"]])
    wanted = _commands(cell_argvs(cfg))
    if recorded != wanted:
        shown = [" ; ".join("uavswarm " + shlex.join(a) for a in c) for c in (recorded, wanted)]
        raise SweepError(f"cell folder {cfg['out']} holds a finished cell of other settings "
                         f"(`{shown[0]}`), not this sweep's (`{shown[1]}`): give this sweep "
                         "another --out, or remove that folder")


class CellFailed(RuntimeError):
    """A cell's command exited with an error code (the message is its last error line)."""


class CellBusy(CellFailed):
    """A cell's folder (or one its command writes) is held by another uavswarm process (a
    :class:`scenarios.runfolder.RunFolderBusy`: a worker of a killed or lost run still ending,
    a command started by hand).  Not a bad input: its trial errors, so Tune retries it
    (``--max-failures``) and a rerun of the sweep tries it again."""


def _last_error(log: Path, command: str) -> str:
    lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith(f"uavswarm {command}: ")]
    return (errors or lines or ["(no output)"])[-1]


def _write_record(out: Path, cfg: dict, argvs: list[list[str]], status: str, seconds: float,
                  error: str | None = None) -> dict[str, Any]:
    doc = {"id": cfg["id"], "status": status, "error": error, "seed": cfg["seed"],
           "grid": cfg["grid"], "algo": cfg["algo"], "command": cfg["command"],
           "argv": [["uavswarm", *a] for a in argvs], "seconds": seconds,
           "threads": cfg["threads"], "host": platform.node()}
    tmp = out / (DONE + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    os.replace(tmp, out / DONE)
    return doc


def _hold_cell(out: Path, cell_id: str, wait: float) -> contextlib.ExitStack:
    """``out`` held by this process (``scenarios.runfolder.hold``, re-entrant: the cell's
    commands hold it again inside), waiting up to ``wait`` seconds while another process holds
    it; then :class:`CellBusy`, naming the folder and the holder's pid.  Returns the stack
    that releases it."""
    t_end, said = time.monotonic() + wait, False
    while True:
        stack = contextlib.ExitStack()
        try:
            stack.enter_context(hold(out))
            return stack
        except RunFolderBusy as e:
            if time.monotonic() >= t_end:
                raise CellBusy(f"cell {cell_id}: its folder {e.folder} is held by another "
                               f"uavswarm process ({e.holder}) after {wait:g} s of waiting; "
                               "retried, or run the same sweep again once it has ended") from None
            if not said:
                print(f"waiting up to {wait:g} s for {e.folder}, held by another uavswarm "
                      f"process ({e.holder})", flush=True)
                said = True
            time.sleep(min(1.0, wait))


def _run_lines(argvs: list[list[str]], command_line: CommandLine) -> tuple[int, str]:
    """Run a cell's command lines in order through ``command_line``, stopping at the first
    that fails; returns the last exit code and that command's name."""
    code, name = 0, argvs[0][0]
    for argv in argvs:
        name = argv[0]
        print(f"$ uavswarm {shlex.join(argv)}", flush=True)
        code = command_line(argv)
        if code != 0:
            break
    return code, name


def execute_cell(cfg: dict[str, Any], command_line: CommandLine) -> dict[str, Any]:
    """Run one cell here and now (no Ray needed): skip it when done, else hold its folder
    (:func:`_hold_cell`) and run its command lines through ``command_line`` with torch on
    ``cfg["threads"]`` threads, output to ``cell.log``.  Returns its record; a rejected input
    (exit code 2) is a ``failed`` record, a busy folder a :class:`CellBusy`, any other error
    raises :class:`CellFailed`."""
    out = Path(cfg["out"])
    check_not_stale(cfg)
    done = read_done(out)
    if done is not None:
        return {**done, "skipped": True}
    torch.set_num_threads(int(cfg["threads"]))
    os.environ["UAVSWARM_THREADS"] = str(cfg["threads"])  # what main() below sets again
    if os.path.isdir(cfg["cwd"]):  # relative paths in --set / --cell-args mean the driver's
        os.chdir(cfg["cwd"])
    out.mkdir(parents=True, exist_ok=True)
    with open(out / LOG, "a") as log, contextlib.redirect_stdout(log), \
            contextlib.redirect_stderr(log), _hold_cell(out, cfg["id"], BUSY_WAIT):
        done = read_done(out)  # finished meanwhile by the process that held the folder
        if done is not None:
            return {**done, "skipped": True}
        t0 = time.perf_counter()
        argvs = cell_argvs(cfg)
        code, name = _run_lines(argvs, command_line)
        seconds = time.perf_counter() - t0
        log.flush()
        if code == 0:
            return {**_write_record(out, cfg, argvs, "done", seconds), "skipped": False}
        message = _last_error(out / LOG, name)
        return _failed(out, cfg, argvs, seconds, code, name, message)


def _failed(out: Path, cfg: dict, argvs: list[list[str]], seconds: float, code: int,
            name: str, message: str) -> dict[str, Any]:
    """A cell whose command ``name`` exited with ``code``: a rejected input (2) is recorded as
    failed; a busy folder (2, :data:`scenarios.runfolder.BUSY` in its message) raises
    :class:`CellBusy`, anything else :class:`CellFailed` (both retried by Tune)."""
    if code == 2 and BUSY not in message:
        return {**_write_record(out, cfg, argvs, "failed", seconds, message), "skipped": False}
    error = CellBusy if code == 2 else CellFailed
    raise error(f"cell {cfg['id']}: uavswarm {name} exited with {code}: {message}")


def run_cell(config: dict[str, Any], command_line: CommandLine) -> None:
    """The Tune trainable (``tune.with_parameters`` gives it ``command_line``): one cell, its
    headline numbers reported once (Tune's CSV and TensorBoard logs of the trial)."""
    from ray import tune  # Ray runs this function, so Ray is there
    cfg = config["cell"]
    rec = execute_cell(cfg, command_line)
    metrics = headline(cfg["command"], Path(cfg["out"])) if rec["status"] == "done" else {}
    tune.report({**metrics, "status": rec["status"], "skipped": int(rec["skipped"]),
                 "cell_seconds": rec["seconds"]})

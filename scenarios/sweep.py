"""``uavswarm sweep``: one command over many seeds and grid points, each cell a Ray Tune trial.

A sweep is the product of ``--seeds`` (``0-9``, ``0,3,5``), of ``--algo`` (``train`` only) and of
every ``--grid TABLE.KEY=V1,V2,...`` (each value a ``--set`` literal).  Every cell runs the
project's own command line in-process (``scenarios.cli.main``), exactly as it would be typed:

==============  ===================================================================================
``reproduce``   ``uavswarm reproduce SCENARIO --seed S --out OUT/cells/<cell> --set ... --quiet``
``train``       ``uavswarm train SCENARIO --algo A --seed S --out OUT/cells/<cell> [--resume]``,
                then ``uavswarm evaluate OUT/cells/<cell>/checkpoint.pt`` (Table II protocol,
                into ``OUT/cells/<cell>/evaluate/``)
``study``       ``uavswarm study SCENARIO --seed S --out OUT/cells/<cell> ...`` (one study seed
                per cell; ``{seed}`` in ``--cell-args`` becomes the cell's seed, so a study can
                play each seed's checkpoint of a train sweep)
==============  ===================================================================================

so a cell's files are those of the direct command (its stdout and stderr go to
``OUT/cells/<cell>/cell.log``).  A cell that ends well writes ``OUT/cells/<cell>/cell.json``
(``status: done``): the mark that it is finished.

Resumption has two layers.  Tune's: the experiment lives in ``OUT/tune/<command>-<hash>/`` (the
hash names the sweep's cells and the options Tune stores), and the same sweep command restores
it (``Tuner.restore`` with ``resume_errored``), so finished trials are not started again and
interrupted or failed ones are.
The project's: a restarted cell skips itself when its ``cell.json`` says done, and otherwise
continues from its checkpoints (``reproduce`` resumes every method that has one, ``train`` gets
``--resume``), bit-exactly; so a cell loses at most ``[train] checkpoint_every`` iterations.
A cell whose command rejects its input (exit code 2: a bad grid value) is reported as failed
without retries; any other exception (a crash, a killed worker, a lost node) is retried by Tune
``--max-failures`` times and then reported.  A cell whose folder another uavswarm process holds
(``scenarios.runfolder``: a worker of a killed run still ending) is not a bad input: it waits
for the folder up to :data:`BUSY_WAIT` seconds, then fails as :class:`CellBusy`, which Tune
retries.  The other cells go on either way.

Here: the parsing, the cells, the environment that keeps a local Ray on the loopback interface
(set before Ray is imported), ``ray.init``/``ray.shutdown`` and the cleanup.  The Tuner and the
progress line are :mod:`scenarios.sweep_tune` (it imports Ray), the tables across seeds
:mod:`scenarios.sweep_results`.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib
import ipaddress
import json
import logging
import os
import platform
import re
import secrets
import shlex
import shutil
import signal
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from uavswarm.config import MAX_SEED

from .scenario import TRAIN_ALGOS, ScenarioError, parse_override

COMMANDS = ("reproduce", "train", "study")
DONE = "cell.json"
"""A cell's mark of completion (and its record: argv, seconds, threads, host, status)."""
LOG = "cell.log"
INSTALL_HINT = ('uavswarm sweep needs Ray Tune, an optional dependency: pip install -e ".[ray]" '
                '(or pip install "ray[tune]>=2.50")')
EXIT_FAILED_CELLS = 1
"""Exit code of a sweep that finished with failed cells (0: every cell done)."""
BUSY_WAIT = 60.0
"""Seconds a cell waits for its folder while another process holds it (polling every second)
before it fails as :class:`CellBusy`: about as long as a killed sweep's Ray workers take to
end."""

DESCRIPTION = f"""\
Run one command (reproduce, train + evaluate, study) over the product of --seeds, --algo
(train) and every --grid, each cell a Ray Tune trial with its own folder OUT/cells/<cell>/,
then write the results across seeds: OUT/sweep.md; for reproduce and train OUT/sweep.csv
(mean and 95 % interval across seeds per method and grid point), OUT/sweep_seeds.csv and
OUT/sweep_table2.png, for reproduce also OUT/sweep_claims.csv (in how many seeds each of the
report's claims holds); for study OUT/sweep_study.csv. Tune's logs (CSV, TensorBoard when
tensorboardX is installed) go to OUT/tune/.

Running the same command again continues the sweep: finished cells are kept, interrupted ones
continue from their checkpoints, crashed ones are tried again (a cell whose command rejects
its input stays failed; one whose folder another uavswarm process holds waits for it up to
{BUSY_WAIT:g} s, then is retried). Exit code 0: every cell done; 1: some failed; 130/143:
stopped by Ctrl-C/SIGTERM (the state is saved).

local (default): starts Ray on this machine (ray.init(), all usable cores or --cpus, nothing
  to start by hand) with RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0, which keeps every Ray process on
  127.0.0.1; its temporary files go to a fresh folder in $TMPDIR, removed at the end.
cluster: --address HOST:PORT (or RAY_ADDRESS) joins a running Ray cluster (`ray start --head`
  on one machine, `ray start --address HEAD:PORT` on the others). Every node needs this
  project installed at the same path, and OUT must be a folder every node reads and writes at
  the same path (a shared file system). A real cluster runs without
  RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0, which would keep each node on its loopback interface.
"""
EPILOG = """\
examples:
  uavswarm sweep paper --preset quick --seeds 0-3 --out runs/sweep-quick
  uavswarm sweep paper_adapt --seeds 0-9 --out runs/sweep_paper_adapt
  uavswarm sweep paper --preset quick --seeds 0-4 --grid world.intruders=1,3,5
  uavswarm sweep paper --command train --algo fomaml,joint --seeds 0-4 --out runs/sw-train
  uavswarm sweep dense_traffic --command study --seeds 0-9 \\
      --cell-args "--checkpoint runs/sw-train/cells/s{seed}_fomaml/checkpoint.pt"
  uavswarm sweep paper --seeds 0-9 --address HEAD:6379 --out /shared/sweep   (a cluster)
"""


class SweepError(ScenarioError):
    """A sweep cannot start: a bad --seeds, --grid or option, or Ray is missing."""


# ------------------------------------------------------------------------------ parsing
MAX_SEEDS = 10_000
"""The most seeds one ``--seeds`` gives (a sweep of more cells is a typo, not a plan)."""


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"0,3,5"``, ``"0-2,7"`` → the sorted distinct seeds."""
    seeds: set[int] = set()
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise SweepError(f"--seeds {text!r}: expected seeds and ranges such as 0-9 or "
                             f"0,3,5, got {part.strip()!r}")
        lo, hi = int(m[1]), int(m[2] if m[2] is not None else m[1])
        if hi < lo:
            raise SweepError(f"--seeds {text!r}: the range {lo}-{hi} goes down")
        if hi > MAX_SEED:
            raise SweepError(f"--seeds {text!r}: seed {hi} is above {MAX_SEED} (a seed is a "
                             "signed 64-bit integer)")
        if hi - lo + 1 > MAX_SEEDS - len(seeds):
            raise SweepError(f"--seeds {text!r}: more than {MAX_SEEDS} seeds")
        seeds.update(range(lo, hi + 1))
    return sorted(seeds)


def split_values(text: str) -> list[str]:
    """Split ``v1,v2,...`` at the commas outside brackets and quotes, so that a value can be
    any TOML literal a ``--set`` takes (``[50, 20]``, ``"a,b"``)."""
    out, cur, depth, quote = [], [], 0, ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def parse_grid(text: str) -> tuple[str, list[str]]:
    """``"world.intruders=1,3"`` → ``("world.intruders", ["1", "3"])``; the key
    is checked as ``--set`` checks it (a known table), the values are checked by the cells."""
    if "=" not in text:
        raise SweepError(f"--grid {text!r}: expected TABLE.KEY=V1,V2,..., e.g. "
                         "world.intruders=1,3,5")
    key, values_text = (s.strip() for s in text.split("=", 1))
    values = split_values(values_text)
    if not all(values):
        raise SweepError(f"--grid {text!r}: an empty value")
    parse_override(f"{key}={values[0]}")
    if len(set(values)) < len(values):
        raise SweepError(f"--grid {text!r}: a value repeats")
    return key, values


# ------------------------------------------------------------------------------ cells
@dataclass(frozen=True)
class Cell:
    """One trial: a seed, an algo (train only), a grid point, and the folder it writes."""

    id: str
    seed: int
    grid: tuple[str, ...]
    """The grid point as ``--set`` texts (``("world.intruders=3",)``); empty without --grid."""
    out: str
    algo: str | None = None

    @property
    def grid_label(self) -> str:
        return ", ".join(self.grid) or "(none)"


def _slug(text: str) -> str:
    """A folder-name-safe form of a grid point: the characters of ``[A-Za-z0-9._=+-]`` kept,
    the others ``_``; a long one is cut and suffixed with a hash of the whole."""
    s = re.sub(r"[^A-Za-z0-9._=+,-]", "_", text)
    if len(s) > 80:
        s = s[:70] + "~" + hashlib.sha1(text.encode()).hexdigest()[:8]
    return s


@dataclass
class SweepSpec:
    """What a sweep runs: ``command`` on ``scenario`` (a name or an absolute path) with the
    common ``sets`` and ``preset``, over ``seeds`` x ``algos`` x the ``grid``'s product."""

    scenario: str
    command: str
    seeds: list[int]
    out: Path
    grid: list[tuple[str, list[str]]] = field(default_factory=list)
    sets: list[str] = field(default_factory=list)
    preset: str | None = None
    algos: list[str] = field(default_factory=list)
    cell_args: list[str] = field(default_factory=list)

    def grid_points(self) -> list[tuple[str, ...]]:
        points: list[tuple[str, ...]] = [()]
        for key, values in self.grid:
            points = [p + (f"{key}={v}",) for p in points for v in values]
        return points

    def cells(self) -> list[Cell]:
        cells = []
        for point in self.grid_points():
            for algo in self.algos or [None]:
                for seed in self.seeds:
                    cid = "_".join([f"s{seed}", *([algo] if algo else []),
                                    *([_slug(",".join(point))] if point else [])])
                    cells.append(Cell(cid, seed, point, str(self.out / "cells" / cid), algo))
        seen: dict[str, Cell] = {}
        for c in cells:  # distinct grid values whose folder names would be one (a vs "a")
            if c.id in seen:
                raise SweepError(f"grid points {seen[c.id].grid_label!r} and {c.grid_label!r} "
                                 f"give the same cell folder {c.id!r}; write the values alike")
            seen[c.id] = c
        return cells

    def experiment_name(self, *tune_args: Any) -> str:
        """``<command>-<hash>``: the same sweep (the same cells, arguments and ``tune_args``,
        the options that Tune stores with the experiment) restores the same Tune experiment;
        another sweep into the same OUT starts its own (and still skips the cells done with
        the same command lines; :func:`check_not_stale` refuses those of others)."""
        what = {**{k: v for k, v in asdict(self).items() if k != "out"}, "tune": tune_args}
        digest = hashlib.sha1(json.dumps(what, sort_keys=True, default=str).encode())
        return f"{self.command}-{digest.hexdigest()[:10]}"

    def describe(self) -> str:
        parts = [f"uavswarm {self.command} {self.scenario}"]
        parts += [f"--algo {','.join(self.algos)}"] if self.algos else []
        parts += [f"--preset {self.preset}"] if self.preset else []
        parts += [f"--set {s}" for s in self.sets] + self.cell_args
        return " ".join(parts)


def _scenario_ref(ref: str) -> str:
    """A scenario file given by path becomes absolute (Tune starts trials in their own
    folders); a packaged name stays a name."""
    p = Path(ref)
    return str(p.resolve()) if (ref.endswith(".toml") or "/" in ref) and p.is_file() else ref


def spec_from_args(args: argparse.Namespace) -> SweepSpec:
    command = args.sweep_command
    algos = [a.strip() for a in args.algo.split(",")] if args.algo else []
    if command == "train" and not algos:
        raise SweepError("--command train needs --algo (one or more of "
                         f"{', '.join(TRAIN_ALGOS)}, comma-separated)")
    if command != "train" and algos:
        raise SweepError(f"--algo applies to --command train only (got --command {command})")
    bad = [a for a in algos if a not in TRAIN_ALGOS]
    if bad:
        raise SweepError(f"--algo {bad[0]!r}: expected one of {', '.join(TRAIN_ALGOS)}")
    for o in args.overrides:
        parse_override(o)
    grid = [parse_grid(g) for g in args.grid]
    keys = [k for k, _ in grid]
    if len(set(keys)) < len(keys):
        raise SweepError("--grid: a key appears twice; give all its values in one --grid")
    out = (args.out or Path("runs", Path(args.scenario).stem, "sweep")).resolve()
    return SweepSpec(scenario=_scenario_ref(args.scenario), command=command,
                     seeds=parse_seeds(args.seeds), out=out, grid=grid,
                     sets=list(args.overrides), preset=args.preset, algos=algos,
                     cell_args=shlex.split(args.cell_args or ""))


def check_spec(spec: SweepSpec) -> None:
    """Refuse, before Ray starts, a sweep of which no cell could run: each grid point's
    scenario is loaded as its cells load it (``spec.scenario``, ``--preset``, the common
    ``--set`` then the point's); when none loads (an unknown key, e.g. ``train.entropy_coef``
    for ``train.loss.entropy_coef``), the first error is a ``SweepError``, and so is a
    reproduce of a scenario whose results it cannot gather (``[agents] opponents``).  A
    point that fails alone stays a failed cell (reported, the others run).  The first cell's
    command lines are parsed by ``uavswarm``'s own parser, so a bad ``--cell-args`` is
    refused too."""
    import io

    from uavswarm.config import ConfigError

    from .cli import build_parser
    from .scenario import load_scenario
    errors = []
    for point in spec.grid_points():
        try:
            scn = load_scenario(spec.scenario, [*spec.sets, *point], spec.preset)
        except ConfigError as e:
            errors.append(f"{e}" + (f" (grid point {', '.join(point)})" if point else ""))
            continue
        if spec.command == "reproduce" and scn.agents.get("opponents"):
            raise SweepError(f"scenario {scn.name!r} ([agents] opponents: intruders that "
                             "meta-learn) writes a study table that a sweep does not gather "
                             "across seeds; run `uavswarm reproduce` per seed")
    if len(errors) == len(spec.grid_points()):
        raise SweepError(f"no cell of this sweep can run: {errors[0]}")
    for argv in cell_argvs(cell_config(spec, spec.cells()[0], 1)):
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err):
                build_parser().parse_args(argv)
        except SystemExit:
            last = (err.getvalue().strip().splitlines() or ["(no message)"])[-1]
            raise SweepError(f"a cell's command line `uavswarm {shlex.join(argv)}` does not "
                             f"parse: {last}") from None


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
    from .train import CHECKPOINT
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
    from .runfolder import RunFolderBusy, hold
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


def _run_lines(argvs: list[list[str]]) -> tuple[int, str]:
    """Run a cell's command lines in order, stopping at the first that fails; returns the
    last exit code and that command's name."""
    from .cli import main
    code, name = 0, argvs[0][0]
    for argv in argvs:
        name = argv[0]
        print(f"$ uavswarm {shlex.join(argv)}", flush=True)
        code = main(argv)
        if code != 0:
            break
    return code, name


def execute_cell(cfg: dict[str, Any]) -> dict[str, Any]:
    """Run one cell here and now (no Ray needed): skip it when done, else hold its folder
    (:func:`_hold_cell`) and run its command lines with torch on ``cfg["threads"]`` threads,
    output to ``cell.log``.  Returns its record; a rejected input (exit code 2) is a
    ``failed`` record, a busy folder a :class:`CellBusy`, any other error raises
    :class:`CellFailed`."""
    out = Path(cfg["out"])
    check_not_stale(cfg)
    done = read_done(out)
    if done is not None:
        return {**done, "skipped": True}
    import torch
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
        code, name = _run_lines(argvs)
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
    from .runfolder import BUSY
    if code == 2 and BUSY not in message:
        return {**_write_record(out, cfg, argvs, "failed", seconds, message), "skipped": False}
    error = CellBusy if code == 2 else CellFailed
    raise error(f"cell {cfg['id']}: uavswarm {name} exited with {code}: {message}")


def run_cell(config: dict[str, Any]) -> None:
    """The Tune trainable: one cell, its headline numbers reported once (Tune's CSV and
    TensorBoard logs of the trial)."""
    from ray import tune

    from .sweep_results import headline
    cfg = config["cell"]
    rec = execute_cell(cfg)
    metrics = headline(cfg["command"], Path(cfg["out"])) if rec["status"] == "done" else {}
    tune.report({**metrics, "status": rec["status"], "skipped": int(rec["skipped"]),
                 "cell_seconds": rec["seconds"]})


# ------------------------------------------------------------------------------ Ray
LOOPBACK_VAR = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
"""Set to 0, Ray takes 127.0.0.1 as this node's address: every process it starts binds and
connects there only (``ray._private.services.get_node_ip_address``)."""


def is_loopback(address: str) -> bool:
    """Whether a Ray address (``HOST:PORT``, ``ray://HOST:PORT``) names this machine's
    loopback interface."""
    host = address.split("://", 1)[-1].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@contextlib.contextmanager
def ray_environment(address: str | None, tmp: str | None):
    """The environment a sweep's Ray runs in, restored afterwards.  Local or on a loopback
    address: ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` (unless set).  Always: no usage
    statistics sent (``RAY_USAGE_STATS_ENABLED=0`` unless set), Tune's own output off (the
    progress line replaces it).  Local: Ray's temporary files
    in ``tmp`` (``RAY_TMPDIR``), and its token authentication kept on with a fresh token in
    ``tmp`` instead of ``~/.ray/auth_token`` (unless a token or mode is set)."""
    saved = dict(os.environ)
    try:
        if address is None or is_loopback(address):
            os.environ.setdefault(LOOPBACK_VAR, "0")
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # verbose=0 then prints nothing
        if tmp is not None:
            os.environ["RAY_TMPDIR"] = tmp
            if not {"RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH", "RAY_AUTH_MODE"} & set(os.environ):
                token = Path(tmp, "auth_token")
                token.write_text(secrets.token_hex(32))
                token.chmod(0o600)
                os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def import_ray(loopback: bool):
    """``ray`` (with Tune), or the one-line error saying how to install it; on a loopback run,
    refused when Ray was imported before ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` was set."""
    try:
        import ray
        importlib.import_module("ray.tune")  # the extra's half that a bare ray lacks
    except ImportError:
        raise SweepError(INSTALL_HINT) from None
    from ray._private import ray_constants
    if loopback and getattr(ray_constants, "ENABLE_RAY_CLUSTER", False):
        raise SweepError(f"Ray would bind this machine's network address: set {LOOPBACK_VAR}=0 "
                         "before Ray is imported (or join a cluster with --address)")
    return ray


def usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


def _init_ray(ray, address: str | None, cpus: int | None, tmp: str | None) -> None:
    quiet = {"logging_level": logging.WARNING, "log_to_driver": False}
    if address is not None:
        ray.init(address=address, **quiet)
    else:
        ray.init(address="local", num_cpus=cpus or usable_cores(), _temp_dir=tmp,
                 include_dashboard=False, **quiet)


@contextlib.contextmanager
def _sigterm_stops_tune():
    """SIGTERM becomes Ctrl-C while Tune runs, which stops the trials, saves the experiment's
    state and returns; yields the list the signal's number is appended to."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():  # no signals there
        yield received
        return

    def on_term(signum, frame):
        received.append(signum)
        signal.raise_signal(signal.SIGINT)

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        yield received
    finally:
        signal.signal(signal.SIGTERM, previous)


def collect(spec: SweepSpec, cells: list[Cell], errors: dict[str, str]) -> list:
    """Every cell's state from its folder (``cell.json``) and Tune's errors, numbers loaded."""
    from .sweep_results import CellResult, load_cell
    results = []
    for c in cells:
        try:
            rec = json.loads((Path(c.out) / DONE).read_text())
        except (OSError, ValueError):
            rec = {}
        status = rec.get("status") or ("failed" if c.id in errors else "unfinished")
        res = CellResult(c.id, c.seed, c.grid_label, c.algo, Path(c.out), status,
                         rec.get("seconds"), rec.get("error") or errors.get(c.id))
        results.append(load_cell(spec.command, res) if status == "done" else res)
    return results


SESSION = ".ray-session.json"
"""In OUT while a local sweep runs: its Ray temp folder (what a killed sweep leaves behind)."""


def _ours(tmp: str) -> list[int]:
    """The processes (of this user) that run with ``RAY_TMPDIR=tmp`` in their environment or
    hold a file open under ``tmp``: the Ray processes of the session whose temp folder that is,
    and no other (the raylet starts Ray's dashboard and runtime-env agents without
    ``RAY_TMPDIR``; they are found by their logs, which they keep open there)."""
    tag, root, pids = f"RAY_TMPDIR={tmp}".encode(), tmp.rstrip("/") + "/", []
    for proc in Path("/proc").glob("[0-9]*"):
        with contextlib.suppress(OSError):
            if tag in (proc / "environ").read_bytes().split(b"\0") or _holds(proc, root):
                pids.append(int(proc.name))
    return [p for p in pids if p != os.getpid()]


def _holds(proc: Path, root: str) -> bool:
    """Whether process ``proc`` (a ``/proc/<pid>`` folder) has a file open under ``root``."""
    for fd in (proc / "fd").iterdir():
        with contextlib.suppress(OSError):
            if os.readlink(fd).startswith(root):
                return True
    return False


def _running(pid: int) -> bool:
    """Whether a process exists and is not a zombie (one that exited writes nothing more)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def _is_session_folder(path: str) -> bool:
    """Is ``path`` a temp folder that ``local_session`` makes (``uavswarm-ray-*`` directly in
    the temp directory)?  A record naming anything else (copied, edited, stale) is ignored, so
    that cleaning up never kills processes or removes files outside such a folder."""
    p = Path(path)
    return (p.name.startswith("uavswarm-ray-") and p.parent == Path(tempfile.gettempdir())
            and p.is_dir() and not p.is_symlink())


def _end_session(tmp: str, wait: float = 10.0) -> None:
    """Stop what is left of a local Ray session (after ``ray.shutdown``, processes still
    exiting; after a killed sweep, Ray's agents for up to about a minute), wait until they
    have ended, then remove its temp folder (again while they were still writing to it)."""
    pids = _ours(tmp)
    for pid in pids:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    t_end = time.monotonic() + wait
    while any(_running(p) for p in pids) and time.monotonic() < t_end:
        time.sleep(0.05)
    for _ in range(20):
        shutil.rmtree(tmp, ignore_errors=True)
        if not os.path.exists(tmp):
            break
        time.sleep(0.1)


@contextlib.contextmanager
def local_session(out: Path, local: bool):
    """One sweep at a time in ``out`` (an exclusive ``flock`` on ``out/.sweep.lock``, released
    by the kernel however the sweep ends); for a local Ray, a fresh temp folder, recorded in
    ``out/.ray-session.json`` so that the next sweep cleans up after a killed one."""
    import fcntl
    fh = open(out / ".sweep.lock", "a")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.close()
        raise SweepError(f"another sweep is running into {out}") from None
    record, tmp = out / SESSION, None
    try:
        with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
            left = json.loads(record.read_text())["tmp"]
            if _is_session_folder(left):  # never act on a record pointing anywhere else
                _end_session(left)
        if local:
            tmp = tempfile.mkdtemp(prefix="uavswarm-ray-")
            record.write_text(json.dumps({"tmp": tmp, "pid": os.getpid()}) + "\n")
        yield tmp
    finally:
        if tmp is not None:
            _end_session(tmp)
        record.unlink(missing_ok=True)
        fh.close()


def run_sweep(spec: SweepSpec, *, address: str | None = None, cpus: int | None = None,
              cpus_per_trial: int = 1, max_failures: int = 2, progress: bool = True,
              argv: list[str] | None = None, log=print) -> int:
    """Run (or continue) a sweep and write its results; returns the exit code: 0 every cell
    done, 1 some failed, 130 (Ctrl-C) or 143 (SIGTERM) stopped with cells unfinished."""
    cells = spec.cells()
    configs = [cell_config(spec, c, cpus_per_trial) for c in cells]
    for cfg in configs:  # before Ray starts: a done cell of other settings is refused
        check_not_stale(cfg)
    spec.out.mkdir(parents=True, exist_ok=True)
    where = f"the Ray cluster at {address}" if address else "a local Ray"
    log(f"sweep: {len(cells)} cells of `{spec.describe()}` on {where}, into {spec.out}")
    t0 = time.perf_counter()
    with local_session(spec.out, address is None) as tmp, ray_environment(address, tmp):
        ray = import_ray(loopback=address is None or is_loopback(address))
        from . import sweep_tune
        _init_ray(ray, address, cpus, tmp)
        try:
            with _sigterm_stops_tune() as term:  # after ray.init, which sets its own
                errors = sweep_tune.fit(spec, configs, cpus_per_trial=cpus_per_trial,
                                        max_failures=max_failures, progress=progress, log=log)
        finally:
            ray.shutdown()
    return _finish(spec, cells, errors, time.perf_counter() - t0, argv, term, log)


def _finish(spec: SweepSpec, cells: list[Cell], errors: dict[str, str], wall: float,
            argv: list[str] | None, term: list[int], log) -> int:
    from .sweep_results import write_results
    results = collect(spec, cells, errors)
    counts = {s: sum(r.status == s for r in results) for s in ("done", "failed", "unfinished")}
    cmd = "uavswarm " + shlex.join(argv) if argv else "(library call)"
    grid = "; ".join(f"{k} = {', '.join(v)}" for k, v in spec.grid) or "none"
    header = [f"# Sweep: `{spec.command}` of `{spec.scenario}` across seeds", "",
              f"- command: `{cmd}`",
              f"- each cell: `{spec.describe()} --seed S` + its grid point, into "
              f"`{spec.out / 'cells'}/<cell>/`",
              f"- seeds: {' '.join(map(str, spec.seeds))}; grid: "
              f"{grid}",
              f"- cells: {counts['done']} done, {counts['failed']} failed, "
              f"{counts['unfinished']} unfinished, of {len(results)}; "
              f"this run's wall time {wall:.1f} s"]
    write_results(spec.out, spec.command, header, results)
    for r in results:
        if r.status == "failed":
            log(f"sweep: cell {r.id} failed: {r.error}")
    log(f"sweep: {counts['done']} of {len(results)} cells done, {counts['failed']} failed, "
        f"{counts['unfinished']} unfinished in {wall:.1f} s; wrote {spec.out / 'sweep.md'}, "
        f"{spec.out / 'sweep.csv'}")
    if counts["unfinished"]:
        log("sweep: stopped; run the same command again to continue")
        return 143 if term else 130
    return EXIT_FAILED_CELLS if counts["failed"] else 0


# ------------------------------------------------------------------------------ command line
def add_parser(sub) -> argparse.ArgumentParser:
    """Register ``uavswarm sweep`` on the subparsers ``sub`` of ``scenarios.cli``."""
    p = sub.add_parser("sweep", help="one command over seeds x grid points on Ray Tune",
                       description=DESCRIPTION, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario name or .toml path")
    p.add_argument("--seeds", required=True, metavar="LIST",
                   help="the cells' seeds (each command's --seed): 0-9, 0,3,5 or 0-2,7")
    p.add_argument("--command", dest="sweep_command", choices=COMMANDS, default="reproduce",
                   help="what each cell runs (default reproduce; train also evaluates)")
    p.add_argument("--algo", default=None, metavar="A[,B...]",
                   help="--command train: the learners, one cell per algo and seed")
    p.add_argument("--grid", action="append", default=[], metavar="TABLE.KEY=V1,V2,...",
                   help="one axis of the grid: a --set key and its values (repeatable; the "
                        "cells are the product of every axis, the seeds and the algos)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="TABLE.KEY=VALUE", help="a --set given to every cell (repeatable)")
    p.add_argument("--preset", default=None, metavar="NAME",
                   help="the [reproduce.NAME] preset of every cell, e.g. quick")
    p.add_argument("--cell-args", default=None, metavar="ARGS",
                   help="more arguments for each cell's command, one string ({seed}: the "
                        "cell's seed), e.g. \"--checkpoint runs/x/s{seed}/checkpoint.pt\"")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="the sweep's folder (default runs/<scenario>/sweep)")
    p.add_argument("--address", default=None, metavar="HOST:PORT",
                   help="join this running Ray cluster (default: $RAY_ADDRESS, else a local "
                        "Ray started for this sweep, on 127.0.0.1; 'local' is that too)")
    p.add_argument("--cpus", type=int, default=None,
                   help="local Ray only: the cores it may use (default all usable)")
    p.add_argument("--cpus-per-trial", type=int, default=1, metavar="N",
                   help="cores per cell, also its torch threads (default 1: one cell per core)")
    p.add_argument("--max-failures", type=int, default=2, metavar="N",
                   help="retries of a cell that crashes or loses its worker (default 2)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_sweep)
    return p


def ray_address(given: str | None) -> str | None:
    """The cluster to join: ``--address``, else ``$RAY_ADDRESS``, else None (a local Ray
    started for this sweep, on 127.0.0.1).  Ray's own ``local`` ("start a new local cluster")
    is that local Ray too: passed on, Ray would start one on the machine's network address,
    outside the loopback rule of :func:`ray_environment`."""
    address = given or os.environ.get("RAY_ADDRESS") or None
    return None if address is not None and address.strip().lower() == "local" else address


def cmd_sweep(args: argparse.Namespace) -> int:
    spec = spec_from_args(args)
    check_spec(spec)
    if args.cpus_per_trial < 1 or (args.cpus is not None and args.cpus < 1):
        raise SweepError("--cpus and --cpus-per-trial must be >= 1")
    if args.max_failures < 0:
        raise SweepError(f"--max-failures must be >= 0, got {args.max_failures}")
    address = ray_address(args.address)
    if address and args.cpus is not None:
        raise SweepError("--cpus applies to a local Ray only (a cluster has its own cores)")
    if not address and args.cpus_per_trial > (args.cpus or usable_cores()):
        raise SweepError(f"--cpus-per-trial {args.cpus_per_trial} is more than the local "
                         f"Ray's {args.cpus or usable_cores()} cores: no cell could start")
    return run_sweep(spec, address=address, cpus=args.cpus, cpus_per_trial=args.cpus_per_trial,
                     max_failures=args.max_failures, progress=not args.quiet,
                     argv=getattr(args, "argv", None))

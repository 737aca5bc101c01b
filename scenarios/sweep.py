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
for the folder up to ``scenarios.sweep_cells.BUSY_WAIT`` seconds, then fails as ``CellBusy``,
which Tune retries.  The other cells go on either way.

Here: the command (its checks, the run, the report of its cells).  Its parts: what a sweep is
(seeds, grid, cells: :mod:`scenarios.sweep_spec`), one cell run (:mod:`scenarios.sweep_cells`),
Ray's environment and its Ray session (:mod:`scenarios.sweep_ray`), the Tuner and the progress line
(:mod:`scenarios.sweep_tune`, the one that imports Ray at its top), the tables across seeds
(:mod:`scenarios.sweep_results`).  Its options are parsed by ``scenarios.cli``, which also gives
it the command line that cells run (``scenarios.cli.main``) and the parser that checks them.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shlex
import time
from collections.abc import Callable
from pathlib import Path

from uavswarm.config import ConfigError

from .scenario import TRAIN_ALGOS, load_scenario, parse_override
from .sweep_cells import BUSY_WAIT, DONE, CommandLine, cell_argvs, cell_config, check_not_stale
from .sweep_ray import connected, local_session, sigterm_stops_tune, usable_cores
from .sweep_results import CellResult, load_cell, write_results
from .sweep_spec import Cell, SweepError, SweepSpec, parse_grid, parse_seeds, scenario_ref

EXIT_FAILED_CELLS = 1
"""Exit code of a sweep that finished with failed cells (0: every cell done)."""
ParseLine = Callable[[list[str]], argparse.Namespace]
"""What parses one ``uavswarm`` command line (``scenarios.cli.parse_cell``): ``SystemExit``
with the usage error on stderr when it does not parse."""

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
    return SweepSpec(scenario=scenario_ref(args.scenario), command=command,
                     seeds=parse_seeds(args.seeds), out=out, grid=grid,
                     sets=list(args.overrides), preset=args.preset, algos=algos,
                     cell_args=shlex.split(args.cell_args or ""))


def check_spec(spec: SweepSpec, parse: ParseLine) -> None:
    """Refuse, before Ray starts, a sweep of which no cell could run: each grid point's
    scenario is loaded as its cells load it (``spec.scenario``, ``--preset``, the common
    ``--set`` then the point's); when none loads (an unknown key, e.g. ``train.entropy_coef``
    for ``train.loss.entropy_coef``), the first error is a ``SweepError``, and so is a
    reproduce of a scenario whose results it cannot gather (``[agents] opponents``).  A
    point that fails alone stays a failed cell (reported, the others run).  The first cell's
    command lines are parsed by ``parse`` (``uavswarm``'s own parser), so a bad
    ``--cell-args`` is refused too."""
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
                parse(argv)
        except SystemExit:
            last = (err.getvalue().strip().splitlines() or ["(no message)"])[-1]
            raise SweepError(f"a cell's command line `uavswarm {shlex.join(argv)}` does not "
                             f"parse: {last}") from None


def collect(spec: SweepSpec, cells: list[Cell], errors: dict[str, str]) -> list:
    """Every cell's state from its folder (``cell.json``) and Tune's errors, numbers loaded."""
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


def run_sweep(spec: SweepSpec, command_line: CommandLine, *, address: str | None = None,
              cpus: int | None = None, cpus_per_trial: int = 1, max_failures: int = 2,
              progress: bool = True, argv: list[str] | None = None, log=print) -> int:
    """Run (or continue) a sweep, each cell's commands run through ``command_line``
    (``scenarios.cli.main``), and write its results; returns the exit code: 0 every cell
    done, 1 some failed, 130 (Ctrl-C) or 143 (SIGTERM) stopped with cells unfinished.  Ray's
    processes have ended when it returns (``scenarios.sweep_ray.connected``)."""
    cells = spec.cells()
    configs = [cell_config(spec, c, cpus_per_trial) for c in cells]
    for cfg in configs:  # before Ray starts: a done cell of other settings is refused
        check_not_stale(cfg)
    spec.out.mkdir(parents=True, exist_ok=True)
    where = f"the Ray cluster at {address}" if address else "a local Ray"
    log(f"sweep: {len(cells)} cells of `{spec.describe()}` on {where}, into {spec.out}")
    t0 = time.perf_counter()
    with local_session(spec.out, address is None) as tmp, connected(address, cpus, tmp):
        from . import sweep_tune  # imports Ray: only once it is connected
        with sigterm_stops_tune() as term:  # after ray.init, which sets its own
            errors = sweep_tune.fit(spec, configs, command_line, cpus_per_trial=cpus_per_trial,
                                    max_failures=max_failures, progress=progress, log=log)
    return finish(spec, cells, errors, time.perf_counter() - t0, argv, term, log)


def finish(spec: SweepSpec, cells: list[Cell], errors: dict[str, str], wall: float,
           argv: list[str] | None, term: list[int], log) -> int:
    """Gather the cells (:func:`collect`), write the results across seeds
    (``scenarios.sweep_results.write_results``), log the failed cells and the counts; returns
    the sweep's exit code (:func:`run_sweep`)."""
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


def ray_address(given: str | None) -> str | None:
    """The cluster to join: ``--address``, else ``$RAY_ADDRESS``, else None (a local Ray
    started for this sweep, on 127.0.0.1).  Ray's own ``local`` ("start a new local cluster")
    is that local Ray too: passed on, Ray would start one on the machine's network address,
    outside the loopback rule of ``scenarios.sweep_ray.ray_environment``."""
    address = given or os.environ.get("RAY_ADDRESS") or None
    return None if address is not None and address.strip().lower() == "local" else address


def run(args: argparse.Namespace, command_line: CommandLine, parse: ParseLine) -> int:
    """``uavswarm sweep SCENARIO ...``: the options checked (:func:`spec_from_args`,
    :func:`check_spec` with ``parse``), then :func:`run_sweep` with ``command_line``; both
    come from ``scenarios.cli``, whose command line the cells are."""
    spec = spec_from_args(args)
    check_spec(spec, parse)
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
    return run_sweep(spec, command_line, address=address, cpus=args.cpus,
                     cpus_per_trial=args.cpus_per_trial, max_failures=args.max_failures,
                     progress=not args.quiet, argv=getattr(args, "argv", None))

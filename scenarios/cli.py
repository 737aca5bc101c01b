"""The ``uavswarm`` command: train, adapt, evaluate, reproduce, study, matrix, render, sweep.

Every subcommand takes a scenario (a packaged name such as ``paper`` or a ``.toml`` path; for
the commands that take a checkpoint, ``--scenario`` defaults to the scenario the checkpoint
was trained on) and the common options ``--seed``, ``--out``, ``--set TABLE.KEY=VALUE``
(repeatable), ``--preset NAME`` and ``--quiet``.  A bad path, key or value ends with a one-line
``uavswarm <command>: error: ...`` and exit code 2 (set ``UAVSWARM_DEBUG=1`` for the
traceback).  During training, Ctrl-C saves a checkpoint and exits with code 130; SIGTERM (what
``timeout``, batch schedulers and Ray send) saves the last completed iteration at once and
exits with code 143 (128 + the signal, as a shell reports a process the signal killed); a run
continues with ``--resume``.

Every command holds its output folder exclusively while it runs (``scenarios.runfolder``): a
second command writing the same ``--out`` fails at once, naming the first one's pid.  Outputs
are checked before any computation (``--out`` a file, an output that is the command's own
input), and files are replaced atomically.

Everything runs on the CPU: the world is numpy and the policy a 50-20 MLP, too small for a GPU
to pay for the copies, so there is no device option.

This module is the command line's face only: it parses, sets torch's threads, hands the parsed
options to the command's module (``scenarios.train``, ``evaluate``, ``adapt``, ``render``,
``reproduce``, ``study``, ``matrix``, ``sweep``: each one's ``run(args)``) and turns what it
raises into the one-line error and the exit code.
"""

from __future__ import annotations

import argparse
import os
import sys
import textwrap
from functools import partial
from pathlib import Path

import torch

from agents.config import requested_threads
from uavswarm.config import ConfigError

from . import adapt, evaluate, matrix, render, reproduce, study, sweep, train
from .runfolder import os_error
from .scenario import TRAIN_ALGOS as ALGO_CHOICES  # the one list
from .scenario import packaged_scenarios
from .sections import COLLECTORS, check_options
from .sweep_spec import COMMANDS as SWEEP_COMMANDS

EPILOG = """\
examples:
  uavswarm train paper --algo fomaml --out runs/paper/fomaml
  uavswarm train paper --algo fomaml --out runs/paper/fomaml --resume
  uavswarm evaluate runs/paper/fomaml/checkpoint.pt --tasks 200
  uavswarm adapt runs/paper/fomaml/checkpoint.pt --scenario dense_traffic
  uavswarm reproduce paper --preset quick --out /tmp/q
  uavswarm study dense_traffic --checkpoint runs/paper/fomaml/checkpoint.pt
  uavswarm train pursuing_intruders --algo pursuit
  uavswarm study pursuing_intruders --intruder-policy examples.custom_intruder:make
  uavswarm study pursuing_intruders \\
      --intruder-checkpoint runs/pursuing_intruders/pursuit/intruders.pt
  uavswarm render runs/paper/fomaml/checkpoint.pt --task II --updates 20 --gif
  uavswarm train paper --algo joint --set world.intruders=5 --set train.iterations=200
  uavswarm sweep paper --preset quick --seeds 0-3 --out runs/sweep-quick   (needs .[ray])

scenarios: a path to a .toml file (scenarios/paper.toml comments every key) or a packaged name:
{names}
"""


def _fraction(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}") from None
    if not 0 <= v <= 1:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}")
    return v


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {v}")
    return v


def _pos_int(text: str) -> int:
    v = _nonneg_int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {v}")
    return v


def _nonneg_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text}")
    return v


def intruder_options(q: argparse.ArgumentParser, what: str) -> None:
    """``--intruder-policy SPEC`` and its older spelling for a checkpoint,
    ``--intruder-checkpoint PATH``: one of them (both are ``args.intruder_policy``), read by
    ``agents.baselines.intruder_policy``."""
    g = q.add_mutually_exclusive_group()
    g.add_argument("--intruder-policy", dest="intruder_policy", default=None, metavar="SPEC",
                   help=f"the intruder policy for {what}: a scripted name (random_walk, "
                        "pursuer), an intruder checkpoint (.pt, sampled) or an import path "
                        "package.module:factory of your own code")
    g.add_argument("--intruder-checkpoint", dest="intruder_policy", default=None,
                   metavar="PATH", help="a learned intruder policy (e.g. a pursuit or "
                                        "pursuing_adversary run's intruders.pt): the same "
                                        "as --intruder-policy PATH")


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    g = common.add_argument_group("common options")
    g.add_argument("--seed", type=_nonneg_int, default=None,
                   help="seed of this command's randomness (train, reproduce: the learners' "
                        "[train] seed; evaluate/adapt/render: the episodes' [eval] seed; study: "
                        "a single seed instead of the [study] seeds); task sets always come "
                        "from [tasks] seed. Default: the scenario's")
    g.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default: runs/<scenario>/<command or algo>, or beside "
                        "the checkpoint)")
    g.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="TABLE.KEY=VALUE",
                   help="override a scenario key, value as a TOML literal (repeatable), e.g. "
                        "--set world.intruders=5 --set train.iterations=200")
    g.add_argument("--preset", default=None, metavar="NAME",
                   help="apply the scenario's [reproduce.NAME] overrides, e.g. quick")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.add_argument("--threads", type=_nonneg_int, default=None, metavar="N",
                   help="torch threads (default: the environment variable UAVSWARM_THREADS, "
                        "else 0: torch's default, one per core; agents.config.ThreadsConfig)")

    p = argparse.ArgumentParser(
        prog="uavswarm", formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=EPILOG.format(names=textwrap.fill(", ".join(packaged_scenarios()), 88,
                                                  initial_indent="  ", subsequent_indent="  ")),
        description="UAV trajectory design with meta-reinforcement learning: train the "
                    "paper's learners on a scenario, adapt and evaluate checkpoints on unseen "
                    "tasks (Table II), reproduce the paper's figures and table, study "
                    "collisions, render trajectories.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def add(name, help_, description):
        return sub.add_parser(name, parents=[common], help=help_, description=description,
                              formatter_class=argparse.RawDescriptionHelpFormatter)

    t = add("train", "train one learner on a scenario",
            "Train one learner on a scenario's training tasks. Streams metrics to "
            "OUT/metrics.jsonl and OUT/metrics.csv, validates every [train] validate_every "
            "iterations on the validation tasks (Fig. 2), checkpoints to OUT/checkpoint.pt "
            "every [train] checkpoint_every iterations. Ctrl-C or SIGTERM saves a checkpoint "
            "and stops (exit code 130 or 143); --resume continues bit-exactly.")
    t.add_argument("scenario", help="scenario name or .toml path")
    t.add_argument("--algo", required=True, choices=ALGO_CHOICES,
                   help="fomaml: meta-DRL (Algorithm 1); joint: joint learning; joint-center: "
                        "joint learning that knows the cluster centre; vanilla: DRL on Task I; "
                        "maml, reptile: extensions; pursuit: the collector and the intruders "
                        "learn side by side (needs [world] intruder_reward), the intruders' "
                        "policy goes to OUT/intruders.pt")
    t.add_argument("--iterations", type=_nonneg_int, default=None,
                   help="total iterations (default [train] iterations, vanilla_iterations for "
                        "vanilla)")
    t.add_argument("--resume", action="store_true",
                   help="continue the run in OUT from OUT/checkpoint.pt")
    t.add_argument("--intruder-policy", default=None, metavar="SPEC",
                   help="the intruders the learner trains among (robust training): a scripted "
                        "name (random_walk, pursuer), an intruder checkpoint (.pt) or an import "
                        "path package.module:factory (agents.baselines.intruder_policy)")
    t.add_argument("--intruder-mix", type=_fraction, default=None, metavar="P",
                   help="with --intruder-policy: the fraction of training episodes whose "
                        "intruders play it, the random walk in the others (default 1)")
    t.set_defaults(func=train.run)

    def checkpoint_args(q):
        q.add_argument("checkpoint", type=Path, help="a checkpoint.pt written by train")
        q.add_argument("--scenario", default=None,
                       help="scenario to play in (default: the checkpoint's own)")
        q.add_argument("--updates", type=_nonneg_int, default=None,
                       help="adaptation updates per task (default [eval] updates)")
        q.add_argument("--lr", type=_nonneg_float, default=None,
                       help="adaptation learning rate (default [eval] lr)")
        q.add_argument("--episodes", type=_pos_int, default=None,
                       help="episodes per adaptation update (default [eval] episodes)")
        q.add_argument("--task-seed", type=_nonneg_int, default=None,
                       help="draw the task(s) from this seed instead of the scenario's sets")

    def on_tasks(name, help_, description, tasks_help, func):
        q = add(name, help_, description)
        checkpoint_args(q)
        q.add_argument("--tasks", type=_pos_int, default=None, help=tasks_help)
        q.set_defaults(func=func)
        return q

    on_tasks("adapt", "adapt a checkpoint to tasks: reward per update (Figs. 3a/4a)",
             "Adapt a checkpoint's initialisation to tasks (default: Task I and Task II of the "
             "scenario) and report the mean episode reward after each update. Writes "
             "OUT/adapt_curve.csv, OUT/adapt.json, OUT/adapt.png and OUT/adapted.pt.",
             "adapt on the first N unseen (eval) tasks instead of Task I/II", adapt.run)
    e = on_tasks("evaluate", "the Table II protocol on unseen tasks",
                 "The Table II protocol: per unseen task, adapt --updates updates x --episodes "
                 "episodes (0: no update), then measure --eval-episodes fresh episodes "
                 "(greedy); prints data collected, success rate and reward with 95% CIs over "
                 "tasks and writes OUT/evaluate.csv, OUT/evaluate.json, OUT/evaluate_tasks.csv.",
                 "number of unseen tasks (default [tasks] n_eval)", evaluate.run)
    e.add_argument("--eval-episodes", type=_pos_int, default=None,
                   help="measured episodes per task (default [eval] eval_episodes)")
    e.add_argument("--sample", action="store_true",
                   help="sample actions in the measured episodes instead of greedy")
    intruder_options(e, "every intruder, instead of the random walk")

    r = add("reproduce", "train every method and write Figs. 2-4 and Table II",
            "Train meta-DRL, joint learning, joint learning knowing the cluster centre and "
            "vanilla DRL (on Task I) into OUT/<algo>/ (resuming what is there), then write "
            "Fig. 2, Figs. 3-4, Table II beside the paper's numbers (OUT/report.md, "
            "OUT/table2.csv). --preset quick runs in about 20 s with tiny sizes; the default "
            "uses the paper's sizes. With several collectors (two_collectors, "
            "four_collectors) it compares per-agent FOMAML, shared FOMAML, joint learning and "
            "one collector instead (OUT/report.md, OUT/table.csv, OUT/fig_trajectories.png).")
    r.add_argument("scenario", help="scenario name or .toml path")
    r.set_defaults(func=reproduce.run)

    s = add("study", "collision study: sweep intruders, speed, sensing, check, policy",
            "Sweep, one at a time around the scenario's world, the number of intruders, their "
            "step, the sensing range, the collision check and the intruder policy ([study] "
            "lists), over seeds, with a checkpoint's collector (played directly) or a "
            "built-in baseline. Writes OUT/study.csv, OUT/study.md and OUT/study.png.")
    s.add_argument("scenario", help="scenario name or .toml path")
    s.add_argument("--checkpoint", default=None,
                   help="collector checkpoint (default: the built-in [study] collector)")
    s.add_argument("--collector", choices=COLLECTORS, default=None,
                   help="built-in collector without --checkpoint (default [study] collector)")
    intruder_options(s, "intruder_policy = 'learned'")
    s.set_defaults(func=study.run)

    x = add("matrix", "collision study matrix: collectors x intruder policies x a factor",
            "Play every collector of the scenario's [matrix] table (rows; several learner "
            "seeds each) against every intruder policy (columns: scripted names, checkpoints, "
            "import paths) at every value of one world factor, on the same tasks; mean and "
            "95% CI, paired differences against the baseline column. Writes OUT/matrix.csv, "
            "OUT/matrix.md and OUT/matrix.png.")
    x.add_argument("scenario", help="scenario name or .toml path with a [matrix] table")
    x.set_defaults(func=matrix.run)

    d = add("render", "a checkpoint's trajectory as PNG or animated GIF",
            "Play one greedy episode of a checkpoint on a task (Task I or II, or one drawn "
            "from --task-seed), optionally after --updates adaptation updates, and draw it "
            "(uavswarm.render): OUT/render_*.png, or an animated OUT/render_*.gif with --gif.")
    checkpoint_args(d)
    d.add_argument("--task", choices=("I", "II"), default="I",
                   help="which figure task (ignored with --task-seed)")
    d.add_argument("--gif", action="store_true", help="write an animated GIF")
    d.add_argument("--sample", action="store_true", help="sample actions instead of greedy")
    d.set_defaults(func=render.run)
    add_sweep_parser(sub)
    return p


def add_sweep_parser(sub) -> argparse.ArgumentParser:
    """``uavswarm sweep`` (``scenarios.sweep``; its Ray is imported when it runs).  Its cells
    run this module's :func:`main`, and their command lines are checked by this module's
    parser, so both are handed to it."""
    p = sub.add_parser("sweep", help="one command over seeds x grid points on Ray Tune",
                       description=sweep.DESCRIPTION, epilog=sweep.EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario name or .toml path")
    p.add_argument("--seeds", required=True, metavar="LIST",
                   help="the cells' seeds (each command's --seed): 0-9, 0,3,5 or 0-2,7")
    p.add_argument("--command", dest="sweep_command", choices=SWEEP_COMMANDS,
                   default="reproduce",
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
    p.set_defaults(func=partial(sweep.run, command_line=main, parse=parse_cell))
    return p


def parse_cell(argv: list[str]) -> argparse.Namespace:
    """A sweep cell's command line parsed by ``uavswarm``'s own parser (``SystemExit`` with
    its usage error printed to stderr when it does not parse)."""
    return build_parser().parse_args(argv)


# ------------------------------------------------------------------------------ threads
def apply_threads(option: int | None) -> int:
    """Set torch's threads from ``--threads`` (``option``), else ``UAVSWARM_THREADS``, else
    ``ThreadsConfig``'s default, checked by its rules (an error names the option or the
    variable and the value); 0 leaves torch's count as it is.  Returns torch's thread count."""
    asked = requested_threads(option)
    if asked is not None:
        torch.set_num_threads(asked[1])
    return torch.get_num_threads()


# ------------------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 ok, 2 bad input, 130 interrupted by
    Ctrl-C, 143 stopped by SIGTERM)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help (0) or a usage error (2), already printed
        return int(e.code or 0) if not isinstance(e.code, str) else 2
    args.argv = argv
    try:
        check_options(args)  # --seed, --episodes, ...: their scenario keys' bounds, up front
        if args.command != "sweep":  # a sweep's cells get their threads from --cpus
            apply_threads(getattr(args, "threads", None))
        return args.func(args)
    except train.TrainingInterrupted as e:
        print(f"\nuavswarm {args.command}: {e}; continue with the same command and --resume"
              if args.command == "train" else
              f"\nuavswarm {args.command}: {e}; run the same command again to continue",
              file=sys.stderr)
        return 128 + e.signum
    except KeyboardInterrupt:
        print(f"\nuavswarm {args.command}: interrupted", file=sys.stderr)
        return 130
    except (ConfigError, OSError, ValueError, MemoryError, OverflowError, RuntimeError) as e:
        # past the settings' bounds (uavswarm.config): torch's out-of-memory is a RuntimeError
        memory = isinstance(e, MemoryError) or (isinstance(e, RuntimeError)
                                                and "allocate" in str(e))
        if os.environ.get("UAVSWARM_DEBUG") or (isinstance(e, RuntimeError) and not memory):
            raise
        msg = os_error(e) if isinstance(e, OSError) else " ".join(str(e).split())
        msg = msg or type(e).__name__
        if memory or isinstance(e, OverflowError):
            msg = (f"{type(e).__name__} ({msg[:200]}): " + (
                "out of memory; lower the sizes played at once (tasks x episodes, intruders, "
                "horizon, hidden)" if memory else "a number too large; lower the largest setting"))
        print(f"uavswarm {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

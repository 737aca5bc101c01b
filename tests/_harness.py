"""The test harness's shared settings, and waits on events, never on the clock.

``TEST_THREADS``: the torch thread count of the test process (``tests/conftest.py`` sets it
before every test).  One thread, because a run's last bits depend on the count (torch splits
its sums per thread) and a reference made in the test process must match the children the
tests start with ``--threads TEST_THREADS``.

Waits are on a metrics row, a file, a process state. Each wait polls its condition and fails
only after a generous timeout, so that a slow or loaded machine (a cold kernel cache, a CPU hog
beside the suite) makes a test slower, never red. One setting scales every timeout: the
environment variable ``UAVSWARM_TEST_TIMEOUT_SCALE`` (default 1; e.g. 4 on a very slow machine).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

TEST_THREADS = 1
SCALE_ENV = "UAVSWARM_TEST_TIMEOUT_SCALE"


def timeout(seconds: float) -> float:
    """``seconds`` times the suite's timeout scale."""
    scale = float(os.environ.get(SCALE_ENV, "") or 1.0)
    if not scale > 0:
        raise ValueError(f"{SCALE_ENV} must be a positive number, got {scale!r}")
    return seconds * scale


def wait_until(condition: Callable[[], bool], what: str, seconds: float = 600,
               proc: subprocess.Popen | None = None, poll: float = 0.02) -> None:
    """Return once ``condition()`` holds; fail naming ``what`` after ``timeout(seconds)``, or
    at once (with its output) when ``proc`` ends before it holds."""
    deadline = time.monotonic() + timeout(seconds)
    while not condition():
        if proc is not None and proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"the process ended (code {proc.returncode}) before {what}:"
                                 f"\n{out}\n{err}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout(seconds):.0f} s waiting for {what}")
        time.sleep(poll)


def metric_rows(out: Path) -> int:
    """How many complete lines ``out/metrics.jsonl`` holds now (0 when it is missing)."""
    try:
        text = (Path(out) / "metrics.jsonl").read_text()
    except FileNotFoundError:
        return 0
    return text.count("\n")


def wait_rows(out: Path, n: int, proc: subprocess.Popen | None = None,
              seconds: float = 600) -> None:
    """Wait until the run in ``out`` has written ``n`` metrics rows."""
    wait_until(lambda: metric_rows(out) >= n, f"{n} metrics rows in {out}", seconds, proc)


# ------------------------------------------------------------------------------ runs in children
ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1",
       "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
FAST = """\
extends = "paper"
name = "faults"

[world]
horizon = 10

[tasks]
n_train = 2
n_validation = 1
n_eval = 2

[train]
meta_batch = 1
inner_updates = 1
episodes = 1
iterations = 6
checkpoint_every = 50
validate_every = 4
validation_updates = 0
validation_episodes = 1

[eval]
updates = 1
episodes = 1
eval_episodes = 1
"""
# A child CLI that sends itself the signal argv[1] at the moment the file named argv[2] first
# changes: just before os.replace puts another file in its place, or just after open() for
# writing has truncated it.
HOOKED = """\
import builtins, os, sys
sig, name = int(sys.argv[1]), sys.argv[2]
real_replace, real_open = os.replace, builtins.open
def hit(path):
    if os.path.basename(str(path)) == name:
        os.kill(os.getpid(), sig)
def replace(src, dst, *a, **k):
    hit(dst)
    return real_replace(src, dst, *a, **k)
def open_(file, mode="r", *a, **k):
    fh = real_open(file, mode, *a, **k)
    if "w" in mode:
        hit(file)
    return fh
os.replace, builtins.open = replace, open_
from scenarios.cli import main
sys.exit(main(sys.argv[3:]))
"""


def train_argv(scn: Path, out: Path, *extra: str, threads: int = TEST_THREADS) -> list[str]:
    """``uavswarm train`` of FOMAML on ``scn`` into ``out`` on ``threads`` torch threads (by
    default the test process's: a child and a reference made in this process train alike)."""
    return ["train", str(scn), "--algo", "fomaml", "--out", str(out), "--quiet",
            "--threads", str(threads), *extra]


def child(argv: list[str], hook: tuple[int, str] | None = None, **kw) -> subprocess.Popen:
    """``uavswarm argv`` in a child process (``hook``: the signal and file of ``HOOKED``)."""
    cmd = [sys.executable, "-m", "scenarios", *argv] if hook is None else \
        [sys.executable, "-c", HOOKED, str(int(hook[0])), hook[1], *argv]
    return subprocess.Popen(cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


def metrics_rows(out: Path) -> list[dict]:
    """The rows of ``out/metrics.jsonl``."""
    with open(Path(out) / "metrics.jsonl") as fh:
        return [json.loads(line) for line in fh]

"""A run is a run, however it was interrupted: the thread count is part of it, identical runs
write identical bytes, and a run killed at any moment and resumed ends as the uninterrupted one
(checkpoint, optimiser state and metrics, byte for byte).  Also the errors a broken disk or a
bad ``--out`` gives: one line naming the path.

The property test drives real ``uavswarm train`` processes and sends each a signal (SIGINT,
SIGTERM or SIGKILL) at a moment drawn from a seeded stream: during start-up, or a random time
after a random metrics row.  ``UAVSWARM_RESUME_TRIALS`` sets how many trials run (default 4;
half on one torch thread, half on two).
"""

from __future__ import annotations

import json
import os
import random
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from agents.checkpoint import load_checkpoint
from scenarios.cli import main
from scenarios.train import TIMINGS, train
from tests._harness import (
    ENV,
    FAST,
    child,
    metric_rows,
    metrics_rows,
    timeout,
    train_argv,
    wait_until,
)

RESULT_FILES = ("checkpoint.pt", "metrics.jsonl", "metrics.csv")
"""What a run's result is: the same bytes in the same run, whatever happened to it."""
ITERATIONS = 12
TRIALS = int(os.environ.get("UAVSWARM_RESUME_TRIALS", "") or 4)
ENDED = {0, 130, 143, -signal.SIGINT, -signal.SIGTERM, -signal.SIGKILL}
"""Exit codes of a run that finished or was stopped by one of the signals sent."""


@pytest.fixture(scope="module")
def scn(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scenario") / "resume.toml"
    path.write_text(FAST.replace("iterations = 6", f"iterations = {ITERATIONS}")
                    .replace("checkpoint_every = 50", "checkpoint_every = 3"))
    return path


@pytest.fixture(scope="module")
def reference(scn, tmp_path_factory):
    """The uninterrupted run of ``n`` iterations on ``threads`` threads (made on first use)."""
    runs: dict[tuple[int, int], Path] = {}

    def get(n: int = ITERATIONS, threads: int = 1) -> Path:
        if (n, threads) not in runs:
            runs[n, threads] = tmp_path_factory.mktemp(f"ref{n}t{threads}")
            argv = train_argv(scn, runs[n, threads], "--iterations", str(n), threads=threads)
            assert main(argv) == 0
        return runs[n, threads]
    return get


def assert_same_run(a: Path, b: Path) -> None:
    for name in RESULT_FILES:
        assert (a / name).read_bytes() == (b / name).read_bytes(), f"{name} differs"


TENSORBOARD = "events.out.tfevents"
"""TensorBoard's event file (written when tensorboard is installed): its name and records hold
the clock, like ``timings.json``."""


def _named(name: str) -> str:
    return TENSORBOARD if name.startswith(TENSORBOARD) else name


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and err.count("\n") == 0, err
    return err


def _no_threads(argv: list[str]) -> list[str]:
    i = argv.index("--threads")
    return argv[:i] + argv[i + 2:]


# ------------------------------------------------------------------------------ bytes, threads
def test_identical_runs_write_identical_bytes(scn, reference, tmp_path):
    """Two runs of the same command: every file the same bytes but ``timings.json``, which
    holds the clock readings (one per iteration), and TensorBoard's event file."""
    out = tmp_path / "again"
    assert main(train_argv(scn, out, "--iterations", str(ITERATIONS))) == 0
    ref = reference()
    names, ref_names = (sorted(_named(p.name) for p in d.iterdir()) for d in (out, ref))
    assert names == ref_names and TIMINGS in names
    for name in names:
        if name not in (TIMINGS, TENSORBOARD):
            assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    timings = json.loads((out / TIMINGS).read_text())
    assert [r["iteration"] for r in timings["iterations"]] == list(range(1, ITERATIONS + 1))
    assert all(r["seconds"] > 0 and r["wall"] > 0 for r in timings["iterations"])
    assert not any(k in row for row in metrics_rows(out) for k in ("wall", "seconds"))


def test_the_thread_count_is_part_of_the_run(scn, reference, tmp_path, capsys, monkeypatch):
    """A run started on two threads records it; resumed in a one-thread process without
    ``--threads`` it continues on two and ends as the uninterrupted two-thread run.  Asked to
    continue on another count (option or environment variable), it is refused naming both
    counts, and nothing is written."""
    out = tmp_path / "two"
    assert main(train_argv(scn, out, "--iterations", "4", threads=2)) == 0
    assert load_checkpoint(out / "checkpoint.pt").meta["threads"] == 2
    before = {n: (out / n).read_bytes() for n in RESULT_FILES}
    resume = train_argv(scn, out, "--iterations", "8", "--resume")
    for argv, name in ((resume, "--threads 1"), (_no_threads(resume), "UAVSWARM_THREADS 1")):
        monkeypatch.setenv("UAVSWARM_THREADS", "1")
        capsys.readouterr()
        assert main(argv) == 2
        line = one_line_error(capsys)
        assert "was trained on 2 torch threads" in line and name in line, line
        assert {n: (out / n).read_bytes() for n in RESULT_FILES} == before
    monkeypatch.delenv("UAVSWARM_THREADS")
    torch.set_num_threads(1)
    assert main(_no_threads(train_argv(scn, out, "--iterations", str(ITERATIONS),
                                       "--resume"))) == 0
    assert "on 2 torch threads" in capsys.readouterr().out
    assert_same_run(out, reference(ITERATIONS, threads=2))


def test_train_restores_the_callers_thread_count(scn, tmp_path):
    from scenarios.scenario import load_scenario
    torch.set_num_threads(1)
    train(load_scenario(scn), "fomaml", tmp_path / "lib", iterations=1, progress=False,
          log=lambda s: None, threads=2)
    assert torch.get_num_threads() == 1
    assert load_checkpoint(tmp_path / "lib" / "checkpoint.pt").meta["threads"] == 2


# ------------------------------------------------------------------------------ SIGKILL
def test_sigkill_between_checkpoints_resumes_from_the_checkpoint(scn, reference, tmp_path):
    """SIGKILL after iteration 5 (checkpoints every 3): the checkpoint holds iteration 3, the
    resumed run drops rows 4 and 5, and its metrics hold each iteration once, 0 to the end."""
    out = tmp_path / "D"
    proc = child(train_argv(scn, out, "--iterations", "100000"))
    try:
        _kill_between_checkpoints(proc, out)
        proc.communicate(timeout=timeout(600))
    finally:
        proc.kill()
    k = load_checkpoint(out / "checkpoint.pt").meta["iteration"]
    assert k % 3 == 0 and k < max(r["iteration"] for r in metrics_rows(out))
    assert main(train_argv(scn, out, "--iterations", str(ITERATIONS), "--resume")) == 0
    assert [r["iteration"] for r in metrics_rows(out)] == list(range(ITERATIONS + 1))
    assert_same_run(out, reference())


def _complete_rows(path: Path) -> list[int]:
    """The iterations of ``path``'s complete rows (a stopped writer may leave a torn last one)."""
    its = []
    for line in path.read_text().splitlines():
        try:
            its.append(json.loads(line)["iteration"])
        except json.JSONDecodeError:
            break
    return its


def _kill_between_checkpoints(proc: subprocess.Popen, out: Path) -> None:
    """SIGKILL ``proc`` once its metrics run past its checkpoint, from iteration 5 on: it is
    stopped (SIGSTOP) to read both, and let go on (SIGCONT) to the next row when a loaded
    machine let it reach a checkpoint's iteration first."""
    rows = 6
    while True:
        wait_until(lambda n=rows: metric_rows(out) >= n, f"iteration {rows - 1}'s row", proc=proc)
        proc.send_signal(signal.SIGSTOP)
        done = _complete_rows(out / "metrics.jsonl")
        if load_checkpoint(out / "checkpoint.pt").meta["iteration"] < max(done):
            proc.send_signal(signal.SIGKILL)
            return
        rows = len(done) + 1
        proc.send_signal(signal.SIGCONT)


# ------------------------------------------------------------------------------ property
def _interrupt(proc: subprocess.Popen, out: Path, rng: random.Random) -> int | None:
    """Send ``proc`` a random signal at a random moment (during start-up, or a random time
    after a random metrics row); None when it ended first."""
    sig = rng.choice((signal.SIGINT, signal.SIGTERM, signal.SIGKILL))
    if rng.random() < 0.3:
        end = time.monotonic() + rng.uniform(0.0, 3.0)
        while time.monotonic() < end and proc.poll() is None:
            time.sleep(0.005)
    else:
        row = rng.randint(1, ITERATIONS + 1)
        deadline = time.monotonic() + timeout(600)
        while metric_rows(out) < row and proc.poll() is None:
            assert time.monotonic() < deadline, "the child stopped making progress"
            time.sleep(0.002)
        time.sleep(rng.uniform(0.0, 0.03))
    if proc.poll() is not None:
        return None
    proc.send_signal(sig)
    return sig


CPYTHON_START_UP = re.compile(r"^Fatal Python error: init_\w+: ", re.MULTILINE)
"""How CPython ends when a KeyboardInterrupt interrupts one of its own start-up phases
(seen: ``init_import_site``, importing ``site``; ``init_sys_streams``, making sys.stdin/out/err)."""


def _in_python_start_up(sig, proc: subprocess.Popen, err: str) -> bool:
    """A SIGINT that lands while CPython itself starts (before any of the package runs) ends
    the interpreter with status 1 and "Fatal Python error: init_<phase>: ..."; nothing was
    written, so the next attempt starts afresh."""
    return sig == signal.SIGINT and proc.returncode == 1 and bool(CPYTHON_START_UP.search(err))


def test_only_cpythons_own_start_up_failures_pass_for_a_sigint():
    """The two start-up endings seen under load pass; our own traceback, another signal or
    another status does not."""
    ended = type("Ended", (), {"returncode": 1})()
    for phase in ("init_import_site: Failed to import the site module",
                  "init_sys_streams: can't initialize sys standard streams"):
        err = f"Fatal Python error: {phase}\nPython runtime state: core initialized\n" \
              "Traceback (most recent call last):\nKeyboardInterrupt\n"
        assert _in_python_start_up(signal.SIGINT, ended, err)
        assert not _in_python_start_up(signal.SIGTERM, ended, err)
        assert not _in_python_start_up(signal.SIGINT, type("E", (), {"returncode": 2})(), err)
    ours = 'Traceback (most recent call last):\n  File "scenarios/train.py"\nKeyboardInterrupt\n'
    assert not _in_python_start_up(signal.SIGINT, ended, ours)


@pytest.mark.parametrize("trial", range(TRIALS))
def test_resume_after_signals_at_random_moments(scn, reference, tmp_path, trial):
    """Up to three signals at random moments, each followed by ``--resume`` (or a fresh start
    when no checkpoint was saved yet): the run ends as the uninterrupted one, on one or two
    threads, with each metrics row once and no temporary file left."""
    rng = random.Random(trial)
    threads = 1 + trial % 2
    out = tmp_path / "D"
    log = []
    for attempt in range(4):
        resume = ["--resume"] if (out / "checkpoint.pt").is_file() else []
        proc = child(train_argv(scn, out, "--iterations", str(ITERATIONS), *resume,
                                threads=threads))
        try:
            sig = _interrupt(proc, out, rng) if attempt < 3 else None
            _, err = proc.communicate(timeout=timeout(600))
        finally:
            proc.kill()
        log.append((sig and signal.Signals(sig).name, proc.returncode))
        assert proc.returncode in ENDED or _in_python_start_up(sig, proc, err), (log, err)
        if proc.returncode == 0:
            break
    assert proc.returncode == 0, log
    assert [r["iteration"] for r in metrics_rows(out)] == list(range(ITERATIONS + 1)), log
    assert not list(out.glob("*.tmp")), log
    assert_same_run(out, reference(ITERATIONS, threads=threads))


# ------------------------------------------------------------------------------ errors
def _limited(limit: int):
    def set_limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return set_limit


def test_a_full_disk_is_an_error_naming_the_file(scn, reference, tmp_path):
    """A file-size limit (what a full disk looks like to a writer): one line naming the file
    that could not be written.  When only the figure after training fails, the line says the
    training itself is complete; ``--resume`` then draws it."""
    sizes = {p.name: p.stat().st_size for p in reference().iterdir()}
    def cmd(out: Path) -> list[str]:
        return [sys.executable, "-m", "scenarios.cli",
                *train_argv(scn, out, "--iterations", str(ITERATIONS))]

    r = subprocess.run(cmd(tmp_path / "small"), env=ENV, capture_output=True, text=True,
                       timeout=timeout(600), preexec_fn=_limited(1000))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert str(tmp_path / "small") in r.stderr and "File too large" in r.stderr
    assert "disk is full" in r.stderr and r.stderr.strip().count("\n") == 0
    others = max(v for k, v in sizes.items() if k != "training.png")
    assert sizes["training.png"] > others, sizes  # the figure is the largest file written
    out = tmp_path / "figure"
    r = subprocess.run(cmd(out), env=ENV, capture_output=True, text=True,
                       timeout=timeout(600), preexec_fn=_limited(others + 1))
    assert r.returncode == 2, r.stderr
    assert f"{out / 'training.png'}: File too large" in r.stderr, r.stderr
    assert "the training itself is complete" in r.stderr and "--resume" in r.stderr
    assert_same_run(out, reference())
    assert main(train_argv(scn, out, "--iterations", str(ITERATIONS), "--resume")) == 0
    assert (out / "training.png").is_file()


def test_an_unusable_out_is_named_and_a_failed_command_leaves_nothing(scn, tmp_path, capsys):
    """An ``--out`` that cannot be created: one line naming it as the ``--out``.  A command
    that fails before writing anything (``--resume`` without a checkpoint) leaves no folder
    and no lock behind."""
    blocker = tmp_path / "a_file"
    blocker.write_text("mine")
    assert main(train_argv(scn, blocker / "run")) == 2
    line = one_line_error(capsys)
    assert f"--out {blocker / 'run'}: cannot create this folder" in line
    fresh = tmp_path / "new" / "deeper"
    assert main(train_argv(scn, fresh, "--resume")) == 2
    assert "no checkpoint" in one_line_error(capsys)
    assert not (tmp_path / "new").exists()
    kept = tmp_path / "kept"
    kept.mkdir()
    (kept / "notes.txt").write_text("mine")
    assert main(train_argv(scn, kept, "--resume")) == 2
    assert sorted(p.name for p in kept.iterdir()) == ["notes.txt"]


def test_an_unreadable_checkpoint_gives_no_unsafe_advice(tmp_path, capsys):
    """A file holding code instead of a checkpoint is refused without torch's advice to load
    it with ``weights_only=False`` (which would run that code)."""
    import pickle

    class Code:
        def __reduce__(self):
            return (print, ("ran",))

    bad = tmp_path / "bad.pt"
    torch.save({"x": Code()}, bad, pickle_module=pickle)
    assert main(["evaluate", str(bad), "--out", str(tmp_path / "ev")]) == 2
    line = one_line_error(capsys)
    assert str(bad) in line and "not a readable checkpoint" in line
    assert "weights_only" not in line and "ran" not in capsys.readouterr().out

"""Runs and files under faults: two writers of one folder, SIGTERM, SIGKILL at
the worst moments, torn metrics, an output that is a file or the command's own input, and
non-finite parameters.  Signals and concurrency are tested against real processes: a child
``python -m scenarios.cli`` (or one whose ``os.replace``/``open`` sends itself a signal just as
a named file is about to change, so the kill lands at that moment every time)."""

from __future__ import annotations

import fcntl
import os
import shutil
import signal
from collections.abc import Mapping
from pathlib import Path

import pytest
import torch

from agents.checkpoint import CheckpointError, load_checkpoint
from scenarios.cli import main
from scenarios.runfolder import LOCK_NAME, hold
from tests._harness import FAST, child, metrics_rows, timeout, train_argv, wait_rows


@pytest.fixture(scope="module")
def scn(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scenario") / "faults.toml"
    path.write_text(FAST)
    return path


@pytest.fixture(scope="module")
def reference(scn, tmp_path_factory):
    """Uninterrupted runs of ``n`` iterations (made on first use): what every interrupted and
    resumed run must reproduce bit for bit."""
    runs: dict[int, Path] = {}

    def get(n: int) -> Path:
        if n not in runs:
            runs[n] = tmp_path_factory.mktemp(f"ref{n}")
            assert main(train_argv(scn, runs[n], "--iterations", str(n))) == 0
        return runs[n]
    return get


def _same_run(a: Path, b: Path) -> None:
    """The same run in two folders: the same bytes in its checkpoint and metrics (the clock
    readings are in ``timings.json``)."""
    for name in ("checkpoint.pt", "metrics.jsonl", "metrics.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and err.count("\n") == 0, err
    return err


# ------------------------------------------------------------------------------ writers, SIGTERM
def test_hold_is_reentrant_until_the_outermost_exit(tmp_path):
    """Within one process the lock nests (``uavswarm train`` holds OUT, ``train()`` again);
    another open of the lock file cannot take it until the outermost ``hold`` ends."""
    with hold(tmp_path / "x", log=None) as out:
        with hold(out, log=None):
            pass
        fd = os.open(out / LOCK_NAME, os.O_RDWR)
        with pytest.raises(BlockingIOError):
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert (out / LOCK_NAME).read_text().split()[0] == str(os.getpid())
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # released
    os.close(fd)


def test_second_writer_refused_and_sigterm_saves(scn, reference, tmp_path, capsys):
    """Two ``train --out D`` at once: the second fails at once naming the first one's pid and
    writes nothing.  SIGTERM to the first (what ``timeout`` and schedulers send) mid-run, far
    from a checkpoint: exit 143 after saving the last completed iteration; ``--resume`` then
    gives exactly the uninterrupted run."""
    out = tmp_path / "D"
    proc = child(train_argv(scn, out, "--iterations", "100000"))
    try:
        wait_rows(out, 3, proc)
        assert main(train_argv(scn, out, "--iterations", "3", "--seed", "9")) == 2
        line = _error_line(capsys)
        assert f"pid {proc.pid}" in line and "in use" in line
        assert (out / LOCK_NAME).read_text().split()[0] == str(proc.pid)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=timeout(600))
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert "stopped by SIGTERM at iteration" in err and "checkpoint saved" in err
    assert "Traceback" not in err
    ck = load_checkpoint(out / "checkpoint.pt")
    k = ck.meta["iteration"]
    assert 2 <= k < 100000 and ck.meta["train_config"]["seed"] != 9
    its = [r["iteration"] for r in metrics_rows(out)]
    assert its[:k + 1] == list(range(k + 1)) and len(its) <= k + 2  # one writer's rows, once
    assert main(train_argv(scn, out, "--iterations", str(k + 2), "--resume")) == 0
    _same_run(out, reference(k + 2))


def test_sigterm_during_a_checkpoint_write_waits_for_it(scn, tmp_path):
    """A SIGTERM arriving while the checkpoint is being renamed into place: the write
    completes, the run stops right there (143), and no temporary file is left."""
    out = tmp_path / "D"
    proc = child(train_argv(scn, out, "--iterations", "100000", "--set",
                         "train.checkpoint_every=3"), hook=(signal.SIGTERM, "checkpoint.pt"))
    _, err = proc.communicate(timeout=timeout(600))
    assert proc.returncode == 143, err
    assert "stopped by SIGTERM at iteration 3" in err
    assert load_checkpoint(out / "checkpoint.pt").meta["iteration"] == 3
    assert not list(out.glob("*.tmp"))


# ------------------------------------------------------------------------------ SIGKILL
def test_sigkill_as_resume_rewrites_metrics(scn, reference, tmp_path, capsys):
    """SIGKILL just as ``--resume`` rewrites ``metrics.jsonl``: the file keeps every row (it
    is replaced by a rename, never truncated first); the dead writer's lock is taken over and
    its temporary file removed by the next run, which resumes bit-exactly."""
    out = tmp_path / "D"
    assert main(train_argv(scn, out, "--iterations", "4")) == 0
    before = (out / "metrics.jsonl").read_bytes()
    proc = child(train_argv(scn, out, "--iterations", "6", "--resume"),
                  hook=(signal.SIGKILL, "metrics.jsonl"))
    proc.communicate(timeout=timeout(600))
    assert proc.returncode == -signal.SIGKILL
    assert (out / "metrics.jsonl").read_bytes() == before  # 4 rows, not 0
    (stale,) = out.glob(f"metrics.jsonl.{proc.pid}.*.tmp")
    assert (out / LOCK_NAME).read_text().split()[0] == str(proc.pid)  # the dead holder's
    capsys.readouterr()
    assert main(train_argv(scn, out, "--iterations", "6", "--resume")) == 0
    assert f"removed {stale}" in capsys.readouterr().out and not stale.exists()
    assert (out / LOCK_NAME).read_text().split()[0] == str(os.getpid())
    _same_run(out, reference(6))


def test_sigkill_during_checkpoint_write_leaves_no_litter(scn, tmp_path, capsys):
    """SIGKILL while the checkpoint is written leaves ``checkpoint.pt.<pid>.<random>.tmp``;
    the next run into the folder removes it (and the pid-less ones of older versions), but not
    a live process's temporary file nor the user's own files."""
    out = tmp_path / "D"
    proc = child(train_argv(scn, out, "--iterations", "4", "--set", "train.checkpoint_every=2"),
                  hook=(signal.SIGKILL, "checkpoint.pt"))
    proc.communicate(timeout=timeout(600))
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "checkpoint.pt").exists()
    (dead,) = out.glob(f"checkpoint.pt.{proc.pid}.*.tmp")
    old = out / "checkpoint.pt.abcd1234.tmp"  # an older version's temp name, without pid
    live = out / "checkpoint.pt.1.abcd1234.tmp"  # pid 1 runs
    mine = out / "notes.tmp"
    for p in (old, live, mine):
        p.write_bytes(b"x")
    capsys.readouterr()
    assert main(train_argv(scn, out, "--iterations", "2")) == 0
    text = capsys.readouterr().out
    assert f"removed {dead}" in text and f"removed {old}" in text
    assert not dead.exists() and not old.exists() and live.exists() and mine.exists()
    assert load_checkpoint(out / "checkpoint.pt").meta["iteration"] == 2


# ------------------------------------------------------------------------------ torn metrics
def test_torn_last_metrics_line_is_dropped_on_resume(scn, reference, tmp_path, capsys):
    """A killed writer leaves a torn last line: ``--resume`` drops it with a warning naming
    the file and the line, and goes on bit-exactly.  A bad line elsewhere is an error naming
    the file and the line."""
    out = tmp_path / "D"
    assert main(train_argv(scn, out, "--iterations", "4")) == 0
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    with open(out / "metrics.jsonl", "a") as fh:
        fh.write('{"iteration": 4, "rew')
    capsys.readouterr()
    assert main(train_argv(scn, out, "--iterations", "6", "--resume")) == 0
    assert f"warning: {out / 'metrics.jsonl'} line 6 is a torn row" in capsys.readouterr().out
    _same_run(out, reference(6))
    lines = (bad / "metrics.jsonl").read_text().splitlines()
    lines[1] = lines[1][:20]
    (bad / "metrics.jsonl").write_text("\n".join(lines) + "\n")
    assert main(train_argv(scn, bad, "--iterations", "6", "--resume")) == 2
    assert f"{bad / 'metrics.jsonl'} line 2 is not a metrics row" in _error_line(capsys)


# ------------------------------------------------------------------------------ outputs
def test_outputs_checked_before_any_computation(scn, reference, tmp_path, monkeypatch, capsys):
    """``evaluate --out FILE`` and ``adapt D/adapted.pt --out D`` are refused before the
    protocol runs (the protocol here would fail the test), and the input is left as it was."""
    import scenarios.adapt
    import scenarios.evaluate

    ckpt = str(reference(6) / "checkpoint.pt")
    d = tmp_path / "D"
    assert main(["adapt", ckpt, "--out", str(d)]) == 0
    adapted = (d / "adapted.pt").read_bytes()

    def no_work(*a, **k):
        raise AssertionError("computed before checking the outputs")

    monkeypatch.setattr(scenarios.adapt, "adapt", no_work)
    monkeypatch.setattr(scenarios.evaluate, "evaluate", no_work)
    capsys.readouterr()
    assert main(["adapt", str(d / "adapted.pt"), "--scenario", str(scn), "--out", str(d)]) == 2
    line = _error_line(capsys)
    assert "would overwrite this command's input" in line and "adapted.pt" in line
    assert (d / "adapted.pt").read_bytes() == adapted
    file = tmp_path / "results.txt"
    file.write_text("mine")
    assert main(["evaluate", ckpt, "--out", str(file)]) == 2
    assert f"--out {file} is a file" in _error_line(capsys)
    assert main(["train", str(scn), "--algo", "fomaml", "--out", str(file)]) == 2
    assert f"--out {file} is a file" in _error_line(capsys)
    assert file.read_text() == "mine"


def test_train_keeps_its_scenario_input(scn, tmp_path, capsys):
    """``train D/scenario.toml --out D``: rewriting it with the same resolved scenario is no
    overwrite (a run resumes from its own scenario.toml); changing it is refused."""
    out = tmp_path / "D"
    assert main(train_argv(scn, out, "--iterations", "1")) == 0
    own = out / "scenario.toml"
    text = own.read_text()
    assert main(train_argv(own, out, "--iterations", "2", "--resume")) == 0
    assert own.read_text() == text
    assert main(train_argv(own, out, "--iterations", "2", "--resume", "--set",
                           "eval.updates=3")) == 2
    assert "would overwrite this command's input" in _error_line(capsys)
    assert own.read_text() == text


# ------------------------------------------------------------------------------ non-finite
def test_diverged_training_saves_nothing(scn, tmp_path, capsys):
    """``--set train.meta_lr=1e38`` (float32 holds it; 1e308 is refused at loading): the first
    iteration's φ is infinite; training stops with
    a one-line error naming it and saves no checkpoint."""
    out = tmp_path / "D"
    assert main(train_argv(scn, out, "--set", "train.meta_lr=1e38")) == 2
    line = _error_line(capsys)
    assert "iteration 1 produced non-finite parameters" in line
    assert "no checkpoint was saved" in line
    assert not (out / "checkpoint.pt").exists()


def test_divergence_keeps_the_last_good_checkpoint(scn, tmp_path):
    """An iteration gone NaN after a checkpoint: ``TrainingDiverged`` names the iteration and
    the kept checkpoint, which still holds the finite φ; no metrics row of it is written."""
    import agents.learners
    from scenarios.scenario import load_scenario
    from scenarios.train import TrainingDiverged, train

    def make(*a, **k):
        learner = agents.learners.make_learner(*a, **k)
        step = learner.step

        def poisoned():
            m = step()
            if learner.iteration == 3:
                learner.phi["w2"].data[0, 0, 0] = float("nan")
            return m
        learner.step = poisoned
        return learner

    out = tmp_path / "D"
    with pytest.raises(TrainingDiverged, match=r"iteration 3 produced non-finite parameters "
                                               r"\(w2\).*checkpoint.pt \(iteration 2\) is kept"):
        train(load_scenario(scn, ["train.checkpoint_every=2"]), "fomaml", out,
              progress=False, log=lambda s: None, make_learner=make)
    assert load_checkpoint(out / "checkpoint.pt").meta["iteration"] == 2
    assert [r["iteration"] for r in metrics_rows(out)] == [0, 1, 2]


def test_non_finite_checkpoint_is_refused(reference, tmp_path, capsys):
    """A checkpoint with NaN parameters (written by an older version) is refused by
    ``load_checkpoint`` and ``evaluate`` instead of printing a normal-looking table."""
    doc = torch.load(reference(6) / "checkpoint.pt", weights_only=True)
    doc["params"]["b1"][..., 0] = float("inf")
    bad = tmp_path / "nan.pt"
    torch.save(doc, bad)
    with pytest.raises(CheckpointError, match=r"non-finite parameters \(b1\)"):
        load_checkpoint(bad)
    assert main(["evaluate", str(bad), "--out", str(tmp_path / "ev")]) == 2
    assert "non-finite parameters (b1)" in _error_line(capsys)


def test_result_tables_are_replaced_atomically(tmp_path):
    """A writer that fails half way through a table leaves the old file whole and no
    temporary file behind (evaluate, adapt, study, reproduce write through these)."""
    from scenarios.report import write_csv, write_json

    class Boom(Mapping):  # a row that fails when the writer reads it
        def __getitem__(self, key):
            raise RuntimeError("killed mid-write")

        def __iter__(self):
            return iter(("a", "b"))

        def __len__(self):
            return 2

    path = tmp_path / "table.csv"
    write_csv(path, [{"a": 1, "b": 2}], ("a", "b"))
    before = path.read_bytes()
    with pytest.raises(RuntimeError, match="killed mid-write"):
        write_csv(path, [{"a": 3, "b": 4}, Boom()], ("a", "b"))
    assert path.read_bytes() == before == b"a,b\r\n1,2\r\n"
    write_json(tmp_path / "doc.json", {"x": float("nan")})
    assert (tmp_path / "doc.json").read_text() == '{\n  "x": null\n}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["doc.json", "table.csv"]

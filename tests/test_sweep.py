"""``uavswarm sweep``: parsing, cells run without Ray, the results across seeds, and real Ray
sweeps (local, killed and resumed, failing cells, a two-process cluster), all on 127.0.0.1.

The Ray tests are skipped where ``ray.tune`` does not import (CI installs the ``ray`` extra).
Every Ray process runs with ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, which keeps it on the
loopback interface; the local-sweep test checks that every socket they listen on is
127.0.0.1, and every test that no Ray process of its own is left.
"""

from __future__ import annotations

import csv
import importlib
import json
import math
import os
import re
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from agents.adapt import ci95
from scenarios import sweep, sweep_cells, sweep_ray, sweep_spec
from scenarios.cli import build_parser, main
from scenarios.sweep_results import CellResult, claims_across, study_across, table_across
from scenarios.sweep_spec import SweepError
from tests._harness import timeout, wait_until
from tests._tiny import tiny_scenario

REPO = Path(__file__).resolve().parent.parent
SMALL = ["--preset", "quick", *[f"--set={kv}" for kv in (
    "train.iterations=10", "train.vanilla_iterations=10", "train.checkpoint_every=5",
    "train.validate_every=5", "train.meta_batch=4", "train.episodes=5",
    "train.validation_updates=2", "train.validation_episodes=5", "tasks.n_validation=3",
    "tasks.n_eval=6", "eval.updates=2", "eval.episodes=5", "eval.eval_episodes=3")]]
"""``paper --preset quick`` made smaller still: a cell takes about 5 s on one core."""
GRID = ["--seeds", "0-1", "--grid", "world.intruders=1,3"]
CELLS = ["s0_world.intruders=1", "s1_world.intruders=1", "s0_world.intruders=3",
         "s1_world.intruders=3"]
TINY = tiny_scenario("""
collision_check = ["swept"]
intruder_policy = ["random_walk"]
""")


def has_ray() -> bool:
    try:
        importlib.import_module("ray.tune")
    except ImportError:
        return False
    return True


needs_ray = pytest.mark.skipif(not has_ray(), reason="ray[tune] is not installed (.[ray])")


# ------------------------------------------------------------------------------ parsing
def test_seeds_and_grid_parse_like_the_help_says():
    assert sweep_spec.parse_seeds("0-3") == [0, 1, 2, 3]
    assert sweep_spec.parse_seeds("5,0,3,3") == [0, 3, 5]
    assert sweep_spec.parse_seeds("0-2,7") == [0, 1, 2, 7]
    for bad in ("3-1", "a", "1,,2", "-1", "0-99999999999", str(2 ** 63)):
        with pytest.raises(SweepError, match="--seeds"):
            sweep_spec.parse_seeds(bad)
    assert sweep_spec.parse_seeds(f"{2 ** 63 - 1}") == [2 ** 63 - 1]
    assert len(sweep_spec.parse_seeds(f"0-{sweep_spec.MAX_SEEDS - 1}")) == sweep_spec.MAX_SEEDS
    assert sweep_spec.parse_grid("world.intruders=1, 3,5") == ("world.intruders", ["1", "3", "5"])
    assert sweep_spec.parse_grid('train.hidden=[50, 20],[64,32]') == (
        "train.hidden", ["[50, 20]", "[64,32]"])
    assert sweep_spec.parse_grid('world.collision_check="swept",endpoint')[1] == ['"swept"',
                                                                           "endpoint"]
    for bad, what in (("world.intruders", "TABLE.KEY="), ("nope.x=1,2", "unknown table"),
                      ("world.intruders=1,,2", "empty"), ("world.intruders=1,1", "repeats")):
        with pytest.raises(sweep_spec.ScenarioError, match=what):
            sweep_spec.parse_grid(bad)


def _spec(tmp_path, *argv, scenario="paper"):
    args = build_parser().parse_args(["sweep", scenario, "--out", str(tmp_path), *argv])
    return sweep.spec_from_args(args)


def test_grid_values_that_would_share_a_cell_folder_are_refused(tmp_path):
    spec = _spec(tmp_path, "--seeds", "0", "--grid", "world.collision_check='swept',\"swept\"")
    with pytest.raises(SweepError, match="same cell folder 's0_world.collision_check="):
        spec.cells()


def test_only_a_session_folder_is_ever_cleaned_up(tmp_path):
    import tempfile
    real = tempfile.mkdtemp(prefix="uavswarm-ray-")
    try:
        assert sweep_ray.is_session_folder(real)
    finally:
        os.rmdir(real)
    for other in (tempfile.gettempdir(), str(tmp_path), "/", str(tmp_path / "uavswarm-ray-x")):
        assert not sweep_ray.is_session_folder(other)
    (tmp_path / ".sweep.lock").touch()
    victim = tmp_path / "keep"
    victim.mkdir()
    (tmp_path / sweep_ray.SESSION).write_text(json.dumps({"tmp": str(victim), "pid": 1}))
    with sweep_ray.local_session(tmp_path, False):
        pass
    assert victim.is_dir()  # a record pointing elsewhere is ignored, not removed


def test_cells_are_the_product_of_seeds_algos_and_grid(tmp_path):
    spec = _spec(tmp_path, "--seeds", "0-2", "--command", "train", "--algo", "fomaml,joint",
                 "--grid", "world.intruders=1,3", "--grid", "train.loss.entropy_coef=0,0.5")
    cells = spec.cells()
    assert len(cells) == 3 * 2 * 2 * 2 == len({c.id for c in cells}) == len({c.out for c in cells})
    c = next(c for c in cells if c.seed == 2 and c.algo == "joint" and
             c.grid == ("world.intruders=3", "train.loss.entropy_coef=0.5"))
    assert c.id == "s2_joint_world.intruders=3,train.loss.entropy_coef=0.5"
    assert Path(c.out) == tmp_path.resolve() / "cells" / c.id
    name = spec.experiment_name(1, 2, True)
    assert name == _spec(tmp_path, "--seeds", "0-2", "--command", "train", "--algo",
                         "fomaml,joint", "--grid", "world.intruders=1,3", "--grid",
                         "train.loss.entropy_coef=0,0.5").experiment_name(1, 2, True)
    assert name != spec.experiment_name(2, 2, True)
    for argv, what in ((["--seeds", "0", "--command", "train"], "needs --algo"),
                       (["--seeds", "0", "--algo", "fomaml"], "train only"),
                       (["--seeds", "0", "--command", "train", "--algo", "x"], "'x'"),
                       (["--seeds", "0", "--grid", "world.intruders=1", "--grid",
                         "world.intruders=2"], "twice")):
        with pytest.raises(SweepError, match=what):
            _spec(tmp_path, *argv)


def test_a_cell_runs_the_direct_command_lines(tmp_path):
    spec = _spec(tmp_path, "--seeds", "4", "--command", "train", "--algo", "vanilla", "--set",
                 "world.intruders=2", "--preset", "quick", "--grid", "eval.lr=0.1",
                 "--cell-args", "--iterations 3")
    cell = spec.cells()[0]
    cfg = sweep_cells.cell_config(spec, cell, threads=1)
    out = cell.out
    first = ["train", "paper", "--seed", "4", "--algo", "vanilla", "--out", out, "--quiet",
             "--preset=quick", "--set=world.intruders=2", "--set=eval.lr=0.1"]
    evaluate = ["evaluate", f"{out}/checkpoint.pt", "--out", f"{out}/evaluate", "--quiet"]
    assert sweep_cells.cell_argvs(cfg) == [first + ["--iterations", "3"], evaluate]
    Path(out).mkdir(parents=True)
    Path(out, "checkpoint.pt").touch()
    assert sweep_cells.cell_argvs(cfg) == [first + ["--resume", "--iterations", "3"], evaluate]
    study = _spec(tmp_path, "--seeds", "7", "--command", "study", "--cell-args",
                  "--checkpoint runs/s{seed}/checkpoint.pt")
    argv = sweep_cells.cell_argvs(sweep_cells.cell_config(study, study.cells()[0], 1))[0]
    assert argv[:4] == ["study", "paper", "--seed", "7"]
    assert argv[-2:] == ["--checkpoint", "runs/s7/checkpoint.pt"]


def test_loopback_addresses():
    for a in ("127.0.0.1:6379", "localhost:1", "ray://127.0.0.2:10001", "[::1]:6379"):
        assert sweep_ray.is_loopback(a), a
    for a in ("10.0.0.5:6379", "head:6379", "auto"):
        assert not sweep_ray.is_loopback(a), a


def test_a_local_rays_cells_run_at_the_commands_niceness(monkeypatch, tmp_path):
    """Ray adds 15 to its workers' niceness unless told otherwise: a local sweep's Ray is told
    0 (its cells run at the command's own niceness), a niceness the user set is kept, and the
    environment is restored afterwards; a cluster's Ray is not ours to set."""
    monkeypatch.delenv(sweep_ray.NICENESS_VAR, raising=False)
    with sweep_ray.ray_environment(None, str(tmp_path)):
        assert os.environ[sweep_ray.NICENESS_VAR] == "0"
    assert sweep_ray.NICENESS_VAR not in os.environ
    with sweep_ray.ray_environment("10.0.0.5:6379", None):
        assert sweep_ray.NICENESS_VAR not in os.environ
    monkeypatch.setenv(sweep_ray.NICENESS_VAR, "5")
    with sweep_ray.ray_environment(None, str(tmp_path)):
        assert os.environ[sweep_ray.NICENESS_VAR] == "5"


def test_without_ray_one_line_says_how_to_install(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    monkeypatch.setitem(sys.modules, "ray.tune", None)
    code = main(["sweep", "paper", "--seeds", "0", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1
    assert err.startswith("uavswarm sweep: error:") and 'pip install -e ".[ray]"' in err


# ------------------------------------------------------------------------------ no Ray
@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.replace('extends = "paper"', f'extends = "{REPO}/scenarios/paper.toml"'))
    return path


def test_train_and_study_cells_and_their_results_without_ray(tiny, tmp_path, monkeypatch):
    """Cells executed here (what a trial does), then the files across seeds: train +
    evaluate per algo, study per study cell; a bad value is a failed cell, not an error."""
    import torch
    monkeypatch.setattr(torch, "set_num_threads", lambda n: None)  # leave the test process be
    for command, extra, rows_file in (("train", ["--algo", "vanilla"], "sweep.csv"),
                                      ("study", [], "sweep_study.csv")):
        out = tmp_path / command
        spec = _spec(out, "--seeds", "0-1", "--command", command, *extra, scenario=str(tiny))
        for c in spec.cells():
            rec = sweep_cells.execute_cell(sweep_cells.cell_config(spec, c, 1), main)
            assert rec["status"] == "done" and not rec["skipped"]
            assert sweep_cells.execute_cell(sweep_cells.cell_config(spec, c, 1), main)["skipped"]
        assert sweep.finish(spec, spec.cells(), {}, 1.0, None, [], lambda s: None) == 0
        with open(out / rows_file) as fh:
            rows = list(csv.DictReader(fh))
        assert rows and all(r["n_seeds"] == "2" and r["seeds"] == "0 1" for r in rows)
    per_seed = [json.loads((tmp_path / "train" / "cells" / f"s{s}_vanilla" / "evaluate" /
                            "evaluate.json").read_text())["summary"]["reward"] for s in (0, 1)]
    with open(tmp_path / "train" / "sweep.csv") as fh:
        row = next(csv.DictReader(fh))
    assert float(row["reward"]) == pytest.approx(np.mean(per_seed))
    assert float(row["reward_ci"]) == pytest.approx(ci95(np.array(per_seed)))
    # the same OUT with other settings: its done cells are refused, not reported as this run's
    other = _spec(tmp_path / "train", "--seeds", "0-1", "--command", "train", "--algo", "vanilla",
                  "--set", "world.intruders=8", scenario=str(tiny))
    with pytest.raises(SweepError, match=r"cells/s0_vanilla holds a finished cell of other "
                                         r"settings .*world.intruders=8"):
        sweep_cells.execute_cell(sweep_cells.cell_config(other, other.cells()[0], 1), main)
    with pytest.raises(SweepError, match=r"holds a finished cell of other settings"):
        sweep.run_sweep(other, main, progress=False, log=lambda s: None)  # before any Ray starts
    bad = _spec(tmp_path / "bad", "--seeds", "0", "--grid", "world.intruders=-1",
                scenario=str(tiny))
    rec = sweep_cells.execute_cell(sweep_cells.cell_config(bad, bad.cells()[0], 1), main)
    assert rec["status"] == "failed" and "intruders" in rec["error"]
    assert sweep.finish(bad, bad.cells(), {}, 1.0, None, [], lambda s: None) == 1
    assert "intruders" in (tmp_path / "bad" / "sweep.md").read_text()


HOLDER = """\
import json, sys, time
from pathlib import Path
from scenarios.runfolder import hold
with hold(sys.argv[1]):
    print("held", flush=True)
    time.sleep(float(sys.argv[2]))
    if len(sys.argv) > 3:  # the holder finishes the cell before it lets go
        Path(sys.argv[1], "cell.json").write_text(json.dumps({"status": "done", "id": "x"}))
"""


def _holder(folder: Path, seconds: float, *extra: str) -> subprocess.Popen:
    """Another process holding ``folder`` (``scenarios.runfolder.hold``) for ``seconds``."""
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(folder), str(seconds), *extra],
                            env=ray_env(), stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_busy_cell_folder_waits_then_is_a_retryable_error(tiny, tmp_path, monkeypatch):
    """A cell whose folder another process holds is not a bad input (no failed record): it
    waits for the folder, runs (here: finds it done) once the holder lets go, and after
    ``BUSY_WAIT`` raises ``CellBusy`` (a trial error, which Tune retries) naming the folder
    and the holder's pid; so does a busy folder inside the cell (``evaluate/``)."""
    import pickle

    import torch

    from scenarios.runfolder import RunFolderBusy
    monkeypatch.setattr(torch, "set_num_threads", lambda n: None)
    spec = _spec(tmp_path / "sw", "--seeds", "0", "--command", "train", "--algo", "vanilla",
                 scenario=str(tiny))
    cfg = sweep_cells.cell_config(spec, spec.cells()[0], 1)
    out = Path(cfg["out"])
    out.mkdir(parents=True)
    holder = _holder(out, 30)
    monkeypatch.setattr(sweep_cells, "BUSY_WAIT", 0.5)
    with pytest.raises(sweep_cells.CellBusy, match=f"held by another uavswarm process "
                                             f"\\(pid {holder.pid}\\)") as err:
        sweep_cells.execute_cell(cfg, main)
    holder.kill()
    holder.wait()
    assert str(out) in str(err.value) and isinstance(err.value, RuntimeError)
    assert f"waiting up to 0.5 s for {out}, held by" in (out / "cell.log").read_text()
    assert not (out / "cell.json").exists()  # not recorded as failed: retried, not given up
    holder = _holder(out, 1.0, "finish")
    monkeypatch.setattr(sweep_cells, "BUSY_WAIT", 30.0)
    t0 = time.monotonic()
    assert sweep_cells.execute_cell(cfg, main)["skipped"]  # waited; found done by the holder
    assert time.monotonic() - t0 < 20 and holder.wait() == 0
    (out / "cell.json").unlink()
    holder = _holder(out / "evaluate", 60)  # the train runs, its evaluate finds a busy folder
    with pytest.raises(sweep_cells.CellBusy, match=f"evaluate exited with 2: .*pid {holder.pid}"):
        sweep_cells.execute_cell(cfg, main)
    holder.kill()
    holder.wait()
    assert (out / "checkpoint.pt").is_file() and not (out / "cell.json").exists()
    assert sweep_cells.execute_cell(cfg, main)["status"] == "done"  # the retry: free now
    busy = pickle.loads(pickle.dumps(RunFolderBusy(out, "pid 7", out / ".uavswarm.lock")))
    assert busy.holder == "pid 7" and str(busy).startswith(f"{out} is in use")


def test_table_and_claims_across_seeds():
    def cell(seed, reward, mark):
        return CellResult(f"s{seed}", seed, "(none)", None, Path("."), "done",
                          rows=[{"key": "meta-DRL", "method": "meta-DRL", "reward": reward,
                                 "data_collected": 1.0, "success_rate": 0.5}],
                          claims=[("meta-DRL wins", mark, "")])
    cells = [cell(0, 10.0, "✓"), cell(1, 14.0, "✓"), cell(2, 9.0, "≈")]
    (row,) = table_across(cells)
    assert row["n_seeds"] == 3 and row["seeds"] == "0 1 2"
    assert row["reward"] == pytest.approx(11.0)
    assert row["reward_ci"] == pytest.approx(ci95(np.array([10.0, 14.0, 9.0])))
    assert row["data_collected_ci"] == 0.0
    assert claims_across(cells) == [{"grid": "(none)", "claim": "meta-DRL wins", "n_seeds": 3,
                                     "holds": 2, "opposite": 0, "undecided": 1}]
    assert math.isnan(table_across(cells[:1])[0]["reward_ci"])


def test_table2_across_seeds_beside_the_papers_values(tmp_path, capsys):
    """``sweep.md`` of a reproduce sweep starts with Table II across seeds, ours beside the
    paper's (``PAPER_TABLE2``) as in ``report.md``; ``python -m scenarios.sweep_results OUT``
    prints the same table from ``sweep.csv``."""
    from scenarios import sweep_results
    from scenarios.reproduce import PAPER_TABLE2

    def cell(seed, reward):
        return CellResult(f"s{seed}", seed, "(none)", None, Path("."), "done", seconds=1.0,
                          rows=[{"key": k, "method": f"{k} (m)", "reward": reward + i,
                                 "data_collected": 2.0, "success_rate": 0.5}
                                for i, k in enumerate(("meta-DRL", "vanilla", "scratch"))],
                          claims=[("meta-DRL wins", "✓", "")])
    done = [cell(0, 100.0), cell(1, 110.0)]
    sweep_results.write_results(tmp_path, "reproduce", ["# Sweep: title", "", "- seeds: 0 1"],
                                done)
    md = (tmp_path / "sweep.md").read_text()
    half = ci95(np.array([100.0, 110.0]))
    first = md.split("\n## ")[1]  # the first section after the title
    assert first.startswith("Table II across seeds (2 seeds)")
    assert (f"| meta-DRL (m) | 2 | 2.00 ± 0.00 | {PAPER_TABLE2['meta-DRL'][0]:.2f} | "
            f"50.0 ± 0.0 | 83.60 | 105.0 ± {half:.1f} | 173.36 |") in first
    assert "| scratch (m) | 2 | 2.00 ± 0.00 | — | 50.0 ± 0.0 | — | 107.0 ±" in first
    assert md.index("## This sweep") > md.index("## Table II") and "- seeds: 0 1" in md
    assert sweep_results.main([str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert printed.strip() == sweep_results.table2_md(sweep_results.read_table(tmp_path))
    assert printed.strip() in first
    with pytest.raises(SystemExit):
        sweep_results.main([str(tmp_path), "--grid", "world.intruders=9"])
    assert "not in" in capsys.readouterr().err


def test_study_across_seeds_keeps_every_naming_column():
    """Study rows are grouped by all the columns that name them (a collector column too),
    and a metric undefined in one seed (NaN) is averaged over the others."""
    def cell(seed, rewards, per_encounter):
        return CellResult(f"s{seed}", seed, "(none)", None, Path("."), "done", study=[
            {"id": {"factor": "intruders", "value": "3", "collector": who}, "reward": r,
             "per_encounter": pe} for who, r, pe in zip(("straight", "avoider"), rewards,
                                                        per_encounter)])
    rows = study_across([cell(0, (1.0, 5.0), (0.5, math.nan)), cell(1, (3.0, 7.0), (0.7, 0.2))])
    assert [(r["collector"], r["n_seeds"], r["reward"]) for r in rows] == [
        ("straight", 2, 2.0), ("avoider", 2, 6.0)]
    assert rows[0]["per_encounter"] == pytest.approx(0.6)
    assert rows[1]["per_encounter"] == 0.2 and math.isnan(rows[1]["per_encounter_ci"])


# ------------------------------------------------------------------------------ with Ray
def ray_env() -> dict[str, str]:
    """The environment of every Ray process of these tests: loopback only, no statistics."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get(
        "PYTHONPATH", "")]), "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
        "RAY_USAGE_STATS_ENABLED": "0"}


def sweep_cmd(out: Path, *argv: str) -> list[str]:
    return [sys.executable, "-m", "scenarios.cli", "sweep", "paper", *SMALL, "--cpus", "2",
            "--out", str(out), *argv]


def run_sweep(out: Path, *argv: str, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(sweep_cmd(out, *argv), env=env or ray_env(), capture_output=True,
                          text=True, timeout=timeout(1800))


def ray_processes(tmp: str) -> list[int]:
    """The live processes of the Ray session whose temp folder is ``tmp``: those that run with
    ``RAY_TMPDIR=tmp`` in their environment or hold a file open under ``tmp`` (the raylet
    starts Ray's dashboard and runtime-env agents without ``RAY_TMPDIR``; they keep their logs
    open there).  What the tests look for; the sweep itself leaves its processes to Ray."""
    tag, root, pids = f"RAY_TMPDIR={tmp}".encode(), tmp.rstrip("/") + "/", []
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            if int(proc.name) == os.getpid() or not _alive(proc):
                continue
            if tag in (proc / "environ").read_bytes().split(b"\0") or root.encode() in \
                    _open_files(int(proc.name)):
                pids.append(int(proc.name))
        except OSError:  # it ended meanwhile, or is not ours to read
            continue
    return pids


def ray_is_gone(tmp: str, seconds: float = 120) -> None:
    """No process of the Ray session under ``tmp`` and no ``tmp`` left, once Ray's own shutdown
    has let its processes exit (they exit after the driver, later on a loaded machine; a killed
    driver's agents notice within about a minute) and the last of them removed the folder."""
    wait_until(lambda: not ray_processes(tmp) and not Path(tmp).exists(),
               f"the Ray session's processes and {tmp} to be gone", seconds)


def ended(tmp: str, within: float) -> bool:
    """Whether every process of the Ray session of ``tmp`` has ended, or does within
    ``within`` seconds.  A killed driver's Ray processes end with it, but for its dashboard and
    runtime-env agents, which notice that the raylet is gone within about a minute."""
    t_end = time.monotonic() + within
    while ray_processes(tmp):
        if time.monotonic() > t_end:
            return False
        time.sleep(1.0)
    return True


def _alive(proc: Path) -> bool:
    """Whether ``/proc/<pid>`` is a process that has not exited (a zombie has)."""
    return proc.joinpath("stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"


SESSIONS: list[str] = []
"""Every Ray temp folder these tests saw (local sweeps' Ray sessions, the test cluster's head)."""


@pytest.fixture(scope="module", autouse=True)
def no_ray_process_left():
    """After this module: no process of any Ray session it started lives, none of their temp
    folders is left."""
    yield
    left = {tmp: ray_processes(tmp) for tmp in SESSIONS if not ended(tmp, timeout(300))}
    assert not any(left.values()), f"Ray processes left behind: {left}"
    wait_until(lambda: not [tmp for tmp in SESSIONS if Path(tmp).exists()],
               "the Ray sessions' temp folders to be removed", 120)


def listeners(pids: set[int]) -> list[str]:
    """The local addresses that processes ``pids`` listen on (TCP and UDP)."""
    out = subprocess.run(["ss", "-H", "-ltunp"], capture_output=True, text=True).stdout
    found = []
    for line in out.splitlines():
        if {int(p) for p in re.findall(r"pid=(\d+)", line)} & pids:
            found.append(line.split()[4])
    return found


def finish(proc: subprocess.Popen, seconds: float) -> str:
    """The output of a sweep process once it has ended; one still running after ``seconds``
    seconds is stopped (SIGTERM: Tune and Ray end gracefully; SIGKILL after two minutes more)
    before the timeout is raised, so that a slow sweep does not outlive its test."""
    try:
        return proc.communicate(timeout=seconds)[0]
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.communicate(timeout=timeout(300))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
        raise


def session_tmp(out: Path, seconds: float = 600.0) -> str:
    """The local Ray temp folder of the sweep running into ``out`` (its Ray session record)."""
    t_end = time.monotonic() + timeout(seconds)
    while time.monotonic() < t_end:
        try:
            tmp = json.loads((out / sweep_ray.SESSION).read_text())["tmp"]
            SESSIONS.append(tmp)
            return tmp
        except (OSError, ValueError):
            time.sleep(0.1)
    raise AssertionError("the sweep wrote no Ray session record")


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The 2-seed x 2-grid-point sweep, watched: the addresses its processes listen on."""
    if not has_ray():
        pytest.skip("ray[tune] is not installed")
    out = tmp_path_factory.mktemp("sweep")
    proc = subprocess.Popen(sweep_cmd(out, *GRID), env=ray_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    seen: set[str] = set()
    tmp = session_tmp(out)

    def watch():
        while proc.poll() is None:
            seen.update(listeners({proc.pid, *ray_processes(tmp)}))
            time.sleep(0.5)

    watcher = threading.Thread(target=watch)
    watcher.start()
    log = finish(proc, timeout(1800))
    watcher.join()
    return {"out": out, "code": proc.returncode, "log": log, "listen": seen, "tmp": tmp}


@needs_ray
def test_local_sweep_finishes_on_loopback_and_equals_the_direct_command(swept, tmp_path):
    out = swept["out"]
    assert swept["code"] == 0, swept["log"]
    assert "4/4 done" in swept["log"]
    assert sorted(p.name for p in (out / "cells").iterdir()) == sorted(CELLS)
    # loopback only: every socket that Ray (and the driver) listened on
    assert swept["listen"], "no listening socket seen"
    assert all(a.rsplit(":", 1)[0] in ("127.0.0.1", "[::ffff:127.0.0.1]")
               for a in swept["listen"]), swept["listen"]
    # nothing left: no process of that Ray session, no temp folder
    ray_is_gone(swept["tmp"])
    # the results across seeds
    with open(out / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["grid"] for r in rows} == {"world.intruders=1", "world.intruders=3"}
    assert len(rows) == 2 * 6 and all(r["n_seeds"] == "2" for r in rows)
    md = (out / "sweep.md").read_text()
    assert "of 2 seeds" in md and "![across seeds](sweep_table2.png)" in md
    first = md.split("\n## ")[1]  # Table II across seeds beside the paper's comes first
    assert first.startswith("Table II across seeds (2 seeds)") and "| 173.36 |" in first
    assert first.count("Grid point: world.intruders=") == 2
    from scenarios.sweep_results import read_table, table2_md
    assert table2_md([r for r in read_table(out) if r["grid"] == "world.intruders=3"]) in first
    assert (out / "sweep_table2.png").stat().st_size > 0
    assert (out / "sweep_claims.csv").is_file()
    # Tune's logs stay under the sweep folder
    (exp,) = (out / "tune").iterdir()
    assert sorted(p.name for p in exp.iterdir() if p.is_dir()) == sorted(CELLS)
    assert all((exp / c / "progress.csv").is_file() for c in CELLS)
    # a cell is the direct command: the same table2.csv, byte for byte
    cell = json.loads((out / "cells" / CELLS[0] / "cell.json").read_text())
    (argv,) = cell["argv"]
    direct = tmp_path / "direct"
    argv[argv.index("--out") + 1] = str(direct)
    assert main(argv[1:]) == 0
    assert (direct / "table2.csv").read_bytes() == (out / "cells" / CELLS[0] /
                                                    "table2.csv").read_bytes()


@needs_ray
def test_killed_sweep_continues_without_recomputing_finished_cells(swept, tmp_path):
    """SIGTERM the driver once a cell is done (it stops gracefully: exit 143, state saved),
    SIGKILL the rerun once an unfinished cell has saved a checkpoint (nothing gets to clean
    up), then run it to the end: the cells done before are not run again, the others
    continue from their checkpoints, and every number equals the uninterrupted sweep's."""
    out = tmp_path / "sw"
    cells = out / "cells"

    def done():
        return {p.parent.name for p in cells.glob("*/cell.json")}

    def start(until):
        proc = subprocess.Popen(sweep_cmd(out, *GRID), env=ray_env(), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        tmp = session_tmp(out)
        while not until() and proc.poll() is None:
            time.sleep(0.1)
        return proc, tmp

    proc, tmp = start(lambda: done())
    proc.send_signal(signal.SIGTERM)  # at most 2 of the 4 cells run: one at least is left
    log = finish(proc, timeout(1200))
    assert proc.returncode == 143, log
    assert "run the same command again to continue" in log
    ray_is_gone(tmp)
    first, t0 = done(), time.time()
    proc, tmp = start(lambda: any(p.stat().st_mtime > t0 for p in cells.glob("*/*/checkpoint.pt")
                                  if p.parent.parent.name not in first))
    proc.kill()
    assert proc.wait(timeout=timeout(600)) == -signal.SIGKILL
    marks = {c: (cells / c / "cell.json").read_bytes() for c in done()}
    starts = {c: (cells / c / "cell.log").read_text().count("$ uavswarm") for c in marks}
    assert first <= set(marks) and len(marks) < 4
    res = run_sweep(out, *GRID)
    assert res.returncode == 0, res.stdout + res.stderr
    progress = [ln for ln in res.stdout.splitlines() if re.match(r"sweep \d+:\d\d: ", ln)]
    assert f"4/4 done ({len(marks)} from before)" in progress[-1]
    ray_is_gone(tmp, 300)  # the killed run's
    for c in CELLS:
        if c in marks:  # finished before the last run: not run again
            assert (cells / c / "cell.json").read_bytes() == marks[c]
            assert (cells / c / "cell.log").read_text().count("$ uavswarm") == starts[c]
        assert (cells / c / "table2.csv").read_bytes() == (
            swept["out"] / "cells" / c / "table2.csv").read_bytes()
    assert "resuming fomaml" in "".join((cells / c / "cell.log").read_text() for c in CELLS)
    assert (out / "sweep.csv").read_bytes() == (swept["out"] / "sweep.csv").read_bytes()


@needs_ray
def test_failing_cells_are_reported_and_the_others_finish(tmp_path):
    """One cell rejects its grid value (not retried); another loses its worker (killed: a
    Tune error, with --max-failures 0 not retried); the third finishes."""
    out = tmp_path / "sw"
    argv = ["--seeds", "0", "--grid", "world.intruders=-1,1,3", "--max-failures", "0"]
    proc = subprocess.Popen(sweep_cmd(out, *argv), env=ray_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    tmp = session_tmp(out)
    victim = out / "cells" / "s0_world.intruders=3"
    while not (victim / "fomaml" / "checkpoint.pt").is_file() and proc.poll() is None:
        time.sleep(0.1)
    workers = [p for p in ray_processes(tmp) if str(victim).encode() in _open_files(p)]
    assert workers, "no worker runs the victim cell"
    os.kill(workers[0], signal.SIGKILL)
    log = finish(proc, timeout(1200))
    assert proc.returncode == 1, log
    assert "cell s0_world.intruders=-1 failed:" in log and "intruders" in log
    assert "cell s0_world.intruders=3 failed:" in log
    md = (out / "sweep.md").read_text()
    assert "| s0_world.intruders=1 | 0 | world.intruders=1 | done |" in md
    assert "| s0_world.intruders=-1 | 0 | world.intruders=-1 | failed |" in md
    ray_is_gone(tmp)


def _open_files(pid: int) -> bytes:
    """The targets of a process's open files, joined (which cell folder it writes in)."""
    names = []
    try:
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            names.append(os.readlink(fd).encode())
    except OSError:  # it ended meanwhile
        pass
    return b"\n".join(names)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@needs_ray
def test_two_process_cluster_on_loopback(tmp_path):
    """``ray start --head`` on a free loopback port in a temp folder, a sweep that joins it
    with --address 127.0.0.1:PORT, then that head stopped: its processes only (found by
    their RAY_TMPDIR), not every Ray process of the user as ``ray stop`` would."""
    head = Path(f"/tmp/uavswarm-test-head-{secrets.token_hex(4)}")  # short: Ray's sockets
    head.mkdir()
    SESSIONS.append(str(head))
    token = head / "auth_token"
    token.write_text(secrets.token_hex(32))
    # its workers at the test's niceness, as a local sweep's (Ray's default of +15 lets any
    # other work on a loaded machine starve the cells)
    env = {**ray_env(), "RAY_TMPDIR": str(head), "RAY_AUTH_TOKEN_PATH": str(token),
           sweep_ray.NICENESS_VAR: "0"}
    port = free_port()
    try:
        subprocess.run([sys.executable, "-m", "ray.scripts.scripts", "start", "--head",
                        f"--port={port}", f"--temp-dir={head}", "--num-cpus=2",
                        "--include-dashboard=false", "--disable-usage-stats"],
                       env=env, check=True, capture_output=True, timeout=timeout(600))
        pids = set(ray_processes(str(head)))
        assert pids and all(a.rsplit(":", 1)[0] in ("127.0.0.1", "[::ffff:127.0.0.1]")
                            for a in listeners(pids))
        out = tmp_path / "sw"
        cmd = sweep_cmd(out, "--seeds", "0-1", "--address", f"127.0.0.1:{port}")
        del cmd[cmd.index("--cpus"):cmd.index("--cpus") + 2]
        res = subprocess.run(cmd, env=env, capture_output=True, text=True,
                             timeout=timeout(1800))
        assert res.returncode == 0, res.stdout + res.stderr
        assert f"on the Ray cluster at 127.0.0.1:{port}" in res.stdout
        assert all(json.loads((out / "cells" / f"s{s}" / "cell.json").read_text())["status"]
                   == "done" for s in (0, 1))
    finally:
        _stop_head(str(head))
    wait_until(lambda: not ray_processes(str(head)), "the Ray head's processes to end", 120)


def _stop_head(head: str) -> None:
    """Stop the test head's processes (SIGTERM, then SIGKILL what remains) and its folder."""
    import shutil
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in ray_processes(head):
            try:
                os.kill(pid, sig)
            except OSError:
                pass
        t_end = time.monotonic() + 10
        while ray_processes(head) and time.monotonic() < t_end:
            time.sleep(0.2)
    shutil.rmtree(head, ignore_errors=True)


def test_ray_address_local_is_the_loopback_local_ray(monkeypatch):
    """``--address local`` (Ray's "start a new cluster") and ``RAY_ADDRESS=local`` mean the
    sweep's own local Ray on 127.0.0.1, not a Ray started on the network address."""
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert sweep.ray_address(None) is None and sweep.ray_address("local") is None
    assert sweep.ray_address("127.0.0.1:6379") == "127.0.0.1:6379"
    monkeypatch.setenv("RAY_ADDRESS", "local")
    assert sweep.ray_address(None) is None
    monkeypatch.setenv("RAY_ADDRESS", "10.0.0.5:6379")
    assert sweep.ray_address(None) == "10.0.0.5:6379"
    assert sweep.ray_address("LOCAL") is None

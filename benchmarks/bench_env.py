"""Env-steps per second: the PettingZoo loop, the batched core, MPE2's and VMAS's simple_spread.

One run, one machine, one table::

    python benchmarks/bench_env.py              # ~3 s per measurement
    python benchmarks/bench_env.py --quick      # ~0.5 s per measurement
    python benchmarks/bench_env.py --compare mpe2   # only MPE2 beside uavswarm (or: none)
    python benchmarks/bench_env.py --tune-malloc    # glibc keeps freed memory (see below)

The comparison libraries come with ``pip install -e ".[bench]"``; one asked for by
``--compare`` (default: both) that is missing is an error, not a silently empty row.  MPE2's
``simple_spread`` (``simple_spread_v4``, or ``_v3`` in older releases) is stepped as a
PettingZoo ``ParallelEnv`` like ours; VMAS's ``simple_spread`` (4 agents, discrete actions, on
the CPU, one torch thread) at the same batch sizes as the core, without resets (its
episodes do not end).

An *env-step* is one slot of one episode for every agent in it: a ``ParallelEnv.step`` is one,
a ``Core.step`` at batch size B is B.  Every measurement plays random actions (a fresh draw per
step; intruders random-walk as in the paper), restarts finished episodes (``reset()`` when the
ParallelEnv has no agents left; ``autoreset=True`` for the core) and builds every agent's
observation at every step (the rows "no intruder obs": the collectors' only,
``Core.step(..., intruder_obs=False)``, all that a rollout whose intruders random-walk reads).
Each measurement is split into 5 chunks after a warm-up, the chunks of all rows interleaved
(so a change of load hits every row alike); the table gives the median chunk rate (the
machines are shared and noisy) and the best one, and the median rate
per second of CPU time of the benchmark's thread (``time.thread_time``), which another job's
load on the shared machine changes far less than the wall-time rates.

``--tune-malloc`` raises glibc's mmap and trim thresholds for this process before anything
runs (``keep_freed_memory``): at large B a step's fresh observation arrays (2 MB at B = 8192)
are otherwise often handed back to the OS when freed and faulted in again by the next step.
The library never does this itself (it does not change its process); the option shows what a
program that opts in gets, and applies to every row of the run alike.
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, ROOT)

from uavswarm import Core, TaskSampler, WorldConfig  # noqa: E402

CHUNKS = 5
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3


def keep_freed_memory() -> bool:
    """Let glibc keep freed memory in this process (``mallopt``: mmap threshold 256 MB, or the
    largest this glibc accepts, trim threshold 512 MB, top pad 64 MB); returns whether every
    setting was taken (False off glibc)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        name = ctypes.util.find_library("c")
        if name is None:
            return False
        try:
            mallopt = ctypes.CDLL(name).mallopt
        except (OSError, AttributeError):
            return False
    # some glibc versions refuse an mmap threshold above HEAP_MAX_SIZE / 2 (32 MB on 64-bit)
    ok = any(mallopt(_M_MMAP_THRESHOLD, size) for size in (256 << 20, 32 << 20, 512 << 10))
    ok = bool(mallopt(_M_TRIM_THRESHOLD, 512 << 20)) and ok
    return bool(mallopt(_M_TOP_PAD, 64 << 20)) and ok


def measure(steps: dict[str, Callable[[], int]], seconds: float, warmup: float
            ) -> dict[str, tuple[float, float, float]]:
    """Call each ``step`` (which returns how many env-steps it made) for about ``seconds`` in
    all, after ``warmup`` seconds; returns ``{name: (median, best, median per CPU-second)}``
    env-steps per second of wall time, and per second of this thread's CPU time
    (``time.thread_time``: what the step cost, whatever else the shared machine runs).

    The chunks are interleaved (chunk 1 of every row, then chunk 2, ...) so that a change of
    load on a shared machine hits every row alike and the ratios stay meaningful."""
    for step in steps.values():
        end = time.perf_counter() + warmup
        while time.perf_counter() < end:
            step()
    rates: dict[str, list[float]] = {name: [] for name in steps}
    cpu: dict[str, list[float]] = {name: [] for name in steps}
    for _ in range(CHUNKS):
        for name, step in steps.items():
            n, t0, c0 = 0, time.perf_counter(), time.thread_time()
            end = t0 + seconds / CHUNKS
            while True:
                n += step()
                t = time.perf_counter()
                if t >= end:
                    break
            rates[name].append(n / (t - t0))
            cpu[name].append(n / max(time.thread_time() - c0, 1e-9))
    return {name: (statistics.median(r), max(r), statistics.median(cpu[name]))
            for name, r in rates.items()}


class ParallelLoop:
    """A PettingZoo ``ParallelEnv`` stepped in a Python loop with random actions."""

    def __init__(self, env, seed: int = 0) -> None:
        self.env = env
        self.rng = np.random.default_rng(seed)
        env.reset(seed=seed)
        self.n = {a: int(env.action_space(a).n) for a in env.possible_agents}
        self._pool = iter(())

    def _rand(self) -> int:
        try:
            return next(self._pool)
        except StopIteration:  # draw random numbers in blocks: the loop measures the env
            self._pool = iter(self.rng.integers(0, 2**31, 4096).tolist())
            return next(self._pool)

    def __call__(self) -> int:
        env = self.env
        if not env.agents:
            env.reset()
        env.step({a: self._rand() % self.n[a] for a in env.agents})
        return 1


class CoreLoop:
    """The batched core at batch size B, random collector actions, ``autoreset=True``;
    ``intruder_obs=False`` builds the collectors' observations only (what a rollout with
    random-walk intruders reads)."""

    def __init__(self, cfg: WorldConfig, B: int, seed: int = 0, intruder_obs: bool = True
                 ) -> None:
        self.core = Core(cfg, batch_size=B)
        self.core.reset(TaskSampler(cfg).sample(B, seed=seed), seed=seed)
        self.rng = np.random.default_rng(seed + 1)
        self.shape, self.n, self.B = (B, cfg.collectors), cfg.n_actions, B
        self.intruder_obs = intruder_obs

    def __call__(self) -> int:
        self.core.step(self.rng.integers(0, self.n, self.shape), autoreset=True,
                       intruder_obs=self.intruder_obs)
        return self.B


def uavswarm_parallel_env():
    """``uavswarm.parallel_env()`` if the env module is importable, else the reason why not."""
    try:
        import uavswarm

        return uavswarm.parallel_env(), None
    except Exception as e:  # the env module is written concurrently; report, don't crash
        return None, f"{type(e).__name__}: {e}"


class VmasLoop:
    """VMAS's ``simple_spread`` at batch size B: random discrete actions, 4 agents."""

    def __init__(self, B: int, seed: int = 0) -> None:
        import torch
        import vmas

        torch.set_num_threads(1)  # 2 threads on 2 busy cores measured up to 20x slower
        self.env = vmas.make_env("simple_spread", num_envs=B, device="cpu",
                                 continuous_actions=False, n_agents=4, seed=seed)
        self.env.reset()
        self.gen = torch.Generator().manual_seed(seed)
        self.torch, self.B = torch, B

    def __call__(self) -> int:
        t = self.torch
        self.env.step([t.randint(0, 5, (self.B,), generator=self.gen) for _ in self.env.agents])
        return self.B


def mpe2_simple_spread():
    """MPE2's ``simple_spread`` as a ParallelEnv, under either name its releases use."""
    import importlib

    for name in ("simple_spread_v4", "simple_spread_v3"):
        try:
            return importlib.import_module(f"mpe2.{name}").parallel_env(), name
        except ModuleNotFoundError as e:
            if e.name not in (f"mpe2.{name}",):
                raise
    raise ModuleNotFoundError("mpe2 has neither simple_spread_v4 nor simple_spread_v3")


def need(library: str):
    """Import a comparison library that was asked for, or exit naming it."""
    import importlib

    try:
        return importlib.import_module(library)
    except ImportError as e:
        sys.exit(f"bench_env: --compare {library} needs {library} ({type(e).__name__}: {e}); "
                 f"pip install -e \".[bench]\" or pass --compare none")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=None,
                   help="seconds per measurement (default 3; 0.5 with --quick)")
    p.add_argument("--quick", action="store_true", help="short measurements (a smoke run)")
    p.add_argument("--batch", type=int, nargs="+", default=[1, 400, 8192],
                   help="core batch sizes (default 1 400 8192)")
    p.add_argument("--compare", nargs="+", default=["mpe2", "vmas"],
                   choices=["mpe2", "vmas", "none"],
                   help="comparison libraries (default mpe2 vmas; each must be installed)")
    p.add_argument("--tune-malloc", action="store_true",
                   help="let glibc keep freed memory in this process (keep_freed_memory)")
    args = p.parse_args(argv)
    if args.tune_malloc and not keep_freed_memory():
        sys.exit("bench_env: --tune-malloc: glibc's mallopt is not available here")
    compare = [c for c in args.compare if c != "none"]
    for lib in compare:
        need(lib)
    seconds = args.seconds if args.seconds is not None else (0.5 if args.quick else 3.0)
    warmup = min(1.0, seconds / 3)
    cfg = WorldConfig()

    print(f"# {platform.node()} | {platform.processor() or platform.machine()} | "
          f"{os.cpu_count()} CPUs | Python {platform.python_version()} | numpy {np.__version__}")
    print(f"# world: the paper's defaults (C={cfg.collectors}, N={cfg.intruders}, "
          f"T={cfg.horizon}); {seconds:g} s per measurement, median of {CHUNKS} chunks; "
          f"malloc {'tuned (--tune-malloc)' if args.tune_malloc else 'as glibc sets it'}")
    rows: list[tuple[str, str, Callable[[], int] | None, str]] = []
    env, why = uavswarm_parallel_env()
    rows.append(("uavswarm.parallel_env() loop", "1", ParallelLoop(env) if env else None,
                 why or ""))
    for B in args.batch:
        rows.append(("uavswarm Core.step, autoreset", str(B), CoreLoop(cfg, B), ""))
    for B in args.batch:
        rows.append(("uavswarm Core.step, no intruder obs", str(B),
                     CoreLoop(cfg, B, intruder_obs=False), ""))
    if "mpe2" in compare:
        env, name = mpe2_simple_spread()
        rows.append((f"mpe2 {name} loop", "1", ParallelLoop(env), ""))
    if "vmas" in compare:
        for B in args.batch:
            rows.append(("vmas simple_spread", str(B), VmasLoop(B), ""))
    got = measure({f"{name} [{batch}]": step for name, batch, step, _ in rows if step},
                  seconds, warmup)
    rate = {f"{name} [{batch}]": got.get(f"{name} [{batch}]", (float("nan"),) * 3)
            for name, batch, _, _ in rows}

    w = max(len(r[0]) for r in rows)
    print(f"\n| {'what':<{w}} | {'B':>5} | {'env-steps/s':>13} | {'best chunk':>13} | "
          f"{'µs per call':>11} | {'per CPU-second':>14} | {'CPU µs/call':>11} |")
    print(f"|{'-' * (w + 2)}|{'-' * 7}|{'-' * 15}|{'-' * 15}|{'-' * 13}|{'-' * 16}|{'-' * 13}|")
    for name, batch, step, note in rows:
        if step is None:
            print(f"| {name:<{w}} | {batch:>5} | {'n/a':>13} | {'':>13} | {'':>11} | "
                  f"{'':>14} | {'':>11} | {note}")
            continue
        med, best, cpu = rate[f"{name} [{batch}]"]
        print(f"| {name:<{w}} | {batch:>5} | {med:>13,.0f} | {best:>13,.0f} | "
              f"{1e6 * int(batch) / med:>11,.1f} | {cpu:>14,.0f} | "
              f"{1e6 * int(batch) / cpu:>11,.1f} |")
    print()
    for line in ratios(rate, args.batch):
        print(line)
    return 0


def ratios(rate: dict, batches: list[int]) -> list[str]:
    """The ratios the targets name: our PettingZoo loop over MPE2's, and the core
    over VMAS at each batch size; of the wall-time rates (median chunks) and, in brackets, of
    the CPU-time rates."""
    def both(a: str, b: str) -> str:
        return f"{rate[a][0] / rate[b][0]:.2f}× (CPU time: {rate[a][2] / rate[b][2]:.2f}×)"

    ours = "uavswarm.parallel_env() loop [1]"
    out = [f"uavswarm.parallel_env() loop / {k[:-4]}: {both(ours, k)}"
           for k in rate if k.startswith("mpe2 ")]
    for B in batches:
        core, vmas = f"uavswarm Core.step, autoreset [{B}]", f"vmas simple_spread [{B}]"
        if vmas in rate:
            out.append(f"Core.step / vmas simple_spread at B = {B}: {both(core, vmas)}")
    return out


if __name__ == "__main__":
    sys.exit(main())

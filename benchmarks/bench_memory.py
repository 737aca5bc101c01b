"""Peak memory (resident set size) of a whole ``uavswarm reproduce`` run.

    python benchmarks/bench_memory.py                          # reproduce paper_adapt, full size
    python benchmarks/bench_memory.py --preset quick           # the quick reproduction (~1 min)
    python benchmarks/bench_memory.py --scenario paper --threads 1

Runs ``python -m scenarios.cli reproduce SCENARIO --threads T --out DIR --quiet`` (every
training, the figures and Table II, in one process) as a child process and prints its wall
time and peak resident set: the kernel's high-water mark of the child (``ru_maxrss`` of
``getrusage(RUSAGE_CHILDREN)``, read when it has exited), and the largest of the resident
sizes sampled every ``--interval`` seconds from ``/proc`` (``VmRSS``) with the time it
was reached.  ``--out`` keeps the run folder (default: a temporary one, removed); an existing
run folder resumes, which does not measure a whole run.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def rss_kib(pid: int) -> int | None:
    """The process's current resident set (KiB) from ``/proc``, or None once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def measure(cmd: list[str], interval: float) -> dict:
    """Run ``cmd``; its exit code, wall seconds, peak RSS (MiB) and the sampled peak."""
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd, cwd=ROOT)
    peak, peak_at = 0, 0.0
    while child.poll() is None:
        kib = rss_kib(child.pid)
        if kib is not None and kib > peak:
            peak, peak_at = kib, time.perf_counter() - t0
        time.sleep(interval)
    wall = time.perf_counter() - t0
    hwm = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # KiB on Linux
    return {"code": child.returncode, "wall": wall, "peak_mib": hwm / 1024,
            "sampled_mib": peak / 1024, "sampled_at": peak_at}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper_adapt")
    ap.add_argument("--preset", default=None, help="e.g. quick (default: full size)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads of the run")
    ap.add_argument("--out", default=None, help="keep the run folder here")
    ap.add_argument("--interval", type=float, default=0.5, help="seconds between samples")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or os.path.join(tmp, args.scenario)
        cmd = [sys.executable, "-m", "scenarios.cli", "reproduce", args.scenario,
               "--threads", str(args.threads), "--out", out, "--quiet"]
        if args.preset:
            cmd += ["--preset", args.preset]
        print("command:", " ".join(cmd[1:]))
        r = measure(cmd, args.interval)
    print(f"exit code {r['code']}, wall {r['wall']:.1f} s")
    print(f"peak RSS {r['peak_mib']:.0f} MiB (ru_maxrss); sampled peak {r['sampled_mib']:.0f} MiB "
          f"at {r['sampled_at']:.0f} s")
    return r["code"]


if __name__ == "__main__":
    sys.exit(main())

"""Do the quick reproductions still write the recorded Table II?  (A refactor changes no number.)

    python benchmarks/check_golden.py            # compare with benchmarks/golden/*.csv
    python benchmarks/check_golden.py --record   # record the current tables as the new golden

Runs ``uavswarm reproduce paper --preset quick`` and ``uavswarm reproduce paper_adapt --preset
quick`` (default seeds) into a temporary folder and compares each ``table2.csv`` with
``benchmarks/golden/<scenario>_quick_table2.csv``.  A change that is meant to move numbers
records new tables with ``--record`` and says which and why in its commit and the README.

What "the same" means: on the machine that recorded them, the tables are byte-identical.  On
another CPU the last bits of float sums can differ (another instruction set, another order of
the vectorised sums), and they show in about the ninth significant digit; so a table that is
not byte-identical still passes when it has the same rows and columns and every number is
within a relative ``--rtol`` (default 1e-6) of the recorded one, and the line printed says so.
``--exact`` asks for the bytes.  Exit code 0 when every table passes, 1 otherwise.

That bound holds for ``paper``, whose policies collapse onto one trajectory.  ``paper_adapt``'s
training is chaotic in those last bits: a difference in the ninth digit of one gradient sends
the sampled trajectories apart, and on another CPU its table differs from the second digit on
(meta-DRL adapted collected 2.14 on the machine that first recorded it, 2.24 on CI's kind).  So
the golden tables are recorded on the machine kind CI runs on (2-core AMD EPYC with AVX2, torch
2.13.0's CPU wheel); elsewhere record your own (``--record``) before a refactor and compare
against it after.
"""

from __future__ import annotations

import argparse
import csv
import difflib
import io
import math
import shutil
import sys
import tempfile
from pathlib import Path

from scenarios.cli import main as uavswarm

GOLDEN = Path(__file__).resolve().parent / "golden"
SCENARIOS = ("paper", "paper_adapt")
RTOL = 1e-6
"""The relative bound on each number of a table that is not byte-identical (another CPU)."""


def largest_difference(old: str, new: str) -> float | None:
    """The largest relative difference between the numbers of two CSV tables with the same
    rows, columns and text cells; None when they differ in anything but numbers."""
    a, b = (list(csv.reader(io.StringIO(t))) for t in (old, new))
    if len(a) != len(b) or any(len(r) != len(s) for r, s in zip(a, b)):
        return None
    worst = 0.0
    for x, y in ((x, y) for r, s in zip(a, b) for x, y in zip(r, s)):
        if x == y:
            continue
        try:
            fx, fy = float(x), float(y)
        except ValueError:
            return None
        if math.isnan(fx) or math.isnan(fy):
            return None
        worst = max(worst, abs(fx - fy) / max(abs(fx), abs(fy)))
    return worst


def run(scenario: str, out: Path) -> Path:
    code = uavswarm(["reproduce", scenario, "--preset", "quick", "--out", str(out), "--quiet"])
    if code != 0:
        raise SystemExit(f"uavswarm reproduce {scenario} --preset quick exited with {code}")
    return out / "table2.csv"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", action="store_true", help="overwrite the golden tables")
    ap.add_argument("--rtol", type=float, default=RTOL,
                    help=f"relative bound on each number of a table that is not byte-identical "
                         f"(another CPU; default {RTOL:g})")
    ap.add_argument("--exact", action="store_true", help="require byte-identical tables")
    args = ap.parse_args()
    same = True
    with tempfile.TemporaryDirectory() as tmp:
        for scn in SCENARIOS:
            table = run(scn, Path(tmp) / scn)
            golden = GOLDEN / f"{scn}_quick_table2.csv"
            if args.record:
                shutil.copyfile(table, golden)
                print(f"{scn}: recorded {golden}")
                continue
            new, old = table.read_text(), golden.read_text()
            if new == old:
                print(f"{scn}: table2.csv byte-identical to {golden.name}")
                continue
            worst = largest_difference(old, new)
            if not args.exact and worst is not None and worst <= args.rtol:
                print(f"{scn}: table2.csv within a relative {worst:.1e} of {golden.name} (not "
                      f"byte-identical: the bound for another CPU is {args.rtol:g})")
                continue
            same = False
            print(f"{scn}: table2.csv differs from {golden.name}:")
            sys.stdout.writelines(difflib.unified_diff(
                old.splitlines(True), new.splitlines(True), golden.name, "now"))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

"""Do the quick reproductions still write the recorded Table II?  (A refactor changes no number.)

    python benchmarks/check_golden.py            # compare with benchmarks/golden/*.csv
    python benchmarks/check_golden.py --record   # record the current tables as the new golden

Runs ``uavswarm reproduce paper --preset quick`` and ``uavswarm reproduce paper_adapt --preset
quick`` (default seeds, about 50 s on 2 cores together) into a temporary folder and compares each
``table2.csv`` byte for byte with ``benchmarks/golden/<scenario>_quick_table2.csv``.  A change
that is meant to move numbers records new tables with ``--record`` and says which and why in its
commit and the README.  Exit code 0 when every table is identical, 1 otherwise.
"""

from __future__ import annotations

import argparse
import difflib
import shutil
import sys
import tempfile
from pathlib import Path

from scenarios.cli import main as uavswarm

GOLDEN = Path(__file__).resolve().parent / "golden"
SCENARIOS = ("paper", "paper_adapt")


def run(scenario: str, out: Path) -> Path:
    code = uavswarm(["reproduce", scenario, "--preset", "quick", "--out", str(out), "--quiet"])
    if code != 0:
        raise SystemExit(f"uavswarm reproduce {scenario} --preset quick exited with {code}")
    return out / "table2.csv"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", action="store_true", help="overwrite the golden tables")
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
            same = False
            print(f"{scn}: table2.csv differs from {golden.name}:")
            sys.stdout.writelines(difflib.unified_diff(
                old.splitlines(True), new.splitlines(True), golden.name, "now"))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

"""Training-curve summary of a diagnostic run: per 50 iterations, the collision rate of the
sampled training episodes (after the inner loop), collisions per encounter and lost %.

    python docs/results/paper_avoid/levers/trend.py base rel   # runs/diag/<name>/fomaml
"""

import json
import sys

import numpy as np


def trend(path: str) -> str:
    """One line: ``start:collision%/per-encounter%/lost%`` for each block of 50 iterations."""
    with open(path) as fh:
        rows = [json.loads(line) for line in fh][1:]
    out = []
    for a in range(0, len(rows), 50):
        block = rows[a:a + 50]
        c = np.mean([r["cause_collision"] for r in block])
        e = np.mean([r["encounters"] for r in block])
        lost = np.mean([r["cause_lost"] for r in block])
        out.append(f"{a}:{100 * c:.1f}%/{100 * c / e:.1f}pe/lost{100 * lost:.0f}")
    return " ".join(out)


if __name__ == "__main__":
    for name in sys.argv[1:]:
        path = name if name.endswith(".jsonl") else f"runs/diag/{name}/fomaml/metrics.jsonl"
        print(name, trend(path))

"""Meta-gradient and entropy statistics of one FOMAML run, from its metrics file.

Whether FOMAML's meta-gradient vanishes (docs/reproduction.md, "Why the paper's
hyperparameters do not meta-learn here"): the norms of the first five meta-iterations, the
median norm and the share of meta-iterations below 0.01, the policies' mean entropy after the
inner loop (``entropy``) and φ's own mean entropy over the last 100 meta-iterations
(``before_entropy``, measured on the first inner batch).

Usage: ``python benchmarks/metagrad_stats.py RUN/fomaml_metrics.jsonl [--at 15 30]`` (what
``uavswarm reproduce ... --out RUN`` writes; a ``uavswarm train --algo fomaml`` folder's
``metrics.jsonl`` too); ``--at`` also prints φ's entropy at the given meta-iterations.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def stats(rows: list[dict]) -> dict[str, float | list[float]]:
    """The statistics of the rows that carry a ``meta_grad_norm`` (one per meta-iteration)."""
    it = [r for r in rows if "meta_grad_norm" in r]
    if not it:
        raise SystemExit("no row with a meta_grad_norm: not a FOMAML run's metrics")
    norms = sorted(r["meta_grad_norm"] for r in it)
    n = len(norms)
    last = it[-100:]
    return {"iterations": n,
            "first_norms": [round(r["meta_grad_norm"], 2) for r in it[:5]],
            "median_norm": norms[n // 2],
            "below_0.01_percent": 100 * sum(x < 0.01 for x in norms) / n,
            "entropy_after_inner_loop": sum(r["entropy"] for r in it) / n,
            "phi_entropy_last_100": sum(r["before_entropy"] for r in last) / len(last)}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("metrics", type=Path, help="a FOMAML run's metrics.jsonl")
    parser.add_argument("--at", type=int, nargs="*", default=[], metavar="ITERATION",
                        help="also print phi's entropy at these meta-iterations")
    args = parser.parse_args(argv)
    if not args.metrics.is_file():
        raise SystemExit(f"no such metrics file: {args.metrics}")
    rows = [json.loads(line) for line in args.metrics.read_text().splitlines() if line.strip()]
    s = stats(rows)
    print(f"{s['iterations']} meta-iterations; first five norms {s['first_norms']}")
    print(f"median norm {s['median_norm']:.5f}; below 0.01 in {s['below_0.01_percent']:.1f} %")
    print(f"mean entropy after the inner loop {s['entropy_after_inner_loop']:.4f} nats")
    print(f"mean entropy of phi, last 100 {s['phi_entropy_last_100']:.3f}")
    by_iteration = {r.get("iteration"): r for r in rows if "meta_grad_norm" in r}
    for i in args.at:
        if i not in by_iteration:
            raise SystemExit(f"--at {i}: no meta-iteration {i} in {args.metrics}")
        print(f"entropy of phi at meta-iteration {i}: {by_iteration[i]['before_entropy']:.3f}")


if __name__ == "__main__":
    main()

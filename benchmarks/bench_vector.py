"""Gymnasium vector envs of ``uavswarm/Collector-v0``: the batched core against ``"sync"``.

One run, one machine, both rows and their ratio::

    python benchmarks/bench_vector.py                  # N = 1024, ~3 s per row
    python benchmarks/bench_vector.py --num-envs 64 --seconds 1

Both rows are ``gymnasium.make_vec("uavswarm/Collector-v0", num_envs=N, ...)``:
``vectorization_mode="vector_entry_point"`` (:class:`uavswarm.vector.CollectorVectorEnv`, one
``Core`` with B = N) and ``"sync"`` (Gymnasium's ``SyncVectorEnv`` over N
``CollectorGymEnv``).  Each ``step`` plays uniform random collector actions (the intruders
random-walk), autoresets finished sub-envs (Gymnasium's next-step mode in both) and returns
observations and infos for every sub-env; one vector step counts N env-steps.  Rates are
``bench_env.measure``'s: median (and best) of 5 interleaved chunks after a warm-up.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
for p in (os.path.dirname(HERE), HERE):  # run from a checkout without installing
    if p not in sys.path:
        sys.path.insert(0, p)

import gymnasium  # noqa: E402
from bench_env import measure  # noqa: E402

import uavswarm  # noqa: E402, F401  (registers uavswarm/Collector-v0)

MODES = ("vector_entry_point", "sync")


def stepper(mode: str, num_envs: int, seed: int):
    """A no-argument function doing one vector step of a fresh env (returns N env-steps)."""
    env = gymnasium.make_vec("uavswarm/Collector-v0", num_envs=num_envs, vectorization_mode=mode)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    n_act = int(env.single_action_space.n)

    def step() -> int:
        env.step(rng.integers(0, n_act, num_envs))
        return num_envs

    return step


def main(argv: list[str] | None = None) -> dict[str, float]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=int, default=1024)
    ap.add_argument("--seconds", type=float, default=3.0, help="per row")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        steps = {m: stepper(m, args.num_envs, args.seed) for m in MODES}
        rates = measure(steps, args.seconds, warmup=min(1.0, args.seconds / 3))
    print(f"# uavswarm/Collector-v0, N = {args.num_envs} sub-envs, {platform.processor() or ''}"
          f" {platform.python_version()}, numpy {np.__version__}, gymnasium "
          f"{gymnasium.__version__}")
    print("| vectorization_mode | env-steps/s (median) | best |")
    print("|---|---|---|")
    for m in MODES:
        med, best = rates[m]
        print(f"| {m} | {med:,.0f} | {best:,.0f} |")
    ratio = rates["vector_entry_point"][0] / rates["sync"][0]
    print(f"ratio vector_entry_point / sync: {ratio:.0f}x")
    return {m: rates[m][0] for m in MODES} | {"ratio": ratio}


if __name__ == "__main__":
    main()

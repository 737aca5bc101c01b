"""An intruder policy of your own code, swapped into the study, evaluation and training.

Any module importable from the working folder can give the ``uavswarm`` command an intruder
policy as an import path ``package.module:factory``: the factory is called with the world
(``uavswarm.WorldConfig``) and returns an object whose ``act(obs, rng)`` maps the intruders'
observations ``[n, D]`` to ``[n]`` heading actions.  From the repository root::

    uavswarm study pursuing_intruders --intruder-policy examples.custom_intruder:make
    uavswarm evaluate docs/results/paper_adapt/fomaml/checkpoint.pt \\
        --scenario pursuing_intruders --intruder-policy examples.custom_intruder:make
    uavswarm train pursuing_intruders --algo fomaml \\
        --intruder-policy examples.custom_intruder:make --intruder-mix 0.5

    python examples/custom_intruder.py            # the same three calls at tiny sizes

The command checks the policy against the intruders' spaces before it plays (actions of the
wrong shape or range, a factory that fails, a module or name that does not exist: one line
naming the spec; ``agents.baselines.intruder_policy``, which reads it, is the same call from
Python: ``intruder_policy("examples.custom_intruder:make", cfg)``).

:class:`Interceptor` reads only its own observation.  Of the UAVs it senses it takes those that
fly at the collector's speed (a collector flies ``collector_step`` a slot, an intruder
``intruder_step``: the observed velocity tells them apart) and flies the heading that brings it
nearest to where the nearest of them will be after the slot if it flies straight on; without
one in sight it walks randomly, as the paper's intruders do.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from uavswarm import WorldConfig
from uavswarm.core import random_walk_actions
from uavswarm.layout import observation_layout, sensed_offset


class Interceptor:
    """Lead pursuit of the nearest sensed collector (module docstring)."""

    def __init__(self, cfg: WorldConfig) -> None:
        self.cfg = cfg
        n = cfg.intruder_headings
        angles = 2 * np.pi * np.arange(n) / n
        self.moves = cfg.intruder_step * np.stack([np.cos(angles), np.sin(angles)], -1)

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        cfg, lay = self.cfg, observation_layout(self.cfg, "intruder")
        obs = np.asarray(obs, np.float64)
        out = random_walk_actions(rng, (len(obs),), cfg).astype(np.int64)
        best = np.full(len(obs), np.inf)
        collector_speed = 0.5 * (1 + cfg.intruder_step / cfg.collector_step)  # between the two
        for k in range(cfg.max_sensed):
            present = obs[:, lay.slot(k).present] > 0.5
            dx, dy, vx, vy = sensed_offset(cfg, lay, obs, k)  # metres, collector steps a slot
            collector = present & (np.hypot(vx, vy) > collector_speed)
            ahead = np.stack([dx + vx * cfg.collector_step, dy + vy * cfg.collector_step], -1)
            gap = np.linalg.norm(ahead[:, None] - self.moves[None], axis=-1)  # [n, headings]
            take = collector & (gap.min(1) < best)
            out[take], best[take] = gap.argmin(1)[take], gap.min(1)[take]
        return out


def make(cfg: WorldConfig) -> Interceptor:
    """The factory the import path names: ``examples.custom_intruder:make``."""
    return Interceptor(cfg)


def main(argv: list[str] | None = None) -> dict:
    """The study, an evaluation and a training run with this policy, at tiny sizes."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=None, help="output folder (default: a temp one)")
    args = p.parse_args(argv)
    from scenarios.cli import main as uavswarm

    root = Path(__file__).resolve().parent.parent
    out = args.out or Path(tempfile.mkdtemp(prefix="custom_intruder_"))
    spec = ["--intruder-policy", "examples.custom_intruder:make"]
    tiny = ["--preset", "quick", "--quiet", "--threads", "1"]
    sys.path.insert(0, str(root))  # the import path is looked up from the working folder too
    codes = {
        "study": uavswarm(["study", "pursuing_intruders", *tiny, *spec, "--out",
                           str(out / "study"), "--set", "study.tasks=2",
                           "--set", "study.episodes=2", "--set", "study.seeds=[0]"]),
        "evaluate": uavswarm(["evaluate", str(root / "docs/results/paper_adapt/fomaml/"
                                              "checkpoint.pt"),
                              "--scenario", "pursuing_intruders", *tiny[2:], *spec,
                              "--tasks", "2", "--updates", "1", "--episodes", "2",
                              "--eval-episodes", "2", "--out", str(out / "evaluate")]),
        "train": uavswarm(["train", "pursuing_intruders", "--algo", "joint", *tiny, *spec,
                           "--intruder-mix", "0.5", "--iterations", "2",
                           "--out", str(out / "train")])}
    print(f"exit codes {codes}; wrote {out}")
    return {"codes": codes, "out": out}


if __name__ == "__main__":
    sys.exit(max(main()["codes"].values()))

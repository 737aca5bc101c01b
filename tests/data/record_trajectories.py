"""Record the core's golden trajectories: ``tests/data/core_trajectories.npz``.

    python tests/data/record_trajectories.py            # record (overwrites the file)
    python tests/data/record_trajectories.py --check    # replay and compare, as the test does

Each world of :data:`WORLDS` is played through ``uavswarm.Core`` from fixed seeds: its tasks
from ``TaskSampler(cfg).sample(n, seed)``, its actions from ``default_rng(seed + 1)``; after
the reset and after every step the core's state (its ``[B, ...]`` properties) and the step's
results are taken.  The file keeps, per world, a 32-bit BLAKE2b digest of every such array at
every slot (all B rows: the whole trajectory, compared bit for bit) and the arrays themselves
for the first :data:`KEPT_ROWS` rows (to show what moved when a digest differs), plus the
worlds' definitions and the numpy/numba versions it was recorded with.
``tests/test_core_equivalence.py`` replays every world and compares with the recording.

The numbers depend on numpy's float32 ``cos``/``sin``/``power``/``log2`` (the core leaves the
transcendental functions to numpy), so a numpy whose SIMD loops round differently (another
release, another CPU's dispatch) can move them in the last bit; the test then names the
versions of the recording.  A change meant to move the core's numbers re-records the file and
says which and why in its commit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import sys
from pathlib import Path

import numpy as np

from uavswarm import Core, TaskSampler, WorldConfig

PATH = Path(__file__).resolve().parent / "core_trajectories.npz"
KEPT_ROWS = 2
"""Rows of each world whose arrays are stored whole (the digests cover every row)."""
STATE = ("pos", "heading", "vel", "present", "t", "ended", "success", "cause",
         "collided_with_collector", "data_collected", "episode_return", "connected",
         "gn_remaining")
RESULT = ("collector_obs", "intruder_obs", "collector_reward", "intruder_reward", "collected",
          "terminated", "active", "done")
FIELDS = RESULT + STATE

WORLDS: dict[str, dict] = {
    # the paper's world, 10,000 rows playing random episodes to their end and beyond (autoreset)
    "paper": {"world": {}, "batch": 10_000, "steps": 60, "seed": 0},
    "three_collectors": {"world": {"collectors": 3, "intruders": 2, "max_sensed": 4},
                         "batch": 500, "steps": 55, "seed": 3, "intruder_actions": True},
    "endpoint": {"world": {"collectors": 2, "intruders": 0, "collision_check": "endpoint"},
                 "batch": 500, "steps": 55, "seed": 3, "intruder_actions": True},
    "avoid_center": {"world": {"collectors": 1, "intruders": 5, "intruder_reward": "avoid",
                               "knows_center": True},
                     "batch": 500, "steps": 55, "seed": 3, "intruder_actions": True},
    "pursue_blind": {"world": {"collectors": 4, "intruders": 1, "max_sensed": 0,
                               "intruder_reward": "pursue"},
                     "batch": 500, "steps": 55, "seed": 3, "intruder_actions": True},
    # no autoreset: done rows stay frozen; the done rows are reset (rows=) every 20 slots
    "frozen_rows": {"world": {}, "batch": 300, "steps": 70, "seed": 5, "autoreset": False,
                    "reset_every": 20},
    "float64": {"world": {}, "batch": 50, "steps": 50, "seed": 1, "dtype": "float64"},
    "relative": {"world": {"collectors": 2, "intruders": 3, "sensed_frame": "relative",
                           "sensing_range": 30.0},
                 "batch": 300, "steps": 55, "seed": 7},
    "ego": {"world": {"collectors": 2, "intruders": 4, "sensed_frame": "ego",
                      "sensing_range": 30.0, "max_sensed": 3},
            "batch": 300, "steps": 55, "seed": 8, "intruder_actions": True},
    "ego_cpa": {"world": {"collectors": 2, "intruders": 3, "sensed_frame": "ego_cpa",
                          "sensing_range": 30.0, "intruder_reward": "pursue"},
                "batch": 300, "steps": 55, "seed": 9},
    # K = 20 tasks × 10 episodes each, the intruders on their task's paths
    "per_task": {"world": {"intruders": 4, "intruder_paths": "per_task"}, "batch": 200,
                 "tasks": 20, "steps": 110, "seed": 11},
    # channel constants drawn per task, up to 8 GNs, tight GN data (GNs emptied, shared)
    "channel": {"world": {"collectors": 2, "gn_min": 1, "gn_max": 8, "gn_data": 0.5,
                          "tx_power_range": (0.05, 0.2), "noise_power_range": (1e-7, 1e-5),
                          "path_loss_exponent_range": (3.0, 4.5),
                          "altitude_range": (5.0, 20.0)},
                "batch": 400, "steps": 55, "seed": 12},
    "proximity": {"world": {"collectors": 2, "intruders": 3, "proximity_penalty": 2.0,
                            "proximity_margin": 8.0},
                  "batch": 300, "steps": 55, "seed": 13},
    # every row's intruder start from its own seed (reset(seeds=...))
    "row_seeds": {"world": {}, "batch": 64, "steps": 55, "seed": 14, "row_seeds": True},
}


def config(spec: dict) -> WorldConfig:
    """The world of one :data:`WORLDS` entry."""
    return WorldConfig(**spec["world"])


def digest(a) -> int:
    """32-bit BLAKE2b of an array's dtype, shape and bytes (C order)."""
    a = np.ascontiguousarray(a)
    h = hashlib.blake2b(f"{a.dtype.str}{a.shape}".encode(), digest_size=4)
    h.update(a.tobytes())
    return int.from_bytes(h.digest(), "little")


def play(spec: dict):
    """Play one world: yields, after the reset and after every step, ``{field: array}`` of
    :data:`FIELDS` ([B, ...] each)."""
    cfg, B, seed = config(spec), spec["batch"], spec["seed"]
    k = spec.get("tasks")
    tasks = TaskSampler(cfg).sample(k or B, seed=seed)
    if k:  # K tasks, B / K episodes of each, in task-major order
        tasks = [t for t in tasks for _ in range(B // k)]
    core = Core(cfg, B, dtype=np.dtype(spec.get("dtype", "float32")).type)
    if spec.get("row_seeds"):
        res = core.reset(tasks, seeds=[1000 * seed + b for b in range(B)])
    else:
        res = core.reset(tasks, seed=seed)
    rng = np.random.default_rng(seed + 1)
    autoreset, every = spec.get("autoreset", True), spec.get("reset_every")
    for s in range(spec["steps"] + 1):
        yield {**{f: getattr(res, f) for f in RESULT}, **{f: getattr(core, f) for f in STATE}}
        if s == spec["steps"]:
            return
        if every and s and s % every == 0 and core.done.any():
            res = core.reset(rows=core.done)
            continue
        a = rng.integers(0, cfg.n_actions, (B, cfg.collectors))
        ia = rng.integers(0, cfg.intruder_headings, (B, cfg.intruders)) \
            if spec.get("intruder_actions") else None
        res = core.step(a, ia, autoreset=autoreset)


def record(spec: dict) -> dict[str, np.ndarray]:
    """One world's recording: ``{"digest": [S, F] uint32, field: [S, KEPT_ROWS, ...]}``."""
    digests, kept = [], {f: [] for f in FIELDS}
    for slot in play(spec):
        digests.append([digest(slot[f]) for f in FIELDS])
        for f in FIELDS:
            kept[f].append(slot[f][:KEPT_ROWS])
    return {"digest": np.array(digests, np.uint32), **{f: np.stack(v) for f, v in kept.items()}}


def meta() -> dict:
    """What a recording is made with (the test names it when a digest differs)."""
    import numba

    return {"numpy": np.__version__, "numba": numba.__version__,
            "python": platform.python_version(), "machine": platform.machine(),
            "fields": list(FIELDS), "kept_rows": KEPT_ROWS, "worlds": WORLDS}


def canonical(obj) -> str:
    """JSON text of the worlds as stored (tuples become lists)."""
    return json.dumps(obj, sort_keys=True)


def load(path: Path = PATH) -> tuple[dict, dict[str, dict[str, np.ndarray]]]:
    """``(meta, {world: recording})`` of a recorded file."""
    with np.load(path) as z:
        m = json.loads(str(z["meta"]))
        rec: dict[str, dict[str, np.ndarray]] = {}
        for key in z.files:
            if key != "meta":
                world, field = key.split(".", 1)
                rec.setdefault(world, {})[field] = z[key]
    return m, rec


def slot_difference(name: str, s: int, slot: dict, rec: dict[str, np.ndarray],
                    kept_rows: int) -> str | None:
    """Slot ``s`` of world ``name`` replayed (``slot``, from :func:`play`) against its
    recording ``rec``: ``None`` when every array is bit-identical, else a line naming the
    first field that differs (with the first kept row's values when the difference is there)."""
    digests = rec["digest"]
    if s >= len(digests):
        return f"{name}: more slots than the {len(digests)} recorded"
    for i, f in enumerate(FIELDS):
        if digest(slot[f]) == int(digests[s, i]):
            continue
        new, old = np.asarray(slot[f][:kept_rows]), rec[f][s]
        where = "outside the kept rows"
        if new.shape != old.shape or new.dtype != old.dtype:
            where = f"shape/dtype {new.shape} {new.dtype} != recorded {old.shape} {old.dtype}"
        elif not np.array_equal(new, old, equal_nan=True):
            r = int(np.argwhere(new != old)[0][0])
            where = f"row {r}: {new[r].tolist()} != recorded {old[r].tolist()}"
        return f"{name}: slot {s}, {f} differs ({where})"
    return None


def first_difference(name: str, rec: dict[str, np.ndarray], kept_rows: int) -> str | None:
    """Replay world ``name`` against its recording: ``None`` when every slot is
    bit-identical, else what :func:`slot_difference` says of the first slot that is not."""
    n = 0
    for s, slot in enumerate(play(WORLDS[name])):
        n += 1
        if (d := slot_difference(name, s, slot, rec, kept_rows)):
            return d
    return None if n == len(rec["digest"]) else f"{name}: {n} slots, {len(rec['digest'])} " \
        "recorded"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare instead of recording")
    args = ap.parse_args(argv)
    if args.check:
        m, rec = load()
        bad = [d for name in WORLDS if (d := first_difference(name, rec[name], m["kept_rows"]))]
        print("\n".join(bad) or f"{len(WORLDS)} worlds bit-identical to {PATH.name}")
        return 1 if bad else 0
    arrays = {"meta": np.array(canonical(meta()))}
    for name, spec in WORLDS.items():
        for field, a in record(spec).items():
            arrays[f"{name}.{field}"] = a
        print(f"{name}: {spec['steps'] + 1} slots of {spec['batch']} rows")
    np.savez_compressed(PATH, **arrays)
    print(f"wrote {PATH} ({PATH.stat().st_size / 1024:.0f} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

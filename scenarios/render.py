"""``uavswarm render``: one episode of a checkpoint on a task, drawn by ``uavswarm.render``.

Task I or Task II of the scenario (or one drawn from ``--task-seed``), optionally after
``--updates`` adaptation updates; greedy unless ``--sample``.  Written: ``render_<task>.png``
(the last frame: the whole trajectory) or an animated ``render_<task>.gif`` with ``--gif``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from PIL import Image

from agents.adapt import adapt, protocol_streams
from agents.rollout import Trajectories, rollout
from uavswarm.config import ConfigError
from uavswarm.core import CAUSES
from uavswarm.render import Renderer

from . import plots
from .checkpoints import checkpoint_scenario, choose_tasks, load_for
from .runfolder import check_outputs, hold, replacing
from .scenario import Scenario


def render_checkpoint(path: str | Path, scn: Scenario, out: Path, *, task_seed: int | None,
                      task: str, updates: int, lr: float | None, episodes: int | None,
                      seed: int | None, gif: bool, greedy: bool = True, log=print) -> Path:
    """One episode of a checkpoint on a task (after ``updates`` adaptation updates), as a PNG
    (the last frame, the whole trajectory) or an animated GIF (``uavswarm.render`` frames)."""
    check_outputs(out, ())
    ld = load_for(path, scn)
    ev = scn.eval
    seed = ev.seed if seed is None else seed
    if task_seed is not None:
        the_task = choose_tasks(scn, 1, task_seed, world=ld.cfg)[0]
        name = f"task-seed{task_seed}"
    else:
        figs = choose_tasks(scn, task_set="figure", world=ld.cfg)
        if task not in ("I", "II"):
            raise ConfigError(f"--task must be I or II, got {task!r}")
        the_task, name = figs[0 if task == "I" else 1], f"task{task}"
    phi = ld.play
    if updates:
        phi = adapt(ld.cfg, [the_task], phi, updates=updates,
                    episodes=ev.episodes if episodes is None else episodes,
                    lr=ev.lr if lr is None else lr, seed=seed, loss_cfg=scn.loss_config(),
                    final_rollout=False).params
    rec = Trajectories(snapshot_rows=[0])
    # after adaptation, the measurement's stream (as Figs. 3-4): not adaptation episode 0 again
    shown = protocol_streams(seed)[1] if updates else seed
    played = rollout(ld.cfg, [the_task], phi, 1, shown, greedy=greedy, recorder=rec)
    snaps = rec.snapshots[0]
    traj = rec.positions[0, 0, :, :ld.cfg.collectors]
    out.mkdir(parents=True, exist_ok=True)
    stem = f"render_{name}" + (f"_adapt{updates}" if updates else "")
    renderer = Renderer()
    try:
        if gif:
            frames = [renderer.draw(ld.cfg, the_task, s, traj[:i + 1])
                      for i, s in enumerate(snaps)]
            target = plots.save_gif(frames, out / f"{stem}.gif")
        else:
            frame = renderer.draw(ld.cfg, the_task, snaps[-1], traj[:len(snaps)])
            target = out / f"{stem}.png"
            with replacing(target) as tmp:
                Image.fromarray(frame).save(tmp, format="PNG")
    finally:
        renderer.close()
    cause = CAUSES[int(played.cause[0, 0])]
    log(f"{ld.label} on {name} ({the_task.n_gns} GNs)"
        + (f" after {updates} updates" if updates else "")
        + f": {cause}, data {played.data_collected[0, 0]:.2f}, reward "
        f"{played.episode_return[0, 0]:.1f}, {int(played.length[0, 0])} slots")
    log(f"wrote {target}")
    return target


def run(args: argparse.Namespace) -> int:
    """``uavswarm render CHECKPOINT ...`` (``scenarios.cli``): into ``--out``, by default
    ``render/`` beside the checkpoint."""
    scn = checkpoint_scenario(args.checkpoint, args.scenario, args.overrides, args.preset)
    with hold(args.out or args.checkpoint.parent / "render") as out:
        render_checkpoint(args.checkpoint, scn, out, task_seed=args.task_seed, task=args.task,
                          updates=scn.eval.updates if args.updates is None else args.updates,
                          lr=args.lr, episodes=args.episodes,
                          seed=args.seed, gif=args.gif, greedy=not args.sample)
    return 0

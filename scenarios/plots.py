"""The figures: Fig. 2 (validation), Figs. 3–4 (adaptation curves and trajectories), training
curves and the collision study; :func:`figure`, :func:`method_color` and :func:`save` for the
figures of other modules (``scenarios.sweep_results``).  matplotlib with the Agg canvas only (no
window, no pyplot state), imported on first use so the command line starts fast.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from PIL import Image

from uavswarm.config import WorldConfig
from uavswarm.render import GN_COLOR, draw_area
from uavswarm.tasks import Task

from .runfolder import replacing

COLORS = {"meta-DRL": "#1f77b4", "joint": "#ff7f0e", "joint-center": "#2ca02c",
          "vanilla": "#9467bd", "scratch": "#7f7f7f", "per-agent": "#1f77b4",
          "shared": "#2ca02c", "one collector": "#7f7f7f"}
"""Method colours, shared by every figure (keys are matched as prefixes of a label)."""
AGENT_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2")
"""Collector c's colour in a figure of several collectors (``collector_colors``)."""


def figure(w: float, h: float, rows: int = 1, cols: int = 1, **kw):
    """A ``w`` × ``h`` inch figure on the Agg canvas and its ``rows`` × ``cols`` axes (always a
    2-D array)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(w, h), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, **kw)
    return fig, axes


def method_color(label: str) -> str | None:
    """The colour of the method that ``label`` names (:data:`COLORS`, longest prefix first)."""
    for key in sorted(COLORS, key=len, reverse=True):
        if label.startswith(key):
            return COLORS[key]
    return None


def save(fig, path: str | Path) -> Path:
    """Write ``fig`` to ``path`` (its folder made if missing; its format from the suffix),
    atomically (``runfolder.replacing``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png")
    return path


def validation_figure(curves: Mapping[str, tuple[Sequence[float], Sequence[float]]],
                      path: str | Path, title: str = "", xlabel: str = "meta-iterations",
                      ylabel: str = "episode reward on validation tasks") -> Path:
    """Fig. 2: validation reward against (meta-)iterations, one line per label (any
    ``{label: (x, y)}`` line plot, with other axis labels).

    ``curves``: ``{label: (iterations, rewards)}``."""
    fig, ax = figure(6.4, 4.0)
    ax = ax[0, 0]
    for label, (x, y) in curves.items():
        ls = "--" if "no update" in label else "-"
        ax.plot(x, y, ls, marker="o", ms=3, label=label, color=method_color(label))
    ax.axhline(0, color="black", lw=0.5)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title or "Fig. 2: validation on unseen tasks during training", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path)


def training_figure(rows: Sequence[Mapping], path: str | Path, title: str = "") -> Path:
    """Training reward per iteration and the validation rewards of one run."""
    fig, ax = figure(6.4, 3.6)
    ax = ax[0, 0]
    it = [r["iteration"] for r in rows if "reward" in r]
    ax.plot(it, [r["reward"] for r in rows if "reward" in r], lw=0.8, alpha=0.7,
            label="training batch reward")
    val = [r for r in rows if "val_reward" in r]
    if val:
        ax.plot([r["iteration"] for r in val], [r["val_reward"] for r in val], "o-",
                label="validation, adapted")
        ax.plot([r["iteration"] for r in val], [r["val_reward_no_update"] for r in val], "s--",
                label="validation, no update")
    ax.set_xlabel("iteration")
    ax.set_ylabel("episode reward")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path)


def draw_task(ax, cfg: WorldConfig, task: Task) -> None:
    """The serving area, the final area, the GNs and their cluster centre."""
    draw_area(ax, cfg, pad=0.05)
    g = task.gn_positions
    ax.plot(g[:, 0], g[:, 1], "o", color=GN_COLOR, ms=6, label="GN")
    ax.plot(*task.cluster_center, "x", color="gray", ms=7)


def draw_episode(ax, positions: np.ndarray, present: np.ndarray, collectors: int,
                 color: str = "#1f77b4",  # uavswarm.render.COLLECTOR_COLOR
                 collector_colors: Sequence[str] | None = None) -> None:
    """One episode's paths: ``positions`` [T+1, U, 2], ``present`` [T+1, U] (collectors first);
    collectors in ``color`` or collector c in ``collector_colors[c]`` (cycled), intruders in
    red, faint; a collector never present (padding) is not drawn."""
    positions = np.asarray(positions)
    T1, U = positions.shape[:2]
    for u in range(U):
        live = np.flatnonzero(present[:, u])
        n = (live[-1] + 2) if len(live) else 1  # through the slot in which it ended
        p = positions[:min(n, T1), u]
        if u < collectors and len(live):
            cu = collector_colors[u % len(collector_colors)] if collector_colors else color
            ax.plot(p[:, 0], p[:, 1], "-o", color=cu, lw=1.5, ms=2.5, zorder=3)
            ax.plot(p[-1, 0], p[-1, 1], "*", color=cu, ms=9, zorder=4)
        elif u < collectors:
            continue
        else:
            ax.plot(p[:, 0], p[:, 1], "-", color="#d62728", lw=0.7, alpha=0.5)
            ax.plot(p[-1, 0], p[-1, 1], "^", color="#d62728", ms=4, alpha=0.7)


def adaptation_figure(cfg: WorldConfig, task: Task, curves: Mapping[str, Sequence[float]],
                      trajectories: Mapping[str, tuple], path: str | Path,
                      title: str = "", collector_colors: Sequence[str] | None = None) -> Path:
    """Figs. 3–4: (a) reward per episode batch during the adaptation updates, one line per
    method; (b…) each method's trajectory after adaptation.

    ``curves``: ``{label: [updates+1] rewards}``; ``trajectories``: ``{label: (positions
    [T+1, U, 2], present [T+1, U], caption)}``; ``collector_colors``: one colour per
    collector (several collectors) instead of the method's."""
    n = 1 + len(trajectories)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = figure(4.0 * cols, 3.8 * rows, rows, cols)
    flat = axes.ravel()
    ax = flat[0]
    for label, y in curves.items():
        ax.plot(np.arange(len(y)), y, marker="o", ms=3, label=label, color=method_color(label),
                ls="--" if label.endswith("lr 0)") else "-")
    ax.set_xlabel("adaptation update")
    ax.set_ylabel("mean episode reward")
    ax.set_title("(a) reward during adaptation", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    for i, (label, (pos, pres, caption)) in enumerate(trajectories.items(), start=1):
        ax = flat[i]
        draw_task(ax, cfg, task)
        draw_episode(ax, pos, pres, cfg.collectors, color=method_color(label) or "#1f77b4",
                     collector_colors=collector_colors)
        ax.set_title(f"({chr(ord('a') + i)}) {label}\n{caption}", fontsize=8)
    for ax in flat[n:]:
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=10)
    return save(fig, path)


STUDY_PANELS = (("collision_rate", "collision rate"),
                ("collisions_per_encounter", "collisions per encounter"))
"""The study figure's rows: the metric of ``study.csv`` and its axis label."""


def study_figure(rows: Sequence[Mapping], path: str | Path, title: str = "") -> Path:
    """The collision study: per swept factor (columns), the collision rate (top) and the
    collisions per encounter (bottom) of every collector (one colour each), mean ± 95 % CI."""
    factors = list(dict.fromkeys(r["factor"] for r in rows))
    names = list(dict.fromkeys(r.get("collector", "") for r in rows))
    cols = max(len(factors), 1)
    fig, axes = figure(3.2 * cols, 5.6, len(STUDY_PANELS), cols, sharey="row")
    colors = [f"C{i}" for i in range(len(names))]
    for j, factor in enumerate(factors):
        sub = [r for r in rows if r["factor"] == factor]
        labels = list(dict.fromkeys(str(r["value"]) for r in sub))
        for i, (name, color) in enumerate(zip(names, colors)):
            mine = [r for r in sub if r.get("collector", "") == name]
            x = np.array([labels.index(str(r["value"])) for r in mine], float)
            x += 0.15 * (i - (len(names) - 1) / 2)
            for ax, (key, _) in zip(axes[:, j], STUDY_PANELS):
                y = np.array([r[key] for r in mine], float)
                e = np.nan_to_num(np.array([r[key + "_ci"] for r in mine], float))
                ax.errorbar(x, y, yerr=e, fmt="o", color=color, capsize=3, label=name)
        for ax in axes[:, j]:
            ax.set_xticks(np.arange(len(labels)), labels, fontsize=8)
            ax.set_xlim(-0.5, len(labels) - 0.5)
            ax.grid(alpha=0.3)
        axes[-1, j].set_xlabel(factor)
    for ax, (_, label) in zip(axes[:, 0], STUDY_PANELS):
        ax.set_ylabel(label)
        ax.set_ylim(bottom=0)
    axes[0][0].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    return save(fig, path)


def save_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float = 4) -> Path:
    """Frames ([H, W, 3] uint8) as an animated GIF (pillow), looping, the last frame held."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    durations = [int(1000 / fps)] * len(images)
    durations[-1] = 1500
    with replacing(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=durations, loop=0)
    return path

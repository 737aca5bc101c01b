"""Drawing one slot of one episode with matplotlib (Agg), for the env's ``render`` and for CLIs.

A frame is a pure function of ``(cfg, task, snapshot, trajectory)``: :class:`Snapshot` is a
plain copy of one core row (take it with ``Snapshot.from_core(core, b)``, keep a list of them
to make a GIF later), ``trajectory`` the collectors' positions so far, [T+1, C, 2] metres.
:class:`Renderer` keeps one figure and blits the moving artists onto a cached background, so
a frame costs a few ms; :func:`render_frame` is the one-call form.  matplotlib is imported
here only, on first use.

What is drawn: the serving area, the final area (green), each GN as a disc whose area is
proportional to its remaining data inside a dashed circle of its initial data (the connected
GN outlined in orange), the cluster centre (×), each collector's trajectory, heading and
sensing circle, the intruders (red) with their headings; the title gives t, the data collected
and, once ended, each collector's cause.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .config import WorldConfig
from .tasks import Task

COLLECTOR_COLOR, INTRUDER_COLOR, GN_COLOR, FINAL_AREA_COLOR = (
    "#1f77b4", "#d62728", "#2ca02c", "#2ca02c")
_COLLECTOR, _INTRUDER, _GN, _FA = COLLECTOR_COLOR, INTRUDER_COLOR, GN_COLOR, FINAL_AREA_COLOR


def draw_area(ax, cfg: WorldConfig, pad: float = 0.06) -> tuple:
    """The serving area and the final area on a matplotlib ``ax``: equal axes, a margin of
    ``pad``·L (shared by the env's frames and the CLI's figures); returns the two patches."""
    from matplotlib.patches import Rectangle

    L, f = cfg.area_size, cfg.final_area_size
    ax.set_xlim(-pad * L, L + pad * L)
    ax.set_ylim(-pad * L, L + pad * L)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    area = ax.add_patch(Rectangle((0, 0), L, L, facecolor="#f7f7f7", edgecolor="black", lw=1))
    final = ax.add_patch(Rectangle((L - f, L - f), f, f, facecolor=_FA, alpha=0.25,
                                   edgecolor=_FA))
    return area, final


@dataclass(frozen=True)
class Snapshot:
    """One row of the core at one instant (metres, radians).

    Attributes:
        t: slots used.
        positions: [U, 2] UAV positions, collectors first.
        headings: [U] radians.
        present: [U] UAVs still flying (ended collectors, and every UAV once the row is done,
            are not).
        connected: [C] connected GN index (−1: none).
        gn_remaining: [G] data left at each GN.
        data_collected: [C] data collected this episode.
        cause: [C] ``"none"`` while flying, else goal / collision / lost / deadline.
    """

    t: int
    positions: np.ndarray
    headings: np.ndarray
    present: np.ndarray
    connected: np.ndarray
    gn_remaining: np.ndarray
    data_collected: np.ndarray
    cause: tuple[str, ...]

    @classmethod
    def from_row_info(cls, info: dict) -> Snapshot:
        """From ``Core.row_info(b)``."""
        ended = np.asarray(info["ended"], bool)
        n_int = len(info["positions"]) - len(ended)
        present = np.concatenate([~ended, np.full(n_int, not ended.all())])
        return cls(t=int(info["t"]), positions=np.asarray(info["positions"], float),
                   headings=np.asarray(info["headings"], float), present=present,
                   connected=np.asarray(info["connected"], int),
                   gn_remaining=np.asarray(info["gn_remaining"], float),
                   data_collected=np.asarray(info["data_collected"], float),
                   cause=tuple(info["cause"]))

    @classmethod
    def from_core(cls, core, b: int = 0) -> Snapshot:
        return cls.from_row_info(core.row_info(b))


class Renderer:
    """Owns one figure and draws frames into it.

    Args:
        size: (width, height) of a frame in pixels.
        human: draw into a pyplot window (shown where the backend can show one; on a headless
            backend, e.g. Agg, nothing is shown and a warning says so once).
        fps: frames per second of the human window.
    """

    def __init__(self, size: tuple[int, int] = (480, 480), human: bool = False,
                 fps: float = 5) -> None:
        self.size, self.human, self.fps = size, human, fps
        self._fig = self._ax = None
        self._can_show = False
        self._key = self._task = None  # the cfg and task the cached background shows

    def _figure(self):
        if self._fig is not None:
            return self._fig, self._ax
        dpi = 80
        figsize = (self.size[0] / dpi, self.size[1] / dpi)
        if self.human:
            import matplotlib.pyplot as plt
            from matplotlib.backends import BackendFilter, backend_registry

            interactive = backend_registry.list_builtin(BackendFilter.INTERACTIVE)
            self._can_show = plt.get_backend().lower() in {b.lower() for b in interactive}
            if not self._can_show:
                warnings.warn(f"render_mode='human': matplotlib backend {plt.get_backend()!r} "
                              "cannot open a window; frames are drawn but not shown",
                              stacklevel=3)
            else:
                plt.ion()
            fig = plt.figure(figsize=figsize, dpi=dpi)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            fig = Figure(figsize=figsize, dpi=dpi)
            FigureCanvasAgg(fig)
        self._fig, self._ax = fig, fig.add_axes((0.1, 0.08, 0.86, 0.84))
        return self._fig, self._ax

    def _setup(self, cfg: WorldConfig, task: Task) -> None:
        """Draw what stays fixed during an episode and create the artists a frame updates."""
        from matplotlib.collections import LineCollection
        from matplotlib.patches import Circle

        fig, ax = self._figure()
        ax.cla()
        L, C = cfg.area_size, cfg.collectors
        draw_area(ax, cfg)
        r = self._r_gn = 0.025 * L
        self._gn_fill, self._gn_ring = [], []
        for gx, gy in task.gn_positions:
            ax.add_patch(Circle((gx, gy), r, fill=False, ls="--", lw=0.6, color=_GN))
            self._gn_fill.append(ax.add_patch(Circle((gx, gy), r, color=_GN, alpha=0.8)))
            self._gn_ring.append(ax.add_patch(Circle((gx, gy), 1.25 * r, fill=False, lw=1.5,
                                                     color="orange", visible=False)))
        ax.plot([task.cluster_center[0]], [task.cluster_center[1]], "x", color="gray", ms=6)
        self._traj = [ax.plot([], [], "-o", color=_COLLECTOR, lw=1, ms=2)[0] for _ in range(C)]
        self._sense = [ax.add_patch(Circle((0, 0), cfg.sensing_range, fill=False, ls=":",
                                           lw=0.8, color=_COLLECTOR)) for _ in range(C)]
        self._live = ax.plot([], [], "o", color=_COLLECTOR, ms=6)[0]
        self._dead = ax.plot([], [], "X", color=_COLLECTOR, ms=6)[0]
        self._heads = ax.add_collection(LineCollection([], colors=_COLLECTOR, linewidths=1.5))
        self._intr = ax.plot([], [], "^", color=_INTRUDER, ms=5)[0]
        self._intr_heads = ax.add_collection(LineCollection([], colors=_INTRUDER, linewidths=1))
        self._title = ax.set_title("", fontsize=9)
        # the task itself, not id(task): a freed task's id may be reused by a new one
        self._key, self._task = cfg, task
        # blitting: the axes, ticks and fixed patches are drawn once per episode into a
        # background; a frame restores it and draws only the artists that move (measured
        # ~35 ms -> a few ms per frame, the tick labels being the costly part)
        self._dynamic = [*self._gn_fill, *self._gn_ring, *self._traj, *self._sense, self._live,
                         self._dead, self._heads, self._intr, self._intr_heads, self._title]
        for a in self._dynamic:
            a.set_animated(True)
        fig.canvas.draw()
        self._background = fig.canvas.copy_from_bbox(fig.bbox)

    def draw(self, cfg: WorldConfig, task: Task, snap: Snapshot,
             trajectory: np.ndarray | Sequence | None = None) -> np.ndarray:
        """Draw a frame; returns it as an [H, W, 3] uint8 array."""
        if self._fig is None or task is not self._task or self._key != cfg:
            self._setup(cfg, task)
        C = cfg.collectors
        init = np.asarray(task.gn_data, float)
        rem = np.asarray(snap.gn_remaining, float)[: len(init)]
        present = np.asarray(snap.present, bool)
        served = {int(g) for g, p in zip(snap.connected, present[:C]) if g >= 0 and p}
        for g, (fill, ring) in enumerate(zip(self._gn_fill, self._gn_ring)):
            frac = rem[g] / init[g] if init[g] > 0 else 0.0
            fill.set_radius(self._r_gn * math.sqrt(max(frac, 0.0)))
            fill.set_visible(frac > 0)
            ring.set_visible(g in served)
        if trajectory is not None and len(trajectory):
            tr = np.asarray(trajectory, float).reshape(len(trajectory), C, 2)
            for c, line in enumerate(self._traj):
                line.set_data(tr[:, c, 0], tr[:, c, 1])
        else:
            for line in self._traj:
                line.set_data([], [])
        pos, hd = np.asarray(snap.positions, float), np.asarray(snap.headings, float)
        arrow = 0.05 * cfg.area_size
        tips = pos + arrow * np.stack([np.cos(hd), np.sin(hd)], -1) * np.where(
            np.arange(len(pos)) < C, 1.0, 0.6)[:, None]
        for c, circle in enumerate(self._sense):
            circle.set_center(pos[c])
            circle.set_visible(bool(present[c]))
        live, pc = present[:C], pos[:C]
        self._live.set_data(pc[live, 0], pc[live, 1])
        self._dead.set_data(pc[~live, 0], pc[~live, 1])
        self._heads.set_segments(np.stack([pc, tips[:C]], 1))
        pi = pos[C:]
        self._intr.set_data(pi[:, 0], pi[:, 1])
        self._intr.set_alpha(1.0 if present[C:].all() else 0.4)
        self._intr_heads.set_segments(np.stack([pi, tips[C:]], 1))
        title = f"t = {snap.t}/{cfg.horizon}   data = {float(np.sum(snap.data_collected)):.2f}"
        ended = [cause for cause in snap.cause if cause != "none"]
        if ended:
            title += "   " + ", ".join(ended)
        self._title.set_text(title)

        fig, canvas = self._fig, self._fig.canvas
        canvas.restore_region(self._background)
        for a in self._dynamic:
            self._ax.draw_artist(a)
        frame = np.asarray(canvas.buffer_rgba())[..., :3].copy()
        if self.human and self._can_show:
            import matplotlib.pyplot as plt

            canvas.blit(fig.bbox)
            plt.pause(1.0 / self.fps)
        return frame

    def close(self) -> None:
        if self._fig is not None and self.human:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
        self._fig = self._ax = self._key = self._task = None


def render_frame(cfg: WorldConfig, task: Task, snap: Snapshot,
                 trajectory: np.ndarray | Sequence | None = None,
                 renderer: Renderer | None = None) -> np.ndarray:
    """One frame as an [H, W, 3] uint8 array (a fresh :class:`Renderer` unless one is given)."""
    r = renderer or Renderer()
    try:
        return r.draw(cfg, task, snap, trajectory)
    finally:
        if renderer is None:
            r.close()

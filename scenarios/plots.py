"""The figures: Fig. 2 (validation), Figs. 3–4 (adaptation curves and trajectories), training
curves, the collision study and the collision head's reliability diagram, and what the figures
of other modules share (``scenarios.matrix``, ``scenarios.reproduce_adversary``,
``scenarios.sweep_results``).

Every figure is meant to be read alone: both axes labelled, with their unit (``x [m]``, ``%``:
rates are drawn in %, as the tables write them); every line, marker and patch named in a legend
(:func:`legend` for one axes, :func:`shared_legend` below the panels of a figure); each method
its own colour, line style and marker, the same in every figure (:func:`styles`,
:data:`METHOD_STYLES`), red kept for the intruders; lines that coincide (every method flying
one policy) still visible, each later one drawn narrower on top of the earlier ones with
hollow markers of other shapes (:func:`layered`).

matplotlib with the Agg canvas only (no window, no pyplot state), imported on first use so the
command line starts fast; :func:`figure` and :func:`save` for every figure.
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

PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
           "#bcbd22", "#17becf", "#000000")
"""The figures' colours: matplotlib's ``tab10`` without its red, which marks the intruders
(``uavswarm.render.INTRUDER_COLOR``), and with black."""
LINESTYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 1)), (0, (8, 2)),
              (0, (3, 1, 3, 3)), (0, (5, 2, 1, 2, 1, 2)), (0, (2, 3)))
"""One line style per colour of :data:`PALETTE` (the fallback styles pair them in order)."""
MARKERS = ("o", "s", "v", "^", "D", "x", "P", "<", ">", "h")
"""One marker per colour of :data:`PALETTE`."""
METHOD_STYLES = (  # (label prefix, whether it is the no-update mode or None for both, style)
    ("meta-DRL", None, 0), ("joint-center", None, 2), ("joint knows", None, 2),
    ("joint learning knows", None, 2), ("joint", True, 1), ("joint", False, 4),
    ("vanilla", None, 3), ("scratch", None, 6), ("from scratch", None, 6),
    ("per-agent", None, 8), ("shared", None, 0), ("one collector", None, 6),
    ("MAPPO", None, 5), ("IPPO", None, 7))
"""The methods' styles, the same in every figure: a label's style is the first entry whose
prefix it starts with (and whose mode it has: "no update" or "lr 0)" in the label), an index
into :data:`PALETTE`, :data:`LINESTYLES` and :data:`MARKERS`."""
AGENT_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2")
"""Collector c's colour in a figure of several collectors (``collector_colors``)."""
END_MARKERS = {"goal": "*", "collision": "X", "lost": "v", "deadline": "s", "none": "o"}
"""A collector's last position in a trajectory panel, by the cause of its ending
(``uavswarm.core.CAUSES``); ``*`` when the cause is not given."""
INTRUDER_COLOR = "#d62728"  # uavswarm.render.INTRUDER_COLOR
COLLECTOR_PATH = "collector path (panel's colour)"
"""The legend entry of a collector drawn in its method's colour (a black entry)."""


def figure(w: float, h: float, rows: int = 1, cols: int = 1, **kw):
    """A ``w`` × ``h`` inch figure on the Agg canvas and its ``rows`` × ``cols`` axes (always a
    2-D array)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(w, h), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, **kw)
    return fig, axes


def _no_update(label: str) -> bool:
    return "no update" in label or label.endswith("lr 0)")


def method_style(label: str) -> int | None:
    """The index of the method that ``label`` names in :data:`PALETTE`, :data:`LINESTYLES`
    and :data:`MARKERS` (:data:`METHOD_STYLES`), None for a label of no known method."""
    for prefix, mode, i in METHOD_STYLES:
        if label.startswith(prefix) and mode in (None, _no_update(label)):
            return i
    return None


def styles(labels: Sequence[str]) -> dict[str, dict]:
    """Each of ``labels`` (one figure's lines) its ``color``, ``ls`` and ``marker``, distinct
    within the figure: a known method's own (:func:`method_style`), else, or when an earlier
    label has it, the first style no earlier label has (cycled after ten)."""
    used, out = set(), {}
    for label in labels:
        i = method_style(label)
        if i is None or i in used:
            i = next((j for j in range(len(PALETTE)) if j not in used), len(out))
        used.add(i)
        i %= len(PALETTE)
        out[label] = {"color": PALETTE[i], "ls": LINESTYLES[i], "marker": MARKERS[i]}
    return out


def method_color(label: str) -> str | None:
    """The colour of the method that ``label`` names (:func:`method_style`)."""
    i = method_style(label)
    return None if i is None else PALETTE[i]


def layered(i: int, n: int) -> dict:
    """Line width, hollow marker size and z-order of the ``i``-th of ``n`` lines drawn on one
    axes, so that lines that coincide stay visible: the first drawn is the widest, at the
    bottom, each later one narrower on top of it, and different marker shapes overlap without
    hiding each other."""
    k = n - 1 - i
    return {"lw": 1.0 + 0.8 * k, "ms": 3.5 + 2.0 * k, "mfc": "none", "mew": 1.0,
            "zorder": 2 + i}


def plot_lines(ax, curves: Mapping[str, tuple[Sequence[float], Sequence[float]]]) -> None:
    """``{label: (x, y)}`` as lines in their :func:`styles`, layered (:func:`layered`)."""
    st = styles(list(curves))
    for i, (label, (x, y)) in enumerate(curves.items()):
        ax.plot(x, y, label=label, **st[label], **layered(i, len(curves)))


def _neutral(h):
    """A black legend handle with the marker and line style of ``h`` (a line, an error bar's
    data line, a scatter's marker) or, for any other artist, an outlined black patch."""
    from matplotlib.collections import PathCollection
    from matplotlib.container import ErrorbarContainer
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    if isinstance(h, ErrorbarContainer) and h.lines[0] is not None:
        h = h.lines[0]
    if isinstance(h, Line2D):
        return Line2D([], [], color="black", ls=h.get_linestyle(), marker=h.get_marker(),
                      ms=h.get_markersize(), lw=min(h.get_linewidth(), 1.5),
                      mfc="none" if h.get_markerfacecolor() == "none" else "black")
    if isinstance(h, PathCollection):
        return Line2D([], [], color="black", ls="none", marker="o", alpha=h.get_alpha())
    return Patch(facecolor="none", edgecolor="black")


def legend(ax, **kw):
    """``ax``'s legend, one entry per label (repeated labels once)."""
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    return ax.legend(list(unique.values()), list(unique), **{"fontsize": 7, **kw})


def shared_legend(fig, axes, neutral=(), **kw):
    """One legend for ``axes``, below them: an entry per label, its handle the first artist of
    that label, or a black copy of it (same marker and line style) when the label's artists
    differ in colour from one axes to another or the label starts with one of ``neutral``
    (a collector drawn in its panel's method colour)."""
    from matplotlib.colors import to_rgba_array

    groups: dict[str, list] = {}
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels()):
            groups.setdefault(label, []).append(h)

    def colour(h):
        for name in ("get_color", "get_facecolor"):
            if hasattr(h, name):
                return tuple(np.round(to_rgba_array(getattr(h, name)())[0], 3))
        return None

    handles = [_neutral(hs[0]) if label.startswith(tuple(neutral))
               or len({colour(x) for x in hs}) > 1 else hs[0] for label, hs in groups.items()]
    return fig.legend(handles, list(groups), **{"loc": "outside lower center", "fontsize": 7,
                                                "ncols": min(len(handles), 5), **kw})


def save(fig, path: str | Path) -> Path:
    """Write ``fig`` to ``path`` (its folder made if missing; its format from the suffix),
    atomically (``runfolder.replacing``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png")
    return path


def validation_figure(curves: Mapping[str, tuple[Sequence[float], Sequence[float]]],
                      path: str | Path, title: str = "", xlabel: str = "meta-iteration",
                      ylabel: str = "mean episode reward on validation tasks") -> Path:
    """Fig. 2: validation reward against (meta-)iterations, one line per label (any
    ``{label: (x, y)}`` line plot, with other axis labels), each in its style
    (:func:`styles`), layered so that coinciding lines stay visible (:func:`layered`).

    ``curves``: ``{label: (iterations, rewards)}``."""
    fig, ax = figure(6.4, 4.0)
    ax = ax[0, 0]
    plot_lines(ax, curves)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title or "Fig. 2: validation on unseen tasks during training", fontsize=10)
    ax.grid(alpha=0.3)
    legend(ax, fontsize=8)
    return save(fig, path)


def training_figure(rows: Sequence[Mapping], path: str | Path, title: str = "",
                    xlabel: str = "iteration") -> Path:
    """Training reward per iteration (``xlabel``: "meta-iteration" for a meta-learner) and
    the validation rewards of one run (after the validation's updates and without)."""
    fig, ax = figure(6.4, 3.6)
    ax = ax[0, 0]
    it = [r["iteration"] for r in rows if "reward" in r]
    st = styles(["training", "validation, adapted", "validation, no update"])
    ax.plot(it, [r["reward"] for r in rows if "reward" in r], color=st["training"]["color"],
            ls="-", lw=0.8, alpha=0.7, label="training batch (mean episode reward)")
    val = [r for r in rows if "val_reward" in r]
    if val:
        x = [r["iteration"] for r in val]
        for i, (label, key) in enumerate((("validation, adapted", "val_reward"),
                                          ("validation, no update", "val_reward_no_update"))):
            ax.plot(x, [r[key] for r in val], label=f"{label} (validation tasks)",
                    **st[label], **layered(i, 2))
    ax.set_xlabel(xlabel)
    ax.set_ylabel("mean episode reward")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    legend(ax, fontsize=8)
    return save(fig, path)


def draw_task(ax, cfg: WorldConfig, task: Task) -> None:
    """The serving area, the final area, the GNs and their cluster centre, each labelled for a
    legend; axes in metres."""
    area, final = draw_area(ax, cfg, pad=0.05)
    area.set_label(f"serving area ({cfg.area_size:g} m)")
    final.set_label("final area")
    g = task.gn_positions
    ax.plot(g[:, 0], g[:, 1], "o", color=GN_COLOR, ms=6, ls="none", label="GN")
    ax.plot(*task.cluster_center, "x", color="gray", ms=7, ls="none", label="cluster centre")
    ax.set_xlabel("x [m]", fontsize=8)
    ax.set_ylabel("y [m]", fontsize=8)


def draw_episode(ax, positions: np.ndarray, present: np.ndarray, collectors: int,
                 color: str = "#1f77b4",  # uavswarm.render.COLLECTOR_COLOR
                 collector_colors: Sequence[str] | None = None,
                 causes: Sequence[str] | None = None) -> None:
    """One episode's paths: ``positions`` [T+1, U, 2], ``present`` [T+1, U] (collectors first);
    collectors in ``color`` or collector c in ``collector_colors[c]`` (cycled, each labelled
    "collector c"), from a start square to an end marker that says how it ended
    (:data:`END_MARKERS` by ``causes[c]``, a star without), intruders' walks in red, faint, to
    a triangle at their last position; a collector never present (padding) is not drawn.
    Every artist is labelled for a legend."""
    positions = np.asarray(positions)
    T1, U = positions.shape[:2]
    for u in range(U):
        live = np.flatnonzero(present[:, u])
        n = (live[-1] + 2) if len(live) else 1  # through the slot in which it ended
        p = positions[:min(n, T1), u]
        if u < collectors and len(live):
            cu = collector_colors[u % len(collector_colors)] if collector_colors else color
            name = f"collector {u}" if collector_colors else COLLECTOR_PATH
            ax.plot(p[:, 0], p[:, 1], "-o", color=cu, lw=1.5, ms=2.5, zorder=3, label=name)
            ax.plot(p[0, 0], p[0, 1], "s", color=cu, mfc="none", ms=7, ls="none", zorder=4,
                    label="start")
            cause = causes[u] if causes is not None and u < len(causes) else None
            ax.plot(p[-1, 0], p[-1, 1], END_MARKERS.get(cause, "*"), color=cu, ms=9, ls="none",
                    zorder=4, label=f"end: {cause}" if cause else "end")
        elif u < collectors:
            continue
        else:
            ax.plot(p[:, 0], p[:, 1], "-", color=INTRUDER_COLOR, lw=0.7, alpha=0.5,
                    label="intruder walk")
            ax.plot(p[-1, 0], p[-1, 1], "^", color=INTRUDER_COLOR, ms=4, alpha=0.7, ls="none",
                    label="intruder's last position")


def adaptation_figure(cfg: WorldConfig, task: Task, curves: Mapping[str, Sequence[float]],
                      trajectories: Mapping[str, tuple], path: str | Path,
                      title: str = "", collector_colors: Sequence[str] | None = None) -> Path:
    """Figs. 3–4: (a) reward per episode batch during the adaptation updates, one line per
    method (:func:`styles`, layered: :func:`layered`); (b…) each method's trajectory after
    adaptation, in metres, with one legend below the panels for what they draw (a collector
    drawn in its panel's method colour, its start and its end are black entries there).

    ``curves``: ``{label: [updates+1] rewards}``; ``trajectories``: ``{label: (positions
    [T+1, U, 2], present [T+1, U], caption[, causes])}``, ``causes`` each collector's ending
    (``uavswarm.core.CAUSES``); ``collector_colors``: one colour per collector (several
    collectors) instead of the method's."""
    n = 1 + len(trajectories)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = figure(4.0 * cols, 3.8 * rows + 0.6, rows, cols)
    flat = axes.ravel()
    ax = flat[0]
    plot_lines(ax, {label: (np.arange(len(y)), y) for label, y in curves.items()})
    ax.set_xlabel("adaptation update")
    ax.set_ylabel("mean episode reward")
    ax.set_title("(a) reward during adaptation", fontsize=9)
    ax.grid(alpha=0.3)
    legend(ax)
    st = styles(list(trajectories))
    for i, (label, (pos, pres, caption, *causes)) in enumerate(trajectories.items(), start=1):
        ax = flat[i]
        draw_task(ax, cfg, task)
        draw_episode(ax, pos, pres, cfg.collectors, color=st[label]["color"],
                     collector_colors=collector_colors, causes=causes[0] if causes else None)
        ax.set_title(f"({chr(ord('a') + i)}) {label}\n{caption}", fontsize=8)
    shared_legend(fig, flat[1:n], neutral=(COLLECTOR_PATH, "start", "end"))
    for ax in flat[n:]:
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=10)
    return save(fig, path)


STUDY_PANELS = (("collision_rate", "collision rate (%)"),
                ("collisions_per_encounter", "collisions per encounter (%)"),
                ("sensed_collisions_per_encounter", "sensed collisions\nper encounter (%)"))
"""The study figure's rows: the metric of ``study.csv`` (a fraction, drawn in % as
``study.md`` writes it) and its axis label."""


def study_figure(rows: Sequence[Mapping], path: str | Path, title: str = "") -> Path:
    """The collision study: per swept factor (columns), the collision rate (top), the
    collisions per encounter and the sensed collisions per encounter (bottom) of every
    collector (one colour, line style and marker each: :func:`styles`), mean ± 95 % CI, in %,
    one legend below the panels."""
    factors = list(dict.fromkeys(r["factor"] for r in rows))
    names = list(dict.fromkeys(r.get("collector", "") for r in rows))
    cols = max(len(factors), 1)
    fig, axes = figure(3.2 * cols, 2.8 * len(STUDY_PANELS) + 0.5, len(STUDY_PANELS), cols,
                       sharey="row")
    st = styles([str(n) for n in names])
    for j, factor in enumerate(factors):
        sub = [r for r in rows if r["factor"] == factor]
        labels = list(dict.fromkeys(str(r["value"]) for r in sub))
        for i, name in enumerate(names):
            mine = [r for r in sub if r.get("collector", "") == name]
            x = np.array([labels.index(str(r["value"])) for r in mine], float)
            x += 0.15 * (i - (len(names) - 1) / 2)
            s = st[str(name)]
            for ax, (key, _) in zip(axes[:, j], STUDY_PANELS):
                y = 100 * np.array([r[key] for r in mine], float)
                e = 100 * np.nan_to_num(np.array([r[key + "_ci"] for r in mine], float))
                ax.errorbar(x, y, yerr=e, color=s["color"], ls=s["ls"], marker=s["marker"],
                            ms=5, mfc="none", capsize=3, label=str(name) or "collector")
        for ax, (_, label) in zip(axes[:, j], STUDY_PANELS):
            ax.set_xticks(np.arange(len(labels)), labels, fontsize=8)
            ax.set_xlim(-0.5, len(labels) - 0.5)
            ax.grid(alpha=0.3)
            ax.set_xlabel(factor, fontsize=8)
            ax.set_ylabel(label, fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylim(bottom=0)
    shared_legend(fig, axes.ravel())
    if title:
        fig.suptitle(title, fontsize=10)
    return save(fig, path)


def reliability_figure(cal, path: str | Path, title: str = "") -> Path:
    """The collision head's reliability diagram (``agents.calibration.Calibration``): each
    bin's mean predicted risk (that the slot ends the episode) against the observed rate, in %
    (log axes: nearly every slot predicts below 1 %), marker area by the bin's slots, the
    diagonal for perfect calibration; and per action the predicted against the observed
    rate, in %."""
    fig, axes = figure(9.0, 4.0, 1, 2)
    ax, bx = axes[0]
    full = cal.count > 0
    lo = 1e-4
    ax.plot([100 * lo, 100], [100 * lo, 100], color="black", lw=0.7, ls="--",
            label="perfectly calibrated")
    obs = np.where(cal.observed > 0, cal.observed, lo)
    ax.scatter(100 * cal.predicted[full], 100 * obs[full],
               s=20 + 200 * cal.count[full] / cal.count.max(), color=PALETTE[0],
               label="bin (marker area: its slots)", zorder=3)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(100 * lo, 100)
    ax.set_ylim(100 * lo, 100)
    ax.set_xlabel("predicted risk of the taken action (%)")
    ax.set_ylabel(f"observed rate of endings (%; 0 drawn at {100 * lo:g})")
    ax.set_title(f"bins: ECE {cal.ece:.4f}, Brier {cal.brier:.4f}, {cal.n} slots", fontsize=9)
    legend(ax, fontsize=8, loc="upper left")
    a = np.arange(len(cal.action_count))
    bx.bar(a - 0.2, 100 * np.asarray(cal.action_predicted), 0.4, label="predicted",
           color=PALETTE[0])
    bx.bar(a + 0.2, 100 * np.asarray(cal.action_observed), 0.4, label="observed",
           color=PALETTE[1], hatch="//")
    bx.set_xticks(a)
    bx.set_xlabel("action (turn index)")
    bx.set_ylabel("risk over the slots it was taken (%)")
    bx.set_title("per action", fontsize=9)
    legend(bx, fontsize=8)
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

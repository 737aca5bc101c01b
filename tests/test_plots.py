"""Every kind of figure, drawn from tiny inputs on the Agg canvas and read back as matplotlib
objects (not pixels): each axes has both axis labels, every line, marker, patch and error bar
drawn is named in a legend (its axes' or the figure's) by an entry of the same marker and line
style, each method has its own colour and line style, coinciding lines stay visible, and rates
are drawn in %."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from agents.calibration import Calibration
from scenarios import plots
from scenarios.matrix import matrix_figure
from scenarios.reproduce_adversary import seeds_figure
from scenarios.reproduce_adversary import training_figure as adversary_training_figure
from scenarios.reproduce_intruder_meta import KINDS
from scenarios.scenario import load_scenario
from scenarios.sections import Matrix
from scenarios.sweep_results import CellResult, table2_figure

FIG2 = ("meta-DRL (adapted, 5 updates)", "joint (no update)", "joint-center (no update)",
        "joint (adapted, 5 updates)")
FIG3 = ("meta-DRL (lr 0.005)", "joint (lr 0)", "joint (lr 0.005)", "vanilla (lr 0.005)")


@pytest.fixture
def drawn(monkeypatch, tmp_path):
    """The figures the next calls save, in order (each still written under ``tmp_path``)."""
    figures = []
    save = plots.save

    def keep(fig, path):
        figures.append(fig)
        return save(fig, Path(tmp_path) / Path(path).name)

    monkeypatch.setattr(plots, "save", keep)
    return figures


def _label_of(artist, containers) -> str:
    return containers.get(id(artist), artist.get_label())


def _entries(fig, ax) -> dict:
    """``{label: handle}`` of the legends that may name ``ax``'s artists."""
    out = {}
    for lg in [ax.get_legend(), *fig.legends]:
        if lg is not None:
            out.update({t.get_text(): h for t, h in zip(lg.get_texts(), lg.legend_handles)})
    return out


def check_readable(fig) -> None:
    """The checks of the module docstring on one figure (labels and legends)."""
    from matplotlib.container import ErrorbarContainer
    from matplotlib.lines import Line2D

    shown = [ax for ax in fig.axes if ax.axison]
    assert shown
    for ax in shown:
        where = f"axes {ax.get_title()!r}"
        assert ax.get_xlabel().strip() and ax.get_ylabel().strip(), where
        containers = {}
        for c in ax.containers:
            for child in c.get_children():
                containers[id(child)] = c.get_label()
        entries = _entries(fig, ax)
        artists = [*ax.lines, *ax.collections, *ax.patches]
        assert artists, where
        for a in artists:
            label = _label_of(a, containers)
            assert not label.startswith("_") and label in entries, (where, label, a)
            handle = entries[label]
            if isinstance(handle, ErrorbarContainer):
                handle = handle.lines[0]
            if isinstance(a, Line2D) and id(a) not in containers:
                assert isinstance(handle, Line2D), (where, label)
                assert handle.get_marker() == a.get_marker(), (where, label)
                assert _dashes(handle) == _dashes(a), (where, label)


def _dashes(line):
    """A line's style as drawn: ``get_linestyle()`` says only ``--`` for every dash pattern,
    so the pattern (matplotlib's unscaled one) is compared too."""
    return line.get_linestyle(), getattr(line, "_unscaled_dash_pattern", None)


def _distinct(lines) -> None:
    """Every line its own colour and its own line style."""
    from matplotlib.colors import to_hex
    assert len({to_hex(ln.get_color()) for ln in lines}) == len(lines)
    assert len({_dashes(ln) for ln in lines}) == len(lines)


def test_validation_figure_keeps_coinciding_methods_apart(drawn):
    same = ([0, 20, 40], [1.0, 2.0, 3.0])  # every method the same curve (a collapse)
    plots.validation_figure({k: same for k in FIG2}, "fig2.png")
    fig = drawn[-1]
    check_readable(fig)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "meta-iteration" and "reward" in ax.get_ylabel()
    lines = ax.lines
    assert [ln.get_label() for ln in lines] == list(FIG2)
    _distinct(lines)
    # drawn first is widest and lowest; each later one narrower, on top, hollow markers
    widths = [ln.get_linewidth() for ln in lines]
    sizes = [ln.get_markersize() for ln in lines]
    assert widths == sorted(widths, reverse=True) and len(set(widths)) == len(widths)
    assert sizes == sorted(sizes, reverse=True) and len(set(sizes)) == len(sizes)
    assert [ln.get_zorder() for ln in lines] == sorted(ln.get_zorder() for ln in lines)
    assert all(ln.get_markerfacecolor() == "none" for ln in lines)
    assert len({ln.get_marker() for ln in lines}) == len(lines)


def test_a_method_keeps_its_style_across_figures():
    fig2, fig3 = plots.styles(FIG2), plots.styles(FIG3)
    assert fig2[FIG2[0]] == fig3[FIG3[0]]  # meta-DRL
    assert fig2["joint (no update)"] == fig3["joint (lr 0)"]
    assert fig2["joint (adapted, 5 updates)"] == fig3["joint (lr 0.005)"]
    assert fig2["joint (no update)"] != fig2["joint (adapted, 5 updates)"]
    # unknown labels and a repeated method get the styles still free in the figure
    many = plots.styles(["meta-DRL", "meta-DRL (other)", "task 1", "task 2"])
    assert len({s["color"] for s in many.values()}) == 4
    assert len({str(s["ls"]) for s in many.values()}) == 4


def test_training_figure(drawn):
    rows = [{"iteration": i, "reward": float(i)} for i in range(1, 5)]
    rows += [{"iteration": 4, "val_reward": 3.0, "val_reward_no_update": 1.0}]
    plots.training_figure(rows, "training.png", title="fomaml", xlabel="meta-iteration")
    fig = drawn[-1]
    check_readable(fig)
    assert fig.axes[0].get_xlabel() == "meta-iteration"
    _distinct(fig.axes[0].lines)


def _world_and_task():
    scn = load_scenario("paper")
    return scn.world, scn.task_sets()["figure"][0]


def _episode(cfg, T=6, collectors=1):
    rng = np.random.default_rng(0)
    U = collectors + cfg.intruders
    pos = rng.uniform(0, cfg.area_size, (T + 1, U, 2))
    pres = np.ones((T + 1, U), bool)
    pres[-2:, 0] = False  # the first collector ended a slot early
    return pos, pres


def test_trajectory_panels_name_every_marker_in_metres(drawn):
    cfg, task = _world_and_task()
    pos, pres = _episode(cfg)
    curves = {k: np.linspace(0.0, 5.0, 6) for k in FIG3}
    causes = ("goal", "collision", "lost", "deadline")
    trajs = {k: (pos, pres, "caption", [c]) for k, c in zip(FIG3, causes)}
    plots.adaptation_figure(cfg, task, curves, trajs, "fig3.png", title="Fig. 3")
    fig = drawn[-1]
    check_readable(fig)
    curve_ax, *panels = [ax for ax in fig.axes if ax.axison]
    assert curve_ax.get_xlabel() == "adaptation update"
    _distinct(curve_ax.lines)
    assert len(panels) == len(FIG3)
    for ax in panels:
        assert (ax.get_xlabel(), ax.get_ylabel()) == ("x [m]", "y [m]")
    names = {t.get_text() for t in fig.legends[0].get_texts()}
    path = plots.COLLECTOR_PATH
    assert {"GN", "cluster centre", "final area", "start", path, "intruder walk",
            "intruder's last position", "end: goal", "end: collision", "end: lost",
            "end: deadline"} <= names
    # each panel's collector in its method's colour; its entries are black
    colours = [next(ln for ln in ax.lines if ln.get_label() == path).get_color()
               for ax in panels]
    assert len(set(colours)) == len(panels)
    entries = dict(zip((t.get_text() for t in fig.legends[0].get_texts()),
                       fig.legends[0].legend_handles))
    for name in (path, "start", "end: goal", "end: collision"):
        assert entries[name].get_color() == "black", name


def test_several_collectors_are_named_by_colour(drawn):
    cfg, task = _world_and_task()
    pos, pres = _episode(cfg, collectors=2)
    trajs = {"per-agent FOMAML": (pos, pres, "c", ["goal", "deadline"]),
             "shared FOMAML": (pos, pres, "c")}
    plots.adaptation_figure(dataclasses.replace(cfg, collectors=2), task,
                            {k: [0.0, 1.0] for k in trajs}, trajs, "traj.png",
                            collector_colors=plots.AGENT_COLORS)
    fig = drawn[-1]
    check_readable(fig)
    names = {t.get_text() for t in fig.legends[0].get_texts()}
    assert {"collector 0", "collector 1", "end"} <= names


def test_study_figure_draws_rates_in_percent(drawn):
    rows = [{"factor": f, "value": v, "collector": c, "collision_rate": 0.25,
             "collision_rate_ci": 0.05, "collisions_per_encounter": 0.5,
             "collisions_per_encounter_ci": 0.1, "sensed_collisions_per_encounter": 0.1,
             "sensed_collisions_per_encounter_ci": float("nan")}
            for f in ("intruders", "sensing_range") for v in (1, 2)
            for c in ("trained", "random")]
    plots.study_figure(rows, "study.png", title="study")
    fig = drawn[-1]
    check_readable(fig)
    top = fig.axes[0]
    assert top.get_ylabel() == "collision rate (%)"
    data = [c.lines[0] for c in top.containers]
    assert np.allclose(data[0].get_ydata(), 25.0)
    _distinct(data)


def test_reliability_figure(drawn):
    edges = np.array([0.0, 0.01, 0.1, 1.0])
    cal = Calibration(edges=edges, count=np.array([90, 9, 1]),
                      predicted=np.array([0.005, 0.05, 0.3]),
                      observed=np.array([0.0, 0.1, 1.0]), ece=0.01, brier=0.02,
                      action_count=np.array([40, 60]),
                      action_predicted=np.array([0.01, 0.02]),
                      action_observed=np.array([0.0, 0.05]))
    plots.reliability_figure(cal, "reliability.png", title="head")
    fig = drawn[-1]
    check_readable(fig)
    ax, bx = fig.axes
    assert "%" in ax.get_xlabel() and "%" in ax.get_ylabel() and "%" in bx.get_ylabel()
    assert np.allclose([p.get_height() for p in bx.containers[0]], [1.0, 2.0])


def test_adversary_figures(drawn):
    rows = [{"collector": c, "intruders": k, "collision_rate": 0.1 * (i + 1),
             "collision_rate_ci": 0.02} for c in ("robust", "plain")
            for i, k in enumerate(KINDS) for _ in range(2)]
    seeds_figure(rows, Path("adversary.png"), title="held out")
    check_readable(drawn[-1])
    metrics = [{"iteration": i, "cause_collision": 0.2, "collision_vs_a": 0.1,
                "collision_vs_b": None if i % 2 else 0.3} for i in range(1, 9)]
    adversary_training_figure(metrics, ["a", "b", "never"], Path("training.png"))
    fig = drawn[-1]
    check_readable(fig)
    _distinct(fig.axes[0].lines)


def test_matrix_figure(drawn):
    m = Matrix(factor="intruder_step", values=(5.0, 10.0), tasks=1, episodes=1, seeds=(0,),
               baseline="random", collectors={"plain": ("p",), "robust": ("r",)},
               intruder_policies={"random": ("random_walk",), "pursuer": ("pursuer",)})
    rows = [{"collector": c, "intruders": i, "value": v, "metric": metric, "mean": 0.2,
             "ci": 0.05} for c in m.collectors for i in m.intruder_policies for v in m.values
            for metric in ("collision_rate", "data_collected")]
    matrix_figure(rows, m, Path("matrix.png"), title="matrix")
    fig = drawn[-1]
    check_readable(fig)
    assert fig.axes[0].get_ylabel() == "collision rate (%)"
    _distinct([c.lines[0] for c in fig.axes[0].containers])


@pytest.mark.parametrize("grids", [("base",), ("base", "world.intruders=5")])
def test_sweep_figure(drawn, grids):
    keys = ("meta-DRL", "joint (no update)", "joint (adapt)")
    done = [CellResult(id=f"s{s}-{g}", seed=s, grid=g, algo=None, out=Path("."),
                       status="done",
                       rows=[{"key": k, "data_collected": 1.0 + s, "success_rate": 0.5,
                              "reward": 10.0} for k in keys]) for s in (0, 1) for g in grids]
    table = [{"grid": g, "key": k, "n_seeds": 2, "data_collected": 1.5,
              "data_collected_ci": 0.1, "success_rate": 0.5, "success_rate_ci": float("nan"),
              "reward": 10.0, "reward_ci": 1.0} for g in grids for k in keys]
    table2_figure(done, table, Path("sweep_table2.png"))
    check_readable(drawn[-1])

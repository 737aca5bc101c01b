"""The observation layout: which entries of an agent's observation vector mean what.

:func:`observation_layout` builds, from a ``WorldConfig``, the layout of a collector's or an
intruder's observation: named fields in index order, each a ``slice`` of the vector.  The core
writes observations field by field through it, the env's observation bounds are set field by
field from it, and plots or baselines read observations through it (``obs[..., lay.heading]``)
instead of by index.  :meth:`ObservationLayout.markdown` renders the table that the README and
the env's docstring show (tests check that they agree with it).

Sensing slots: the field ``sensed`` holds ``max_sensed`` slots of ``SENSED_WIDTH`` values each,
``SENSED_FIELDS`` in this order; :meth:`ObservationLayout.slot` gives the indices of slot k.
A slot's x, y are the sensed UAV's position ÷ L (``sensed_frame = "absolute"``, the paper's) or
its position minus the observer's, ÷ L (``"relative"``, :attr:`ObservationLayout.relative`);
v_x, v_y are its world-frame velocity in both (docs/model.md §4).  With ``"ego"``
(:attr:`ObservationLayout.ego`) the four are the offset (forward, lateral) ÷ r_A and the
velocity (forward, lateral) in the observer's heading frame; with ``"ego_cpa"``
(:attr:`ObservationLayout.cpa`) the same offset, then, in the v_x, v_y places, the time of the
closest approach if both fly straight on ÷ ``CPA_HORIZON`` and the signed miss distance ÷ r_A;
:func:`sensed_offset` turns a slot of any frame back into the world frame (the scripted
policies read it).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from .config import WorldConfig

SENSED_FIELDS = ("present", "x", "y", "vx", "vy")
"""The values of one sensing slot: present (1/0), x/L, y/L (relative frame: Δx/L, Δy/L), v_x,
v_y."""
SENSED_WIDTH = len(SENSED_FIELDS)
CPA_HORIZON = 2.0
"""``sensed_frame = "ego_cpa"``: the time to the closest approach is clipped to [0, H], H = 2
slots (with the paper's r_A = collector_step = 10 m, the time the collector takes to cross
the sensing disc), and given ÷ H."""
KINDS = ("collector", "intruder")


class Field(NamedTuple):
    """One field of an observation: ``name``, its ``slice`` of the vector, and its documentation
    (``meaning``, ``range``: text for the tables, not the bounds themselves)."""

    name: str
    slice: slice
    meaning: str
    range: str

    @property
    def width(self) -> int:
        return self.slice.stop - self.slice.start


class SensedSlot(NamedTuple):
    """Indices of one sensing slot's values in the observation vector."""

    present: int
    x: int
    y: int
    vx: int
    vy: int

    @property
    def values(self) -> slice:
        """The slot's ``SENSED_WIDTH`` values as one slice."""
        return slice(self.present, self.vy + 1)


@dataclass(frozen=True)
class ObservationLayout:
    """The fields of one kind of agent's observation, contiguous and in index order.

    Each field's slice is an attribute: ``lay.position``, ``lay.time``, ``lay.heading``,
    ``lay.sensed`` for both kinds; ``lay.goal_distance``, ``lay.gn_data``, ``lay.gn_id`` and,
    with ``knows_center``, ``lay.center`` for collectors.  ``dim`` is the vector's length;
    ``sensed_frame`` the frame of the sensed positions (``WorldConfig.sensed_frame``).
    """

    kind: str
    fields: tuple[Field, ...]
    max_sensed: int
    sensed_frame: str = "absolute"

    @property
    def relative(self) -> bool:
        """The sensed slots' x, y are relative to the observer (Δ = sensed − own, ÷ L)."""
        return self.sensed_frame == "relative"

    @property
    def ego(self) -> bool:
        """The sensed slots are in the observer's heading frame (offset ÷ r_A, velocity)."""
        return self.sensed_frame == "ego"

    @property
    def cpa(self) -> bool:
        """The sensed slots hold (present, Δf/r_A, Δl/r_A, t*/H, μ/r_A): the heading-frame
        offset and the closest approach under straight flight (``sensed_frame = "ego_cpa"``)."""
        return self.sensed_frame == "ego_cpa"

    @property
    def dim(self) -> int:
        return self.fields[-1].slice.stop if self.fields else 0

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def __post_init__(self) -> None:
        for f in self.fields:  # plain attributes: the core reads them every step
            object.__setattr__(self, f.name, f.slice)

    def __getattr__(self, name: str) -> slice:  # only called for names that are not fields
        if name.startswith("_") or name == "fields":  # copy and pickle probe these
            raise AttributeError(name)
        raise AttributeError(f"a {self.kind} observation has no field {name!r}; its fields are "
                             f"{', '.join(self.names)}")

    def __contains__(self, name: str) -> bool:
        return name in self.names

    def slot(self, k: int) -> SensedSlot:
        """Indices of sensing slot ``k`` (0: the nearest sensed UAV)."""
        if not 0 <= k < self.max_sensed:
            raise IndexError(f"sensing slot {k} is outside [0, {self.max_sensed})")
        return SensedSlot(*range(self.sensed.start + SENSED_WIDTH * k,
                                 self.sensed.start + SENSED_WIDTH * (k + 1)))

    def markdown(self) -> str:
        """The layout as a markdown table (index, field, meaning, range), one row per field."""
        rows = ["| index | field | meaning | range |", "|---|---|---|---|"]
        for f in self.fields:
            if f.width:
                rows.append(f"| {_indices(f.slice)} | `{f.name}` | {f.meaning} | {f.range} |")
        return "\n".join(rows)


def _indices(s: slice) -> str:
    if s.stop - s.start == 1:
        return str(s.start)
    if s.stop - s.start == 2:
        return f"{s.start}, {s.start + 1}"
    return f"{s.start} … {s.stop - 1}"


def _sensed_doc(cfg: WorldConfig) -> tuple[str, str]:
    vmax = max(1.0, cfg.intruder_step / cfg.collector_step)
    if cfg.sensed_frame == "ego_cpa":
        return (f"K = {cfg.max_sensed} × (present, Δf/r_A, Δl/r_A, t*/H, μ/r_A), nearest first; "
                "Δ = sensed − own position, f/l = forward/left of the own heading; closest "
                f"approach if both fly straight on: at t* ∈ [0, H = {CPA_HORIZON:g}] slots, "
                "miss μ (+: bearing turns left)", "[−1, 1]; t*/H: [0, 1]")
    if cfg.sensed_frame == "ego":
        return (f"K = {cfg.max_sensed} × (present, Δf/r_A, Δl/r_A, v_f, v_l), nearest first; "
                "Δ = sensed − own position, f/l = forward/left of the own heading",
                f"[−1, 1]; v: ±{vmax:g}")
    if cfg.sensed_frame == "relative":
        return (f"K = {cfg.max_sensed} × (present, Δx/L, Δy/L, v_x, v_y), nearest first; "
                "Δ = sensed − own position", f"[−1, 1] (±(1 + step/L) when lost); v: ±{vmax:g}")
    return (f"K = {cfg.max_sensed} × (present, x/L, y/L, v_x, v_y), nearest first",
            f"[0, 1]; v: ±{vmax:g}")


@lru_cache(maxsize=64)
def observation_layout(cfg: WorldConfig, kind: str) -> ObservationLayout:
    """The layout of a ``"collector"``'s or an ``"intruder"``'s observation in world ``cfg``.

    Collector: position, time, goal_distance, heading, gn_data, gn_id (``id_bits`` values),
    sensed (``SENSED_WIDTH·max_sensed``), center (2, only with ``knows_center``).  Intruder:
    position, heading, time, sensed (the collectors included)."""
    M = cfg.id_bits
    if kind == "collector":
        specs = [
            ("position", 2, "x/L, y/L: own position", "[0, 1] (±step/L when lost)"),
            ("time", 1, "t/T: slots used", "[0, 1]"),
            ("goal_distance", 1, "d_U/(collector_step·T): distance to the final area's centre",
             "≥ 0"),
            ("heading", 1, "Φ/π: own heading", "[−1, 1)"),
            ("gn_data", 1, "data_g: connected GN's remaining ÷ initial data (0: none)", "[0, 1]"),
            ("gn_id", M, f"ID_g: connected GN's index, M = {M} bits, MSB first (0s: none)",
             "{0, 1}"),
            ("sensed", SENSED_WIDTH * cfg.max_sensed, *_sensed_doc(cfg)),
        ]
        if cfg.knows_center:
            specs.append(("center", 2, "c_x/L, c_y/L: the task's cluster centre (`knows_center`)",
                          "[0, 1]"))
    elif kind == "intruder":
        specs = [
            ("position", 2, "x/L, y/L: own position", "[0, 1]"),
            ("heading", 1, "Φ/π: own heading", "[−1, 1)"),
            ("time", 1, "t/T: slots used", "[0, 1]"),
            ("sensed", SENSED_WIDTH * cfg.max_sensed, *_sensed_doc(cfg)),
        ]
    else:
        raise ValueError(f"kind must be one of {', '.join(map(repr, KINDS))}, got {kind!r}")
    fields, start = [], 0
    for name, width, meaning, rng in specs:
        fields.append(Field(name, slice(start, start + width), meaning, rng))
        start += width
    return ObservationLayout(kind, tuple(fields), cfg.max_sensed, cfg.sensed_frame)


def collector_obs_dim(cfg: WorldConfig) -> int:
    """Length of a collector's observation vector."""
    return observation_layout(cfg, "collector").dim


def intruder_obs_dim(cfg: WorldConfig) -> int:
    """Length of an intruder's observation vector."""
    return observation_layout(cfg, "intruder").dim


def sensed_offset(cfg: WorldConfig, lay: ObservationLayout, obs, k: int):
    """Slot ``k`` of the observations ``obs`` [B, D] (float64 array) in the world frame, in
    any ``sensed_frame``: ``(dx, dy, vx, vy)``, each [B]: the sensed UAV's offset from the
    observer in metres and its velocity (collector steps per slot).  Empty slots give
    garbage: mask them with the slot's ``present``.  ``"ego_cpa"`` holds no velocity: it is
    recovered from the closest approach (:func:`_cpa_velocity`)."""
    v = lay.slot(k)
    a, b, c, d = (obs[:, j] for j in (v.x, v.y, v.vx, v.vy))
    if lay.cpa:
        c, d = _cpa_velocity(cfg, lay, a, b, c, d)
    if lay.ego or lay.cpa:  # rotate back by the own heading Φ = obs[heading]·π, offset × r_A
        h = obs[:, lay.heading.start] * np.pi
        cs, sn = np.cos(h), np.sin(h)
        r = cfg.sensing_range
        return ((a * cs - b * sn) * r, (a * sn + b * cs) * r, c * cs - d * sn, c * sn + d * cs)
    L = cfg.area_size
    if lay.relative:
        return a * L, b * L, c, d
    return (a - obs[:, lay.position.start]) * L, (b - obs[:, lay.position.start + 1]) * L, c, d


def _cpa_velocity(cfg: WorldConfig, lay: ObservationLayout, pf, pl, tn, mu):
    """The sensed UAV's velocity (v_f, v_l) in the observer's heading frame, collector steps
    a slot, from an ``"ego_cpa"`` slot (p = (pf, pl), t*/H = ``tn``, μ = ``mu``, each [B]).

    With ρ = |p| and τ = t* > 0 the closest point m = p + w·τ is perpendicular to the relative
    velocity w, so |w| = √(ρ² − μ²)/τ and, in the basis (p̂, p̂ rotated +90°),
    w = (−(ρ² − μ²), μ·√(ρ² − μ²)) / (τ·ρ) r_A a slot; then v = w·r_A/collector_step + (s, 0),
    s the observer's own speed (collector 1, intruder intruder_step/collector_step).  Exact
    for 0 < t* < H, approximate where t* was clipped at H; at t* = 0 (receding, or no relative
    motion) w is unknown and taken as 0, i.e. v = the observer's own velocity."""
    s = 1.0 if lay.kind == "collector" else cfg.intruder_step / cfg.collector_step
    tau = tn * CPA_HORIZON
    rho2 = pf * pf + pl * pl
    rho = np.sqrt(rho2)
    root = np.sqrt(np.maximum(rho2 - mu * mu, 0.0))
    ok = (tau > 0) & (rho > 0)
    den = np.where(ok, tau * rho * rho, 1.0)  # the components of w along p and p⊥, ÷ ρ
    a, b = np.where(ok, -root * root / den, 0.0), np.where(ok, mu * root / den, 0.0)
    wf, wl = a * pf - b * pl, a * pl + b * pf
    scale = cfg.sensing_range / cfg.collector_step
    return wf * scale + s, wl * scale

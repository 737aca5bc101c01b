"""Hypothesis test (not a feature): ``sensed_frame = "ego_cpa"`` with another horizon H of the
closest approach's time (``uavswarm.layout.CPA_HORIZON``, 2 slots), monkeypatched for one
process that trains fomaml (paper_avoid_ego in the ego_cpa frame) and evaluates it on 40 tasks,
as ``diag.sh`` does.  With ``static`` after H the sensed UAVs' velocities are zeroed before
the closest approach is computed (the approach of the own straight move to their current
points: the random-walk intruders draw a fresh heading every slot).
usage, from the repository root: python docs/results/paper_avoid/levers/diag_cpa_horizon.py
NAME ITER H [static] [--set ...]"""
import sys

from scenarios.cli import main
from uavswarm import core as core_mod
from uavswarm import layout as layout_mod

name, iters, horizon, extra = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4:]
core_mod.CPA_HORIZON = layout_mod.CPA_HORIZON = horizon
static = bool(extra) and extra[0] == "static"
extra = extra[static:]
print("CPA horizon", horizon, "slots", "static" if static else "", flush=True)
if static:
    cpa = core_mod.Core._observe_cpa

    def observe_static(self, co, io):
        for out, lay in ((co, self.collector_obs_layout), (io, self.intruder_obs_layout)):
            for k in range(lay.max_sensed):
                out[..., [lay.slot(k).vx, lay.slot(k).vy]] = 0
        cpa(self, co, io)

    core_mod.Core._observe_cpa = observe_static
run = f"runs/diag/{name}"
overrides = [a for e in ['world.sensed_frame="ego_cpa"', "train.validate_every=100000", *extra]
             for a in ("--set", e)]
steps = (["train", "paper_avoid_ego", "--algo", "fomaml", "--iterations", iters,
          "--out", f"{run}/fomaml"],
         ["evaluate", f"{run}/fomaml/checkpoint.pt", "--tasks", "40", "--out", f"{run}/eval"])
sys.exit(next((rc for rc in (main([*cmd, *overrides, "--quiet"]) for cmd in steps) if rc), 0))

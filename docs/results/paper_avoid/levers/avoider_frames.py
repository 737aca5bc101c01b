"""The scripted Avoider and the straight flight in the paper's world (3 random-walk intruders,
r_A = 10 m) seen through each ``sensed_frame``: collision % of episodes and per encounter, on
the same 200 tasks x 20 episodes (seed 0).  In ``"ego_cpa"`` the Avoider reads the sensed
speed that ``uavswarm.layout.sensed_offset`` recovers from the closest approach.
usage, from the repository root: python docs/results/paper_avoid/levers/avoider_frames.py"""
import numpy as np

from agents.baselines import Avoider, StraightToGoal
from agents.rollout import rollout
from uavswarm import CAUSES, TaskSampler, WorldConfig

tasks = TaskSampler(WorldConfig()).sample(200, 0)
col = CAUSES.index("collision")
print("| frame | collector | collision % | per encounter % | encounters / episode |")
print("|---|---|---|---|---|")
for frame in ("absolute", "ego", "ego_cpa"):
    cfg = WorldConfig(sensed_frame=frame)
    for name, pol in (("avoider", Avoider(cfg)), ("straight", StraightToGoal(cfg))):
        r = rollout(cfg, tasks, pol, 20, 0)
        c, e = float(np.mean(r.cause == col)), float(np.mean(r.encounters))
        print(f"| {frame} | {name} | {100 * c:.1f} | {100 * c / e:.1f} | {e:.2f} |")

"""Validation during training plays the scenario's world, not the learner's training world."""

from __future__ import annotations

import scenarios.train
from agents.learners import make_learner
from scenarios.scenario import load_scenario
from scenarios.train import validate


def test_validation_plays_the_scenarios_world_not_the_curriculum(monkeypatch):
    scn = load_scenario("paper_avoid")  # trains among 8 intruders, evaluates among 3
    tc = scn.train_config("fomaml").replace(meta_batch=2, inner_updates=1, episodes=2,
                                            train_collision_scale=4.0)
    tasks = scn.task_sets()
    learner = make_learner(scn.world, tasks["train"][:4], tc)
    assert (learner.cfg.intruders, learner.cfg.collision_penalty) == (8, -200.0)
    seen = []

    def spy(cfg, *args, **kw):
        seen.append(cfg)
        return real(cfg, *args, **kw)

    real = scenarios.train.evaluate
    monkeypatch.setattr(scenarios.train, "evaluate", spy)
    small = scn.replace(run=scn.run.replace(validation_updates=1, validation_episodes=2))
    out = validate(learner, tasks["validation"][:1], small)
    assert seen and all(c == scn.world for c in seen)
    assert set(out) >= {"val_reward", "val_reward_no_update"}

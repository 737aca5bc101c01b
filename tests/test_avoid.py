"""Learned avoidance: the training-world curriculum option and a tiny, seeded
training in which a collector learns to leave the diagonal where an intruder hovers."""

import numpy as np
import pytest
import torch

from agents.config import LossConfig, TrainConfig
from agents.learners import make_learner
from agents.rollout import rollout
from uavswarm import CAUSES, Core, TaskSampler, WorldConfig
from uavswarm.config import ConfigError

COLLISION = CAUSES.index("collision")
# one intruder on the straight flight's path, barely moving (0.01 m per slot); a large final
# area and equal penalties for a collision and for leaving the area, so that flying round the
# intruder pays and flying off does not
WORLD = WorldConfig(intruders=1, intruder_step=0.01, horizon=20, final_area_size=40.0,
                    collision_penalty=-150.0, lost_penalty=-150.0)
BLOCK = (35.0, 35.0)  # on the diagonal, passed in slot 5 of the straight flight


class PinnedCore(Core):
    """A core whose intruder always starts at ``BLOCK`` (hand-built situation)."""

    def reset(self, tasks=None, seed=None, **kw):
        kw.setdefault("intruder_positions", np.tile(np.array(BLOCK), (self.B, 1, 1)))
        return super().reset(tasks, seed, **kw)


def _collisions(cfg, task, params, greedy, episodes=20):
    res = rollout(cfg, [task], params, episodes, 7, greedy=greedy,
                  core=PinnedCore(cfg, episodes))
    return float((res.cause == COLLISION).mean()), res


def test_the_straight_flight_hits_the_pinned_intruder():
    from agents.baselines import NoTurn
    task = TaskSampler(WORLD).sample(1, seed=0)[0]
    rate, _ = _collisions(WORLD, task, NoTurn(WORLD), greedy=True)
    assert rate == 1.0


def test_short_training_learns_to_deviate():
    """Vanilla REINFORCE (the paper_adapt loss) on one task with the intruder on the diagonal,
    from a policy that mostly flies straight: it collides in about a third of its episodes at
    first; after 60 updates (fixed seed) it hardly collides, and the greedy flight leaves the
    diagonal and passes the intruder."""
    task = TaskSampler(WORLD).sample(1, seed=0)[0]
    tc = TrainConfig(algo="vanilla", episodes=20, vanilla_lr=0.01, seed=0, hidden=(16, 8),
                     loss=LossConfig(gamma=0.99, reward_to_go=True, baseline=True))
    learner = make_learner(WORLD, [task], tc)
    learner._cores[tc.episodes] = PinnedCore(WORLD, tc.episodes)
    with torch.no_grad():  # start near the straight flight: the no-turn action favoured
        learner.phi["b3"][..., WORLD.n_actions // 2] += 3.0
    rate, _ = _collisions(WORLD, task, learner.phi, greedy=True, episodes=1)
    assert rate == 1.0  # greedy, it flies straight into the intruder
    hits = [learner.step()["cause_collision"] for _ in range(60)]
    assert np.mean(hits[:20]) > 0.3
    assert np.mean(hits[-20:]) < 0.1
    rate, res = _collisions(WORLD, task, learner.phi, greedy=True, episodes=1)
    assert rate == 0.0 and res.length[0, 0] > 5  # past slot 5, where the straight flight hit


def test_train_intruder_count_changes_only_the_training_world():
    tasks = TaskSampler(WorldConfig()).sample(4, seed=1)
    tc = TrainConfig(algo="fomaml", meta_batch=2, inner_updates=2, episodes=2,
                     train_intruder_count=8)
    learner = make_learner(WorldConfig(), tasks, tc)
    assert learner.cfg.intruders == 8
    back = tc.replace(train_intruder_count=-1)
    assert make_learner(WorldConfig(), tasks, back).cfg.intruders == 3
    assert learner.step()["encounters"] >= 0  # it trains in the denser world


@pytest.mark.parametrize("algo", ["pursuit", "agents"])
def test_train_intruder_count_refused_where_agents_are_the_worlds(algo):
    with pytest.raises(ConfigError, match=f"train_intruder_count = 5 is not for algo '{algo}'"):
        TrainConfig(algo=algo, train_intruder_count=5)


def test_train_intruder_count_bounds_and_its_old_name():
    with pytest.raises(ConfigError, match="train_intruder_count must be >= -1"):
        TrainConfig(train_intruder_count=-2)
    with pytest.raises(ConfigError, match="train_intruders in train is now called "
                                          "train_intruder_count .*train_intruder_count = 8"):
        TrainConfig.from_dict({"train_intruders": 8})
    with pytest.raises(ConfigError, match="now called train_intruder_count"):
        TrainConfig().replace(train_intruders=8)
    from scenarios.scenario import ScenarioError, load_scenario
    with pytest.raises(ScenarioError, match=r"train_intruders in \[train\] is now called "
                                            "train_intruder_count"):
        load_scenario("paper", ["train.train_intruders=8"])


def test_train_collision_scale_changes_only_the_training_world():
    from agents.learners.base import training_world
    cfg = WorldConfig()
    assert training_world(cfg, TrainConfig()) is cfg  # defaults: the scenario's world itself
    w = training_world(cfg, TrainConfig(train_collision_scale=4.0, train_intruder_count=5))
    assert (w.collision_penalty, w.intruders) == (-200.0, 5)
    assert w.replace(collision_penalty=-50.0, intruders=3) == cfg
    with pytest.raises(ConfigError,
                       match=r"train_collision_scale must be in \[0, 1000\], got 2000.0"):
        TrainConfig(train_collision_scale=2000.0)


def test_the_relative_preset_is_paper_adapt_with_the_levers():
    """paper_avoid's 'relative' preset differs from paper_adapt in the sensed frame and the
    training world only: same tasks, losses, protocol, and the evaluation world keeps the
    paper's 3 intruders."""
    from scenarios.scenario import load_scenario
    pv, pa = load_scenario("paper_avoid", preset="relative"), load_scenario("paper_adapt")
    assert pv.world == pa.world.replace(sensed_frame="relative")
    assert pv.world.intruders == 3 and pv.tasks == pa.tasks and pv.eval == pa.eval
    tc, ta = pv.train_config("fomaml"), pa.train_config("fomaml")
    assert tc == ta.replace(train_intruder_count=8, collision_beta=50.0)  # β unread without a head
    assert tc.collision_hidden == 0 and pv.loss_config() == pa.loss_config()


def test_a_checkpoint_stored_with_the_old_key_reads_under_the_new_one():
    """The 'relative' preset's committed checkpoint stores its scenario with
    ``train_intruders`` (the name the key had when it was trained): played without --scenario
    it reads as ``train_intruder_count``, where a scenario file with the old key is refused."""
    from pathlib import Path

    import torch

    from scenarios.checkpoints import checkpoint_scenario
    path = (Path(__file__).resolve().parent.parent
            / "docs/results/paper_avoid/relative/fomaml/checkpoint.pt")
    stored = torch.load(path, weights_only=True)["scenario"]["train"]
    assert stored["train_intruders"] == 8 and "train_intruder_count" not in stored
    scn = checkpoint_scenario(path, None, ["eval.updates=1"], None)
    assert scn.train_config("fomaml").train_intruder_count == 8 and scn.eval.updates == 1

"""The limits of the settings (``uavswarm.config``'s ``MAX_*``): a value that the core's float32
arithmetic cannot hold, or a size that would exhaust memory, is refused where it is set, with
the bound in the error; every value at its bound plays finite numbers; and the ``uavswarm``
command refuses such values, and out-of-range seeds, before it writes anything."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from agents.config import MAX_WIDTH, LossConfig, TrainConfig
from scenarios import study
from scenarios.cli import main
from scenarios.scenario import load_scenario
from scenarios.sections import EvalConfig, RunConfig, StudyConfig, TasksConfig
from uavswarm import ConfigError, Task, TaskSampler, WorldConfig, parallel_env
from uavswarm.config import (
    FLOAT32_MAX,
    MAX_EPISODES,
    MAX_ID_BITS,
    MAX_INTRUDERS,
    MAX_LENGTH,
    MAX_SEED,
    MAX_SNR_FACTOR,
    MAX_TASK_SET,
)
from uavswarm.core import Core

BIG_SEED = 1180591620717411303424  # 2^70, the seed of the report


# ------------------------------------------------------------------------------ values
@pytest.mark.parametrize("field, value, bound", [
    ("area_size", 1e30, "area_size must be <= 1e+09, got 1e+30"),
    ("collector_step", 1e30, "collector_step must be <= 1e+09"),
    ("sensing_range", 1e300, "sensing_range must be <= 1e+09"),
    ("uav_radius", 1e300, "uav_radius must be <= 1e+09"),
    ("cluster_std", 1e20, "cluster_std must be <= 1e+09"),
    ("altitude", 1e200, "altitude must be <= 1e+09"),
    ("altitude", 0.5, "altitude must be >= 1"),
    ("altitude_range", (1.0, 1e200), "altitude_range must be <= 1e+09"),
    ("altitude_range", (1e-3, 10.0), "altitude_range must be >= 1"),
    ("gn_data", 1e300, "gn_data must be <= 1e+06"),
    ("data_reward", 1e300, "data_reward must be <= 1e+06"),
    ("collision_penalty", -1e300, "collision_penalty must be >= -1e+06"),
    ("lost_penalty", -1e7, "lost_penalty must be >= -1e+06"),
    ("time_penalty", -1e7, "time_penalty must be >= -1e+06"),
    ("step_cost", 1e7, "step_cost must be <= 1e+06"),
    ("tx_power", 1e30, "tx_power/noise_power·altitude = 1e+37 must be <= 1e+30"),
    ("noise_power", 1e-300, "tx_power/noise_power·altitude = 1e+300 must be <= 1e+30"),
    ("tx_power_range", (0.1, 1e30), "tx_power_range[1]/noise_power·altitude"),
    ("noise_power_range", (1e-40, 1e-6), "tx_power/noise_power_range[0]·altitude"),
])
def test_values_float32_cannot_hold_are_refused_with_the_bound(field, value, bound):
    with pytest.raises(ConfigError) as e:
        WorldConfig(**{field: value})
    assert bound in str(e.value)
    assert "float32" in str(e.value)


def test_the_channel_bound_takes_the_range_ends_a_task_can_draw():
    # P/σ²·H_v = 1e5 · 1e9 = 1e14: fine; the same altitude with P = 1e22 is 1e36: refused
    assert WorldConfig(altitude_range=(1.0, 1e9)).altitude_range == (1.0, 1e9)
    with pytest.raises(ConfigError, match=r"altitude_range\[1\]=1000000000.0"):
        WorldConfig(altitude_range=(1.0, 1e9), tx_power=1e16)


@pytest.mark.parametrize("config", [
    {"gn_data": 1e300}, {"collector_step": 1e30}, {"sensing_range": 1e300},
    {"area_size": 1e30}])
def test_the_env_refuses_them_at_construction(config):
    # the report: NaN observations or rewards, or an OverflowError '(34, ...)' naming no field
    with pytest.raises(ConfigError, match=next(iter(config))):
        parallel_env(**config)


def _play(cfg: WorldConfig, tasks, steps: int = 12, B: int = 2):
    """Step a core of ``cfg`` on ``tasks`` (one per row), every action in turn; returns every
    observation and reward as float64 arrays."""
    core = Core(cfg, B)
    res = core.reset(tasks, seed=0)
    seen = [res.collector_obs, res.intruder_obs]
    for t in range(steps):
        a = np.full((B, cfg.collectors), t % cfg.n_actions)
        res = core.step(a, autoreset=True)
        seen += [res.collector_obs, res.intruder_obs, res.collector_reward, res.intruder_reward,
                 res.collected]
    return seen, core


@pytest.mark.parametrize("world", [
    {"area_size": MAX_LENGTH, "final_area_size": MAX_LENGTH / 2, "collector_step": MAX_LENGTH,
     "intruder_step": MAX_LENGTH, "sensing_range": MAX_LENGTH, "uav_radius": MAX_LENGTH,
     "cluster_std": MAX_LENGTH, "altitude": MAX_LENGTH, "collectors": 2},
    {"area_size": MAX_LENGTH, "sensing_range": MAX_LENGTH, "collectors": 2, "intruders": 5,
     "altitude": MAX_LENGTH, "tx_power": 1e15},  # P/σ²·H_v = 1e30 at 1e9 m
    {"altitude": 1.0, "tx_power": 1e24, "path_loss_exponent": 1e3, "collectors": 3,
     "cluster_std": 0.0},  # P/σ²·H_v = 1e30 at 1 m, Γ huge
    {"gn_data": 1e6, "data_reward": 1e6, "collision_penalty": -1e6, "lost_penalty": -1e6,
     "time_penalty": -1e6, "step_cost": 1e6, "tx_power": 1e24, "altitude": 1.0,
     "collectors": 2, "horizon": 5},
])
def test_every_value_at_its_bound_plays_finite_numbers(world):
    cfg = WorldConfig(**world)
    seen, core = _play(cfg, TaskSampler(cfg).sample(2, seed=1))
    for arr in seen:
        assert np.all(np.isfinite(arr)), arr
    assert np.all(np.isfinite(core.episode_return)) and np.all(np.isfinite(core.data_collected))


def test_the_most_gns_at_the_largest_data_play_finite_numbers():
    cfg = WorldConfig(id_bits=MAX_ID_BITS, gn_min=2 ** MAX_ID_BITS, gn_max=2 ** MAX_ID_BITS,
                      gn_data=1e6, data_reward=1e6, tx_power=1e24, altitude=1.0, horizon=3,
                      intruders=0)
    seen, core = _play(cfg, TaskSampler(cfg).sample(1, seed=0) * 2, steps=3)
    assert all(np.all(np.isfinite(a)) for a in seen)


@pytest.mark.parametrize("change, words", [
    ({"altitude": 1e200}, "altitude must be <= 1e+09"),
    ({"altitude": 0.5}, "altitude must be >= 1"),
    ({"gn_data": [1e300, 1.0]}, "gn_data must be <= 1e+06 (rewards and returns are float32), "
                                "got 1e+300"),
    ({"gn_positions": [[1e30, 0.0], [0.0, 0.0]]}, "gn_positions must be <= 1e+09"),
    ({"cluster_center": [0.0, -1e30]}, "cluster_center must be >= -1e+09"),
    ({"tx_power": 1e30}, "tx_power/noise_power·altitude = 1e+37 must be <= 1e+30"),
])
def test_a_task_refuses_values_float32_cannot_hold(change, words):
    d = {"gn_positions": [[1.0, 2.0], [3.0, 4.0]], "gn_data": [1.0, 1.0],
         "cluster_center": [2.0, 3.0], **change}
    with pytest.raises(ConfigError) as e:
        Task(**d)
    assert words in str(e.value)


def test_a_task_holds_at_most_as_many_gns_as_id_bits_can_name():
    n = 2 ** MAX_ID_BITS
    Task(gn_positions=np.zeros((n, 2)), gn_data=np.ones(n), cluster_center=[0.0, 0.0])
    with pytest.raises(ConfigError, match="at most 2\\^16 = 65536 GNs"):
        Task(gn_positions=np.zeros((n + 1, 2)), gn_data=np.ones(n + 1), cluster_center=[0, 0])


def test_learning_rates_must_be_float32():
    for key in ("meta_lr", "inner_lr", "joint_lr", "vanilla_lr", "reptile_lr"):
        with pytest.raises(ConfigError, match=f"{key} must be <= 3.4028234663852886e\\+38, "
                                              "got 1e\\+308 \\(torch computes in float32"):
            TrainConfig(**{key: 1e308})
    assert TrainConfig(meta_lr=FLOAT32_MAX).meta_lr == FLOAT32_MAX
    with pytest.raises(ConfigError, match="entropy_coef must be <= "):
        LossConfig(entropy_coef=1e300)
    with pytest.raises(ConfigError, match="lr must be <= "):
        EvalConfig(lr=1e300)
    with pytest.raises(ConfigError, match="validation_lr must be <= "):
        RunConfig(validation_lr=1e300)


# ------------------------------------------------------------------------------ sizes
@pytest.mark.parametrize("cls, key, value, words", [
    (WorldConfig, "id_bits", 40, "id_bits must be <= 16, got 40"),
    (WorldConfig, "id_bits", 64, "id_bits must be <= 16, got 64"),
    (WorldConfig, "intruders", 20000, "intruders must be <= 256, got 20000"),
    (WorldConfig, "collectors", 10**6, "collectors must be <= 64"),
    (WorldConfig, "max_sensed", 10**6, "max_sensed must be <= 256"),
    (WorldConfig, "n_actions", 10**9, "n_actions must be <= 4096"),
    (WorldConfig, "intruder_headings", 10**9, "intruder_headings must be <= 4096"),
    (WorldConfig, "horizon", 10**9, "horizon must be <= 10000"),
    (TrainConfig, "hidden", (100000, 100000), "hidden[0] must be <= 1024, got 100000"),
    (TrainConfig, "meta_batch", 10**6, "meta_batch must be <= 10000"),
    (TrainConfig, "episodes", 10**9, "episodes must be <= 1000"),
    (TasksConfig, "n_train", 100000000, "n_train must be <= 1000000, got 100000000"),
    (TasksConfig, "n_validation", 10**6, "n_validation must be <= 10000"),
    (TasksConfig, "n_eval", 10**6, "n_eval must be <= 10000"),
    (RunConfig, "validation_episodes", 10**9, "validation_episodes must be <= 1000"),
    (EvalConfig, "episodes", 1000000000, "episodes must be <= 1000, got 1000000000"),
    (EvalConfig, "eval_episodes", 10**9, "eval_episodes must be <= 1000"),
    (StudyConfig, "intruders", (0, 20000), "intruders[1] must be <= 256"),
    (StudyConfig, "tasks", 10**9, "tasks must be <= 10000"),
    (StudyConfig, "episodes", 10**9, "episodes must be <= 1000"),
    (StudyConfig, "sensing_range", (5.0, 1e300), "sensing_range[1] must be <= 1e+09"),
])
def test_sizes_that_would_exhaust_memory_are_refused_with_the_bound(cls, key, value, words):
    with pytest.raises(ConfigError) as e:
        cls(**{key: value})
    assert words in str(e.value)


def test_sizes_at_their_bounds_are_accepted():
    assert WorldConfig(id_bits=16, gn_max=2 ** 16, intruders=MAX_INTRUDERS, horizon=10_000,
                       collectors=64, collector_spacing=1.0, max_sensed=256,
                       n_actions=4096).id_bits == 16
    assert TrainConfig(hidden=(MAX_WIDTH, MAX_WIDTH), episodes=MAX_EPISODES).hidden[0] == 1024
    assert TasksConfig(n_train=MAX_TASK_SET).n_train == 10**6
    with pytest.raises(ConfigError, match="number of tasks must be <= 1000000"):
        TaskSampler().sample(MAX_TASK_SET + 1, seed=0)


# ------------------------------------------------------------------------------ seeds
@pytest.mark.parametrize("cls, key, value", [
    (TrainConfig, "seed", BIG_SEED), (TasksConfig, "seed", 2**63), (EvalConfig, "seed", 2**63),
    (StudyConfig, "seeds", (0, BIG_SEED))])
def test_every_seed_setting_is_a_signed_64_bit_integer(cls, key, value):
    with pytest.raises(ConfigError, match="must be <= 9223372036854775807, got .*64-bit"):
        cls(**{key: value})
    ok = (MAX_SEED,) if key == "seeds" else MAX_SEED
    assert getattr(cls(**{key: ok}), key) == ok


def test_the_largest_seed_is_one_torch_and_numpy_take():
    # the learners seed torch with the seed and reproduce's scratch net with seed + 1
    torch.Generator().manual_seed(MAX_SEED + 1)
    np.random.default_rng([MAX_SEED, 10**6])
    with pytest.raises((RuntimeError, ValueError, OverflowError)):
        torch.Generator().manual_seed(BIG_SEED)  # what the report saw, after writing tasks


# ------------------------------------------------------------------------------ the CLI
@pytest.mark.parametrize("argv, words", [
    (["--set", "world.id_bits=64"], "id_bits must be <= 16, got 64"),
    (["--set", "world.id_bits=40"], "id_bits must be <= 16, got 40"),
    (["--set", "world.intruders=20000"], "intruders must be <= 256"),
    (["--set", "world.area_size=1e30"], "area_size must be <= 1e+09"),
    (["--set", "world.sensing_range=1e300"], "sensing_range must be <= 1e+09"),
    (["--set", "train.meta_lr=1e308"], "meta_lr must be <= 3.4028234663852886e+38"),
    (["--set", "train.hidden=[100000,100000]"], "hidden[0] must be <= 1024"),
    (["--set", "tasks.n_train=100000000"], "n_train must be <= 1000000"),
    (["--seed", str(BIG_SEED)], f"--seed must be <= 9223372036854775807, got {BIG_SEED}"),
])
def test_train_refuses_before_writing_anything(argv, words, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "paper", "--algo", "fomaml", "--out", str(out), "--quiet",
                 *argv]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1, err
    assert not out.exists()


@pytest.mark.parametrize("argv, words", [
    (["--episodes", "1000000000"], "--episodes must be <= 1000, got 1000000000"),
    (["--eval-episodes", "1000000000"], "--eval-episodes must be <= 1000"),
    (["--tasks", "100000000"], "--tasks must be <= 10000"),
    (["--seed", str(BIG_SEED)], "--seed must be <= 9223372036854775807"),
    (["--task-seed", str(BIG_SEED)], "--task-seed must be <= 9223372036854775807"),
    (["--lr", "1e308"], "--lr must be <= 3.4028234663852886e+38"),
])
def test_evaluate_options_have_their_eval_keys_bounds(argv, words, tmp_path, capsys):
    # checked before the checkpoint is even read (this one does not exist)
    assert main(["evaluate", str(tmp_path / "none.pt"), "--out", str(tmp_path / "ev"),
                 *argv]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1, err
    assert not (tmp_path / "ev").exists()


@pytest.mark.parametrize("error, words", [
    (MemoryError("Unable to allocate 64.0 GiB for an array with shape (8589934592,)"),
     "MemoryError (Unable to allocate 64.0 GiB"),
    (RuntimeError("[enforce fail at alloc_cpu.cpp:127] DefaultCPUAllocator: can't allocate "
                  "memory: you tried to allocate 40000000000 bytes."), "RuntimeError ("),
    (OverflowError("(34, 'Numerical result out of range')"), "a number too large"),
])
def test_memory_and_overflow_errors_are_one_line(error, words, monkeypatch, capsys):
    def boom(args):
        raise error
    monkeypatch.setattr(study, "run", boom)
    assert main(["study", "paper", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("uavswarm study: error: ") and words in err, err
    assert err.count("\n") == 1
    if not isinstance(error, OverflowError):
        assert "out of memory; lower the sizes" in err


def test_other_runtime_errors_still_raise(monkeypatch):
    def boom(args):
        raise RuntimeError("step() called before reset()")
    monkeypatch.setattr(study, "run", boom)
    with pytest.raises(RuntimeError, match="before reset"):
        main(["study", "paper", "--quiet"])


def test_defaults_and_packaged_scenarios_stay_within_the_bounds():
    from scenarios.scenario import packaged_scenarios
    for name in packaged_scenarios():
        scn = load_scenario(name)
        for preset in scn.presets:
            load_scenario(name, preset=preset)
    w = WorldConfig()
    assert w.tx_power / w.noise_power * w.altitude <= MAX_SNR_FACTOR
    assert math.isfinite(float(np.float32(w.sensing_range ** 2)))

"""The configuration dataclasses: WorldConfig (Table I defaults, validation whose errors name the
field and the value, TOML, replace()), TrainConfig and LossConfig, and the one field validator
they share."""

import math

import pytest

from agents.config import LossConfig, TrainConfig
from uavswarm import ConfigError, WorldConfig
from uavswarm.config import known_keys


def test_defaults_are_table_one():
    c = WorldConfig()
    assert c.area_size == 80.0 and c.final_area_size == 10.0
    assert c.horizon == 50 and c.collector_step == 10.0
    assert c.n_actions == 5 and c.max_turn == pytest.approx(math.pi / 3)
    assert c.turn_angles == pytest.approx(tuple(math.radians(a) for a in (-60, -30, 0, 30, 60)))
    assert c.start_heading == pytest.approx(math.pi / 4)
    assert c.intruders == 3 and c.intruder_step == 5.0 and c.collectors == 1
    assert c.uav_radius == 0.5 and c.sensing_range == 10.0 and c.max_sensed == 2
    assert c.collision_check == "swept"
    assert (c.gn_min, c.gn_max, c.id_bits) == (2, 6, 3)
    assert c.cluster_std == 5.0 and c.gn_data == 1.0
    assert (c.tx_power, c.noise_power, c.path_loss_exponent, c.altitude) == (0.1, 1e-6, 4.0, 10.0)
    assert c.data_reward == 50.0
    assert c.collision_penalty == c.lost_penalty == c.time_penalty == -50.0
    assert c.step_cost == 1.0 and c.knows_center is False
    assert c.final_area_center == (75.0, 75.0)
    assert c.n_uavs == 4
    assert all(getattr(c, k) is None for k in known_keys() if k.endswith("_range")
               and k != "sensing_range")


def test_config_is_frozen():
    with pytest.raises(AttributeError):
        WorldConfig().horizon = 3


@pytest.mark.parametrize("field, value", [
    ("area_size", -80.0), ("area_size", 0.0), ("final_area_size", -1.0),
    ("collector_step", -10.0), ("intruder_step", -5.0), ("uav_radius", -0.5),
    ("sensing_range", -1.0), ("gn_data", -1.0), ("tx_power", 0.0), ("noise_power", -1e-6),
    ("altitude", -10.0), ("path_loss_exponent", 0.0), ("cluster_std", -5.0),
    ("horizon", 0), ("horizon", -3), ("horizon", 2.5), ("horizon", True), ("collectors", 0),
    ("n_actions", 0), ("intruders", -1), ("intruder_headings", 0), ("max_sensed", -1),
    ("gn_min", 0), ("id_bits", 0), ("gn_max", 9), ("collision_check", "sphere"),
    ("intruder_reward", "chase"), ("max_turn", 4.0), ("max_turn", -0.1),
    ("area_size", float("nan")), ("data_reward", float("inf")), ("area_size", "80"),
    ("final_area_size", 90.0), ("intruder_step", 100.0), ("knows_center", "yes"),
    ("tx_power_range", (0.2, 0.1)), ("tx_power_range", (0.1,)), ("tx_power_range", 0.1),
    ("noise_power_range", (0.0, 1e-6)), ("altitude_range", (-1.0, 5.0)),
    ("path_loss_exponent_range", (2.0, float("nan"))), ("altitude_range", ("a", "b")),
])
def test_every_validation_names_field_and_value(field, value):
    with pytest.raises(ConfigError) as e:
        WorldConfig(**{field: value})
    msg = str(e.value)
    assert field in msg
    assert repr(value) in msg or str(value) in msg, msg


def test_gn_max_bounded_by_id_bits():
    with pytest.raises(ConfigError, match=r"gn_max=9 .*2\^id_bits = 8"):
        WorldConfig(gn_max=9)
    assert WorldConfig(gn_max=9, id_bits=4).gn_max == 9
    assert WorldConfig(gn_max=8).gn_max == 8
    with pytest.raises(ConfigError, match="gn_max must be >= gn_min"):
        WorldConfig(gn_min=5, gn_max=4)


def test_ranges_accept_lists_and_become_tuples():
    c = WorldConfig(noise_power_range=[1e-7, 1e-5])
    assert c.noise_power_range == (1e-7, 1e-5)
    hash(c)  # still hashable: frozen with tuples


def test_replace_validates_and_rejects_unknown_keys():
    c = WorldConfig()
    d = c.replace(horizon=7, intruders=0)
    assert (d.horizon, d.intruders, c.horizon) == (7, 0, 50)
    with pytest.raises(ConfigError, match="horizon must be >= 1, got 0"):
        c.replace(horizon=0)
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['horizn'\].*known keys:.*horizon"):
        c.replace(horizn=7)


def test_turn_angles_of_one_action():
    assert WorldConfig(n_actions=1).turn_angles == (0.0,)


def test_to_dict_from_dict_round_trip():
    c = WorldConfig(horizon=9, tx_power_range=(0.05, 0.2), knows_center=True)
    assert WorldConfig.from_dict(c.to_dict()) == c


def test_toml_loading(tmp_path):
    p = tmp_path / "world.toml"
    p.write_text('[world]\nhorizon = 20\nintruders = 0\ncollision_check = "endpoint"\n'
                 'noise_power_range = [1e-7, 1e-5]\n\n[train]\nlr = 0.1\n')
    c = WorldConfig.from_toml(p)
    assert (c.horizon, c.intruders, c.collision_check) == (20, 0, "endpoint")
    assert c.noise_power_range == (1e-7, 1e-5)
    top = tmp_path / "top.toml"
    top.write_text("area_size = 100.0\n")
    assert WorldConfig.from_toml(top, table=None).area_size == 100.0
    # a file without the table gives the paper's world
    assert WorldConfig.from_toml(top) == WorldConfig()


def test_toml_unknown_key_lists_known_keys(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[world]\nhorizon = 20\nsensing_radius = 3.0\n")
    with pytest.raises(ConfigError) as e:
        WorldConfig.from_toml(p)
    msg = str(e.value)
    assert "sensing_radius" in msg
    for k in known_keys():
        assert k in msg


def test_toml_bad_values_and_bad_table(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[world]\nhorizon = 2.5\n")
    with pytest.raises(ConfigError, match="horizon must be an integer, got 2.5"):
        WorldConfig.from_toml(p)
    p.write_text("world = 5\n")
    with pytest.raises(ConfigError, match="world"):
        WorldConfig.from_toml(p)
    p.write_text("[world\nhorizon = 3\n")
    with pytest.raises(ConfigError, match="bad.toml"):
        WorldConfig.from_toml(p)


# ------------------------------------------------------------------------------ learning settings
def test_train_config_defaults_are_the_papers():
    tc = TrainConfig()
    assert (tc.algo, tc.meta_batch, tc.inner_updates, tc.episodes) == ("fomaml", 20, 20, 20)
    assert (tc.inner_lr, tc.meta_lr, tc.joint_lr, tc.loss.gamma) == (0.02, 0.03, 1e-5, 0.9)
    assert tc.meta_optimizer == "sgd" and tc.hidden == (50, 20)
    assert tc.loss == LossConfig()  # eq. (6) as written
    assert TrainConfig.from_dict(tc.to_dict()) == tc


def test_train_config_nests_the_loss():
    tc = TrainConfig(loss={"gamma": 0.99, "entropy_coef": 5})
    assert tc.loss == LossConfig(gamma=0.99, entropy_coef=5.0)
    assert isinstance(tc.loss.entropy_coef, float)
    d = tc.to_dict()
    assert d["loss"] == {"gamma": 0.99, "reward_to_go": False, "baseline": False,
                         "normalize": False, "entropy_coef": 5.0, "value_baseline": "none",
                         "gae_lambda": 1.0, "collision_coef": 0.0,
                         "collision_slots": "flown", "collision_label": "collision"}
    assert TrainConfig.from_dict(d) == tc
    assert tc.replace(hidden=[8, 6]).hidden == (8, 6)
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['gama'\] in train.loss.*gamma"):
        TrainConfig(loss={"gama": 0.5})
    with pytest.raises(ConfigError, match="loss must be a table, got 0.5"):
        TrainConfig(loss=0.5)


@pytest.mark.parametrize("field, value", [("algo", "ppo"), ("meta_batch", 0), ("episodes", 2.5),
                                          ("inner_lr", -1.0), ("meta_optimizer", "rmsprop"),
                                          ("hidden", (5,)), ("hidden", (50, 0)),
                                          ("joint_mode", "both"), ("meta_gradient", "every"),
                                          ("meta_steps", "each"), ("seed", -1),
                                          ("meta_lr", float("nan")), ("inner_lr", True)])
def test_train_config_rejects_bad_values(field, value):
    with pytest.raises(ConfigError, match=field) as e:
        TrainConfig(**{field: value})
    assert repr(value) in str(e.value) or repr(list(value)) in str(e.value)


@pytest.mark.parametrize("field, value", [("gamma", 1.5), ("gamma", -0.1), ("baseline", 1),
                                          ("normalize", "yes"), ("reward_to_go", None),
                                          ("entropy_coef", -1.0), ("entropy_coef", math.inf)])
def test_loss_config_rejects_bad_values_alone_and_nested(field, value):
    for build in (lambda: LossConfig(**{field: value}),
                  lambda: TrainConfig(loss={field: value})):
        with pytest.raises(ConfigError, match=field) as e:
            build()
        assert repr(value) in str(e.value)


def test_train_config_unknown_key_lists_known():
    with pytest.raises(ConfigError, match="unknown key.*'lr'.*meta_lr"):
        TrainConfig.from_dict({"lr": 0.1})
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['entropy_coef'\] in TrainConfig"):
        TrainConfig().replace(entropy_coef=1.0)
    assert TrainConfig().replace(seed=3).seed == 3


def test_a_bounds_reason_is_in_its_error_and_bounds_read_short():
    from dataclasses import dataclass

    from uavswarm.config import Settings, check_value, setting

    @dataclass(frozen=True)
    class Sizes(Settings):
        n: int = setting(1, ge=1, le=10, why="more would exhaust memory")
        h: float = setting(10.0, ge=1.0, le=1e9, why={"ge": "low", "le": "high"})
        frac: float = setting(0.5, ge=0, le=1)

    # a reason for the upper bound only: the lower one's error is as it was
    with pytest.raises(ConfigError, match=r"^n must be >= 1, got 0$"):
        Sizes(n=0)
    with pytest.raises(ConfigError, match=r"^n must be <= 10, got 11 \(more would exhaust "
                                          r"memory\)$"):
        Sizes(n=11)
    with pytest.raises(ConfigError, match=r"^h must be >= 1, got 0.5 \(low\)$"):
        Sizes(h=0.5)
    with pytest.raises(ConfigError, match=r"^h must be <= 1e\+09, got 1e\+30 \(high\)$"):
        Sizes(h=1e30)
    with pytest.raises(ConfigError, match=r"^frac must be in \[0, 1\], got 2.0$"):
        Sizes(frac=2)
    assert check_value("--n", 10, Sizes.rules("n")) == 10
    with pytest.raises(ConfigError, match=r"^--n must be <= 10"):
        check_value("--n", 11, Sizes.rules("n"))
    with pytest.raises(ConfigError, match=r"max_turn must be in \[0, 3.141592653589793\]"):
        WorldConfig(max_turn=4.0)


def test_a_nested_tables_bad_value_names_the_nested_table():
    """A bad value in ``[train.loss]`` is reported there, not as ``[train]``'s."""
    from agents.config import TrainConfig
    with pytest.raises(ConfigError, match=r"^\[train\.loss\] gae_lambda must be a finite number"):
        TrainConfig(loss={"gae_lambda": float("nan")})
    with pytest.raises(ConfigError, match=r"^unknown key\(s\) \['nope'\] in train\.loss;"):
        TrainConfig(loss={"nope": 1})

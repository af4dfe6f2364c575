"""RoundaboutConfig: the defaults of docs/design.md, validation with useful messages, immutability,
overrides."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

import roundabout_env
from roundabout_env import Action, RoundaboutConfig, RoundaboutModel
from roundabout_env.episode_rules import RESULT_TIMEOUT


def test_defaults_are_the_design_numbers():
    cfg = RoundaboutConfig()
    assert cfg.dt == 0.25
    assert cfg.v_max == 5.0
    assert cfg.actions == (
        (0.0, 0.0),
        (2.5, 0.0),
        (-2.5, 0.0),
        (-5.0, 0.0),
        (0.0, math.pi / 4),
        (0.0, -math.pi / 4),
    )
    assert cfg.n_actions == 6
    assert (cfg.czone_length, cfg.czone_width) == (5.0, 2.0)
    assert (cfg.szone_length, cfg.szone_width) == (8.0, 2.4)
    assert cfg.weights == (1000.0, 500.0, 5.0, 100.0, 50.0, 1.0)
    assert cfg.discount == 0.8
    assert cfg.horizon == 7
    assert cfg.outer_radius == cfg.island_radius + cfg.ring_width


def test_action_enum_matches_the_config_order():
    cfg = RoundaboutConfig()
    by_name = {
        "MAINTAIN": (0.0, 0.0),
        "ACCELERATE": (2.5, 0.0),
        "DECELERATE": (-2.5, 0.0),
        "HARD_BRAKE": (-5.0, 0.0),
        "TURN_LEFT": (0.0, math.pi / 4),
        "TURN_RIGHT": (0.0, -math.pi / 4),
    }
    assert [a.name for a in Action] == list(by_name)
    for action in Action:
        assert cfg.actions[action] == by_name[action.name]
    np.testing.assert_array_equal(RoundaboutModel(cfg).controls, np.array(cfg.actions))


def test_default_layout_suits_the_kinematics():
    """docs/design.md section 2: the ring must take a car turning at v_max with the paper's yaw rate."""
    cfg = RoundaboutConfig()
    turn_radius = cfg.v_max / max(abs(omega) for _, omega in cfg.actions)
    assert cfg.ring_width > cfg.czone_width
    # a car on the ring's centre line turns tighter than its radius; the turn circle fits in the ring
    assert cfg.island_radius + cfg.ring_width / 2 > turn_radius
    assert cfg.lane_width >= cfg.czone_width


# (field, bad value, text the message must contain besides the field name)
BAD_VALUES = [
    ("dt", 0.0, "(0.0, 1.0]"),
    ("dt", -0.25, "(0.0, 1.0]"),
    ("dt", float("nan"), "finite number"),
    ("dt", True, "finite number"),
    ("v_max", 0.0, "(0.0, 50.0]"),
    ("v_max", "5", "finite number"),
    ("czone_length", -5.0, "(0.0, 20.0]"),
    ("szone_length", 4.0, "[5.0, 40.0]"),  # the s-zone must contain the c-zone
    ("szone_width", 1.0, "[2.0, 20.0]"),
    ("weights", (1000.0, 500.0, 5.0, 100.0, 50.0), "six numbers"),
    ("weights", (1000.0, -500.0, 5.0, 100.0, 50.0, 1.0), "[0.0, 1000000.0]"),
    ("actions", ((0.0, 0.0),) * 5, "six (a, omega) pairs"),
    ("actions", ((0.0, 0.0),) * 5 + ((0.0, 4.0),), "[-3.14159"),
    ("horizon", 0, "[1, 8]"),
    ("horizon", 2.5, "must be an int"),
    ("discount", 1.5, "[0.0, 1.0]"),
    ("island_radius", 0.5, "[1.0, 200.0]"),
    ("ring_width", 1.0, "[2.0, 50.0]"),
    # two lanes must fit the outer circle: w <= R_o / 2
    (
        "lane_width",
        RoundaboutConfig().outer_radius / 2 + 0.5,
        f"[2.0, {RoundaboutConfig().outer_radius / 2}]",
    ),
    ("arm_length", 3.0, "[5.0, 500.0]"),
    ("route_gate_half_width", 1.0, "[2.0, 50.0]"),  # a gate spans at least the lane
    ("wrong_way_angle_deg", 45.0, "[90.0, 180.0]"),
    ("start_speed_range", (0.0, 6.0), "[0.0, 5.0]"),
    ("start_speed_range", (3.0, 1.0), "min must not exceed max"),
    ("start_distance_range", [2.0, 20.0], "(min, max) tuple"),
    ("max_steps", 0, "[1, 100000]"),
    ("deadlock_steps", -3, "[1, 100000]"),
    ("stop_speed", 6.0, "[0.0, 5.0]"),
]


@pytest.mark.parametrize(
    ("field", "value", "allowed"), BAD_VALUES, ids=[f"{f}={v!r}" for f, v, _ in BAD_VALUES]
)
def test_bad_value_raises_naming_field_and_range(field, value, allowed):
    with pytest.raises(ValueError) as caught:
        RoundaboutConfig(**{field: value})
    message = str(caught.value)
    assert f"RoundaboutConfig.{field}" in message
    assert allowed in message


def test_dependent_bounds_follow_other_fields():
    """The allowed range of a field moves with the fields it depends on."""
    # v_max bounds the start speeds: 6 m/s is fine once v_max is 8
    assert RoundaboutConfig(v_max=8.0, start_speed_range=(0.0, 6.0)).start_speed_range == (0.0, 6.0)
    # the s-zone only has to contain the c-zone
    RoundaboutConfig(czone_length=3.0, szone_length=4.0)
    with pytest.raises(ValueError, match=re.escape("allowed [6.0, 40.0]")):
        RoundaboutConfig(czone_length=6.0, szone_length=5.0)


def test_objective_must_lie_beyond_the_exit_turn():
    """The route turns onto the exit lane's centre line at x_c from the centre (an arc of
    turn_path_radius tangent to the ring's centre circle); the objective point must be beyond."""
    cfg = RoundaboutConfig()
    rho, ring_centre = cfg.turn_path_radius, cfg.island_radius + cfg.ring_width / 2
    arc_end = math.sqrt((ring_centre + rho) ** 2 - (cfg.lane_width / 2 + rho) ** 2) - cfg.outer_radius
    assert cfg.exit_reference_distance > arc_end > 1.0  # the default objective lies beyond the arc
    with pytest.raises(
        ValueError,
        match=re.escape(f"RoundaboutConfig.exit_reference_distance = {arc_end - 0.1!r}")
        + ".*"
        + re.escape(f"allowed ({arc_end},"),
    ):
        RoundaboutConfig(exit_reference_distance=arc_end - 0.1)
    assert RoundaboutConfig(exit_reference_distance=arc_end + 0.1).exit_reference_distance == arc_end + 0.1


def test_frozen():
    cfg = RoundaboutConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.dt = 0.1  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.weights = (1.0,) * 6  # type: ignore[misc]
    assert cfg.dt == 0.25


def test_replace_validates_and_copies():
    cfg = RoundaboutConfig()
    changed = cfg.replace(dt=0.1, max_steps=50)
    assert (changed.dt, changed.max_steps) == (0.1, 50)
    assert (cfg.dt, cfg.max_steps) == (0.25, 200)
    with pytest.raises(ValueError, match=r"RoundaboutConfig\.dt .*allowed \(0\.0, 1\.0\]"):
        cfg.replace(dt=2.0)
    with pytest.raises(ValueError, match="unknown RoundaboutConfig field.*'time_step'"):
        cfg.replace(time_step=0.1)
    assert cfg == RoundaboutConfig()


def test_config_hash_tracks_every_field():
    cfg = RoundaboutConfig()
    assert cfg.config_hash() == RoundaboutConfig().config_hash()
    assert cfg.replace(max_steps=199).config_hash() != cfg.config_hash()
    assert cfg.replace(weights=(1000.0, 500.0, 5.0, 100.0, 50.0, 2.0)).config_hash() != cfg.config_hash()


def test_dict_overrides_reach_the_env():
    overrides = {"max_steps": 3, "v_max": 4.0, "start_speed_range": (0.0, 4.0)}
    env = roundabout_env.parallel_env(config=overrides)
    assert env.config == RoundaboutConfig(**overrides)
    assert env.observation_space("car_0").high[4] == pytest.approx(4.0)
    env.reset(seed=1)
    for _ in range(3):
        # ACCELERATE for the whole episode: speed saturates at the overridden v_max
        _, _, terminations, truncations, infos = env.step(
            {agent: int(Action.ACCELERATE) for agent in env.agents}
        )
    assert env.agents == []  # the overridden step limit ended the episode (no car can finish in 3 steps)
    assert all(truncations.values()) and not any(terminations.values())
    assert {info["result"] for info in infos.values()} == {RESULT_TIMEOUT}
    assert np.all(env.state_array[:, 3] <= 4.0)


def test_dict_override_errors():
    with pytest.raises(ValueError, match=r"RoundaboutConfig\.dt"):
        roundabout_env.parallel_env(config={"dt": 0})
    with pytest.raises(ValueError, match="unknown RoundaboutConfig field.*'dtt'"):
        roundabout_env.parallel_env(config={"dtt": 0.1})
    with pytest.raises(TypeError, match="config must be a RoundaboutConfig, a dict of overrides or None"):
        roundabout_env.parallel_env(config="fast")

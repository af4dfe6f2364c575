"""Bad input: each rejected call raises an error naming the agent or field and what is allowed,
changes no state (compared with a twin env that never saw it), and the next good call works."""

from __future__ import annotations

import math
import re

import gymnasium
import numpy as np
import pytest
from deferred import Later, resolve

import roundabout_env
from roundabout_env import AGENTS, Action
from roundabout_env import geometry as G
from roundabout_env.dynamics import wrap_angle

ALLOWED_ACTIONS = "0..5"
GOOD = {"car_0": int(Action.ACCELERATE), "car_1": int(Action.TURN_LEFT)}


def on_arm(arm, along, lateral, heading_offset, speed=0.0):
    u, n = G.arm_axes(arm)
    x, y = along * u + lateral * n
    return [float(x), float(y), wrap_angle(arm * math.pi / 2 + heading_offset), float(speed)]


def valid_state(cfg):
    """Both cars on their entry lanes, 15 m before the ring, driving in."""
    r_o, w = cfg.outer_radius, cfg.lane_width
    return [on_arm(0, r_o + 15.0, w / 2, math.pi, 3.0), on_arm(2, r_o + 15.0, w / 2, math.pi, 2.0)]


def map_limit(cfg):
    """The largest |x| or |y| a start may have: the arms' ends."""
    return cfg.outer_radius + cfg.arm_length


VALID_ROUTES = [(0, 2), (2, 1)]


def twins(seed=5, steps=2):
    """Two parallel envs in the same state, ``steps`` steps into the same seeded episode."""
    pair = [roundabout_env.parallel_env(), roundabout_env.parallel_env()]
    for env in pair:
        env.reset(seed=seed)
        for _ in range(steps):
            env.step({agent: int(Action.MAINTAIN) for agent in env.agents})
    return pair


def assert_untouched(env, twin, assert_same, actions=None):
    """env is in the twin's state: same traffic state, agents, step count, and the next step
    gives the same result."""
    np.testing.assert_array_equal(env.state_array, twin.state_array)
    assert env.agents == twin.agents and env.step_count == twin.step_count
    actions = {agent: GOOD[agent] for agent in twin.agents} if actions is None else actions
    assert_same(env.step(actions), twin.step(actions))


def assert_message(error, *fragments):
    message = str(error.value)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"


# -- actions -------------------------------------------------------------------------------------

BAD_ACTIONS = [
    (7, ValueError),
    (-1, ValueError),
    (6, ValueError),
    (2.5, TypeError),
    (1.0, TypeError),
    (None, TypeError),
    ("a", TypeError),
    ("1", TypeError),
    (True, TypeError),
    (np.float64(2.0), TypeError),
    (np.array([1, 2]), TypeError),
]


@pytest.mark.parametrize("agent", AGENTS)
@pytest.mark.parametrize(("action", "error"), BAD_ACTIONS, ids=[repr(a) for a, _ in BAD_ACTIONS])
def test_bad_action(agent, action, error, assert_same):
    env, twin = twins()
    actions = dict(GOOD, **{agent: action})
    with pytest.raises(error) as caught:
        env.step(actions)
    assert_message(caught, agent, ALLOWED_ACTIONS, "MAINTAIN")
    if not isinstance(action, np.ndarray):
        assert repr(action) in str(caught.value)
    assert_untouched(env, twin, assert_same)


@pytest.mark.parametrize(
    "action",
    [np.int64(1), np.int32(1), np.array(1), np.array([1]), int(Action.ACCELERATE), Action.ACCELERATE],
)
def test_integer_like_actions_are_accepted(action, assert_same):
    env, twin = twins()
    assert_same(
        env.step({"car_0": action, "car_1": GOOD["car_1"]}), twin.step({"car_0": 1, "car_1": GOOD["car_1"]})
    )


def test_missing_agent_key(assert_same):
    env, twin = twins()
    with pytest.raises(ValueError) as caught:
        env.step({"car_0": 0})
    assert_message(caught, "missing action", "car_1", "env.agents")
    assert_untouched(env, twin, assert_same)


def test_unknown_agent_key(assert_same):
    env, twin = twins()
    with pytest.raises(ValueError) as caught:
        env.step(dict(GOOD, car_2=0))
    assert_message(caught, "'car_2'", "car_0", "car_1")
    assert_untouched(env, twin, assert_same)


def test_actions_not_a_dict(assert_same):
    env, twin = twins()
    with pytest.raises(TypeError) as caught:
        env.step([0, 0])
    assert_message(caught, "dict", "car_0", "car_1")
    assert_untouched(env, twin, assert_same)


def test_action_for_a_finished_agent_is_ignored(cfg, assert_same):
    """car_0 reaches its objective in the first step; an action for it afterwards is ignored, as
    PettingZoo's converted envs ignore them (its value is not even checked)."""
    goal = on_arm(
        1, cfg.outer_radius + cfg.exit_reference_distance - 0.5, -cfg.lane_width / 2, 0.0, cfg.v_max
    )
    options = {"initial_state": [goal, valid_state(cfg)[1]], "routes": [(0, 1), (2, 1)]}
    env, twin = roundabout_env.parallel_env(), roundabout_env.parallel_env()
    for e in (env, twin):
        e.reset(seed=0, options=options)
        e.step({"car_0": 0, "car_1": 0})
    assert env.agents == ["car_1"] and env.results["car_0"] == "objective"
    assert_same(env.step({"car_0": 5, "car_1": 0}), twin.step({"car_1": 0}))
    assert_same(env.step({"car_0": "junk", "car_1": 3}), twin.step({"car_1": 3}))
    with pytest.raises(ValueError) as caught:  # a name that was never an agent is still an error
        env.step({"car_1": 0, "car_9": 0})
    assert_message(caught, "'car_9'", "car_0", "car_1")
    assert_untouched(env, twin, assert_same, actions={"car_1": 0})


def test_step_before_reset():
    env = roundabout_env.parallel_env()
    with pytest.raises(RuntimeError, match=re.escape("reset()")):
        env.step(GOOD)
    assert env.agents == []
    # a rejected reset does not half-reset the env either
    with pytest.raises(ValueError):
        env.reset(options={"scenario": "nope"})
    with pytest.raises(RuntimeError, match=re.escape("reset()")):
        env.step(GOOD)
    observations, infos = env.reset(seed=1)
    assert set(observations) == set(AGENTS)
    env.step(GOOD)


def test_step_after_the_episode_ended(assert_same):
    env, twin = (
        roundabout_env.parallel_env(config={"max_steps": 2}),
        roundabout_env.parallel_env(config={"max_steps": 2}),
    )
    for e in (env, twin):
        e.reset(seed=3)
        while e.agents:
            e.step({agent: int(Action.MAINTAIN) for agent in e.agents})
    # as PettingZoo's converted envs: nothing acts, five empty dicts (actions of finished cars ignored)
    assert env.step({}) == ({}, {}, {}, {}, {})
    assert env.step(GOOD) == ({}, {}, {}, {}, {})
    with pytest.raises(ValueError, match="'car_7'"):
        env.step({"car_7": 0})
    np.testing.assert_array_equal(env.state_array, twin.state_array)
    assert env.outcome == twin.outcome is not None
    assert_same(env.reset(seed=8), twin.reset(seed=8))
    assert_same(env.step(GOOD), twin.step(GOOD))


# -- reset options ---------------------------------------------------------------------------------


def _state(cfg, car, index, value):
    state = [list(p) for p in valid_state(cfg)]
    state[car][index] = value
    return state


BAD_OPTIONS = [
    ({"scenario": "fig4"}, ValueError, ["'fig4'", "fig3", "random"]),
    ({"scenario": ["fig3"]}, ValueError, ["scenario", "fig3", "random"]),
    ({"scenario": None}, ValueError, ["scenario", "fig3", "random"]),
    (
        Later(lambda cfg: {"initial_state": valid_state(cfg)[:1], "routes": VALID_ROUTES}),
        ValueError,
        ["initial_state", "(2, 4)", "(1, 4)"],
    ),
    (
        Later(lambda cfg: {"initial_state": [p[:3] for p in valid_state(cfg)], "routes": VALID_ROUTES}),
        ValueError,
        ["initial_state", "(2, 4)", "(2, 3)"],
    ),
    (
        {"initial_state": [[0, 0, 0, 0], [1, 2, 3]], "routes": VALID_ROUTES},
        ValueError,
        ["initial_state", "(2, 4)"],
    ),
    ({"initial_state": "abc", "routes": VALID_ROUTES}, ValueError, ["initial_state", "(2, 4)"]),
    (
        Later(lambda cfg: {"initial_state": _state(cfg, 0, 0, float("nan")), "routes": VALID_ROUTES}),
        ValueError,
        ["initial_state", "finite"],
    ),
    (
        Later(lambda cfg: {"initial_state": _state(cfg, 1, 2, float("inf")), "routes": VALID_ROUTES}),
        ValueError,
        ["initial_state", "finite"],
    ),
    (
        Later(lambda cfg: {"initial_state": _state(cfg, 0, 0, map_limit(cfg) + 1.0), "routes": VALID_ROUTES}),
        ValueError,
        ["initial_state[0]", "outside the map", Later(lambda cfg: f"<= {map_limit(cfg)}")],
    ),
    (
        Later(
            lambda cfg: {"initial_state": _state(cfg, 1, 1, -map_limit(cfg) - 1.0), "routes": VALID_ROUTES}
        ),
        ValueError,
        ["initial_state[1]", "outside the map", Later(lambda cfg: f"<= {map_limit(cfg)}")],
    ),
    (
        Later(lambda cfg: {"initial_state": _state(cfg, 1, 3, -0.5), "routes": VALID_ROUTES}),
        ValueError,
        ["initial_state[1]", "speed", Later(lambda cfg: f"[0, {cfg.v_max}]")],
    ),
    (
        Later(lambda cfg: {"initial_state": _state(cfg, 0, 3, cfg.v_max + 0.1), "routes": VALID_ROUTES}),
        ValueError,
        ["initial_state[0]", "speed", Later(lambda cfg: f"[0, {cfg.v_max}]")],
    ),
    (
        Later(lambda cfg: {"initial_state": valid_state(cfg), "routes": [(0, 0), (2, 1)]}),
        ValueError,
        ["routes[0]", "differ"],
    ),
    (
        Later(lambda cfg: {"initial_state": valid_state(cfg), "routes": [(0, 2), (3, 3)]}),
        ValueError,
        ["routes[1]", "differ"],
    ),
    (
        Later(lambda cfg: {"initial_state": valid_state(cfg), "routes": [(0, 4), (2, 1)]}),
        ValueError,
        ["routes[0]", "0..3"],
    ),
    (
        Later(lambda cfg: {"initial_state": valid_state(cfg), "routes": [(0, 2), (-1, 1)]}),
        ValueError,
        ["routes[1]", "0..3"],
    ),
    (
        Later(lambda cfg: {"initial_state": valid_state(cfg), "routes": [(0, 1.5), (2, 1)]}),
        ValueError,
        ["routes[0]", "0..3"],
    ),
    (
        Later(lambda cfg: {"initial_state": valid_state(cfg), "routes": [(True, 2), (2, 1)]}),
        ValueError,
        ["routes[0]", "0..3"],
    ),
    (
        Later(lambda cfg: {"initial_state": valid_state(cfg), "routes": [(0, 2)]}),
        ValueError,
        ["routes", "two"],
    ),
    (
        Later(lambda cfg: {"initial_state": valid_state(cfg), "routes": [(0, 2, 1), (2, 1)]}),
        ValueError,
        ["routes[0]", "(entry_arm, exit_arm)"],
    ),
    ({"routes": VALID_ROUTES}, ValueError, ["routes", "initial_state"]),
    (
        Later(lambda cfg: {"scenario": "fig3", "initial_state": valid_state(cfg)}),
        ValueError,
        ["scenario", "initial_state"],
    ),
    ([("scenario", "fig3")], TypeError, ["options", "dict"]),
]


@pytest.mark.parametrize(
    ("options", "error", "fragments"), BAD_OPTIONS, ids=[str(i) for i in range(len(BAD_OPTIONS))]
)
def test_bad_reset_options(options, error, fragments, cfg, assert_same):
    options, fragments = resolve(options, cfg), [resolve(fragment, cfg) for fragment in fragments]
    env, twin = twins()
    for seed in (None, 11):
        with pytest.raises(error) as caught:
            env.reset(seed=seed, options=options)
        assert_message(caught, *fragments)
    assert_untouched(env, twin, assert_same)
    # the generator was not touched: the next unseeded episodes are the twin's
    assert_same(env.reset(), twin.reset())
    assert_same(env.step(GOOD), twin.step(GOOD))
    # and a good hand placement works
    _, infos = env.reset(options={"initial_state": valid_state(cfg), "routes": VALID_ROUTES})
    np.testing.assert_allclose(env.state_array, valid_state(cfg))
    assert infos["car_0"]["exit_arm"][1] == VALID_ROUTES[1][1]


def test_unknown_option_keys_only_warn():
    """PettingZoo's own API test resets with options={"options": 1}: unknown keys only warn."""
    env, twin = roundabout_env.parallel_env(), roundabout_env.parallel_env()
    with pytest.warns(UserWarning, match="ignoring unknown reset option"):
        observations, _ = env.reset(seed=2, options={"options": 1})
    np.testing.assert_array_equal(observations["car_0"], twin.reset(seed=2)[0]["car_0"])


# -- the Gymnasium view ----------------------------------------------------------------------------


def make_gym():
    from agents.policy import RandomPolicy

    return gymnasium.make("roundabout_env/Roundabout-v0", opponent=RandomPolicy())


def gym_twins(seed=4, steps=2):
    pair = [make_gym(), make_gym()]
    for env in pair:
        env.reset(seed=seed)
        for _ in range(steps):
            env.step(int(Action.MAINTAIN))
    return pair


def test_gym_step_before_reset():
    env = make_gym()
    with pytest.raises(gymnasium.error.ResetNeeded):  # Gymnasium's own order-enforcing wrapper
        env.step(0)
    with pytest.raises(RuntimeError, match=re.escape("reset()")):  # the env itself
        env.unwrapped.step(0)
    env.reset(seed=0)
    env.step(0)


@pytest.mark.parametrize(("action", "error"), BAD_ACTIONS, ids=[repr(a) for a, _ in BAD_ACTIONS])
def test_gym_bad_action(action, error, assert_same):
    env, twin = gym_twins()
    with pytest.raises(error) as caught:
        env.step(action)
    assert_message(caught, "car_0", ALLOWED_ACTIONS)
    # neither the env nor the opponent's generator moved
    np.testing.assert_array_equal(env.unwrapped.parallel.state_array, twin.unwrapped.parallel.state_array)
    for _ in range(3):
        assert_same(env.step(1), twin.step(1))


@pytest.mark.parametrize(
    ("options", "error", "fragments"),
    BAD_OPTIONS[:1] + BAD_OPTIONS[3:4] + BAD_OPTIONS[11:12] + BAD_OPTIONS[-1:],
)
def test_gym_bad_reset_options(options, error, fragments, cfg, assert_same):
    options, fragments = resolve(options, cfg), [resolve(fragment, cfg) for fragment in fragments]
    env, twin = gym_twins()
    for seed in (None, 9):
        with pytest.raises(error) as caught:
            env.reset(seed=seed, options=options)
        assert_message(caught, *fragments)
    assert_same(env.step(1), twin.step(1))  # the episode goes on as if nothing happened
    assert_same(env.reset(), twin.reset())  # and the env's generator is where it was
    assert_same(env.step(1), twin.step(1))


def test_gym_step_after_the_episode_ended(cfg):
    env = make_gym()
    env.reset(seed=0, options={"initial_state": valid_state(cfg), "routes": VALID_ROUTES})
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(int(Action.HARD_BRAKE))
        done = terminated or truncated
    with pytest.raises(RuntimeError, match=re.escape("reset()")):
        env.step(0)
    env.reset(seed=1)
    env.step(0)


def test_gym_bad_construction():
    with pytest.raises(ValueError, match=r"RoundaboutConfig\.dt"):
        gymnasium.make(
            "roundabout_env/Roundabout-v0", opponent=make_gym().unwrapped.opponent, config={"dt": -1.0}
        )
    with pytest.raises(TypeError, match=re.escape("reset(agent, config, seed=None)")):
        gymnasium.make("roundabout_env/Roundabout-v0", opponent=42)
    with pytest.raises(ValueError, match="render_mode"):
        roundabout_env.parallel_env(render_mode="ascii")

"""Level-k drivers, the exact tree search and the adaptive controller (issue 3)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import roundabout_env
from agents import AdaptivePolicy, LevelKPolicy, make_policy, policy_names, run_episode
from agents.drivers.adaptive import nearest_type
from agents.drivers.level_k import GameSnapshot
from agents.drivers.tree_search import CarProblem, best_response, expand_tree, leaf_sequence, search_model
from roundabout_env import Action
from roundabout_env.dynamics import step_pose
from roundabout_env.features import own_features, own_reward, pair_features, pair_reward
from roundabout_env.model import shared_model
from roundabout_env.routes import advance_route


@pytest.fixture(scope="module")
def env():
    return roundabout_env.parallel_env()


def brute_force_best(model, pose, route, route_index, exit_arm, other_trajectory, horizon):
    """Plain loops over every action sequence: rolls each one out step by step."""
    cfg = model.config
    best_sequence, best_value = None, -math.inf
    for sequence in itertools.product(range(cfg.n_actions), repeat=horizon):
        x, y, heading, speed = pose
        index = route_index
        total, weight = 0.0, 1.0
        for depth, action in enumerate(sequence):
            accel, yaw_rate = model.controls[action]
            x, y, heading, speed = step_pose(x, y, heading, speed, accel, yaw_rate, cfg.dt, cfg.v_max)
            index = advance_route(x, y, route, index)
            reward = own_reward(
                *own_features(x, y, heading, speed, route, index, exit_arm, model.table, model.zones),
                model.weights,
            )
            if other_trajectory is not None:
                ox, oy, oheading = other_trajectory[depth, :3]
                reward += pair_reward(
                    *pair_features(x, y, heading, ox, oy, oheading, model.zones), model.weights
                )
            total += weight * reward
            weight *= cfg.discount
        if total > best_value:  # strict: the first (smallest) sequence wins ties
            best_sequence, best_value = sequence, total
    return best_sequence, best_value


def random_road_pose(rng, model):
    """A pose near the ring, on the road's scale (it may be off the road: features show it)."""
    radius = rng.uniform(model.config.island_radius, model.road.lane_start + 6.0)
    angle = rng.uniform(-math.pi, math.pi)
    return np.array(
        [
            radius * math.cos(angle),
            radius * math.sin(angle),
            rng.uniform(-math.pi, math.pi),
            rng.uniform(0, 5),
        ]
    )


@pytest.mark.parametrize("horizon", [2, 3])
def test_tree_search_equals_brute_force_on_random_states(horizon):
    model = shared_model(roundabout_env.RoundaboutConfig(horizon=horizon))
    cfg = model.config
    rng = np.random.default_rng(horizon)
    for _ in range(25):
        pose = random_road_pose(rng, model)
        entry = int(rng.integers(4))
        exit_arm = (entry + int(rng.integers(1, 4))) % 4
        route = model.route(entry, exit_arm)
        route_index = int(rng.integers(len(route)))
        other = None
        if rng.random() < 0.8:  # another car somewhere near, moving along a random straight line
            start = pose[:2] + rng.normal(0, 4, size=2)
            heading = rng.uniform(-math.pi, math.pi)
            steps = np.arange(1, horizon + 1)[:, None] * rng.uniform(0, 1.25)
            other = np.column_stack(
                [start + steps * [math.cos(heading), math.sin(heading)], np.full(horizon, heading)]
            )
        searched = search_model(model)
        poses, own = expand_tree(searched, CarProblem(pose, route, route_index, exit_arm, entry))
        trajectory = other if other is not None else np.zeros((horizon, 3))
        leaf, value = best_response(searched, poses, own, trajectory, other is not None)
        expected_sequence, expected_value = brute_force_best(
            model, pose, route, route_index, exit_arm, other, horizon
        )
        assert leaf_sequence(leaf, cfg.n_actions, horizon) == expected_sequence
        assert value == pytest.approx(expected_value, abs=1e-9)


def test_tree_evaluates_each_node_once():
    model = shared_model(roundabout_env.RoundaboutConfig(horizon=4))
    cfg = model.config
    route = model.route(3, 1)
    poses, own = expand_tree(
        search_model(model), CarProblem(np.array([2.0, -25.0, math.pi / 2, 3.0]), route, 0, 1, 3)
    )
    assert poses.shape == (6 + 36 + 216 + 1296, 4)
    # The node of sequence (accelerate, accelerate) is the child 1 of node 1 of depth 1.
    x, y, heading, speed = step_pose(2.0, -25.0, math.pi / 2, 3.0, 2.5, 0.0, cfg.dt, cfg.v_max)
    expected = step_pose(x, y, heading, speed, 2.5, 0.0, cfg.dt, cfg.v_max)
    np.testing.assert_allclose(poses[6 + 1 * 6 + 1], expected)


# A hand-built crossing: car_0 comes up the south entry lane at 5 m/s, car_1 circulates
# counter-clockwise towards car_0's merge point (it will pass in front of car_0).
_RING_Y = -math.sqrt(12.25**2 - 2.0**2)  # on the ring's centre circle, just before the south point
CROSSING = {
    "initial_state": [
        [2.0, -18.0, math.pi / 2, 5.0],
        [-2.0, _RING_Y, math.atan2(_RING_Y, -2.0) + math.pi / 2, 5.0],
    ],
    "routes": [(3, 1), (2, 0)],
}
SLOWING = {Action.DECELERATE, Action.HARD_BRAKE}


def first_action(env, name, options, agent="car_0"):
    observations, infos = env.reset(seed=0, options=options)
    policy = make_policy(name)
    policy.reset(agent, env.config)
    return Action(policy.act(observations[agent], infos[agent]))


def test_level0_does_not_slow_for_a_crossing_car(env):
    moving = first_action(env, "level0", CROSSING)
    assert moving not in SLOWING
    # level-0 holds the other car still, so its speed cannot change level-0's choice
    stopped = {
        **CROSSING,
        "initial_state": [CROSSING["initial_state"][0], CROSSING["initial_state"][1][:3] + [0.0]],
    }
    assert first_action(env, "level0", stopped) == moving


def test_level1_yields_to_a_car_heading_for_the_same_conflict_point(env):
    assert first_action(env, "level1", CROSSING) in SLOWING


def test_level2_goes_first_against_level1_whichever_car_it_drives(env):
    from roundabout_env.scenarios import entry_pose

    # car_0 comes from the south, 12 m out at 5 m/s; car_1 from the east, 25 m out at 3.5 m/s:
    # they meet where car_1 enters the ring (found by benchmarks/scenario_search.py --contrast level2-first).
    options = {
        "initial_state": [
            list(entry_pose(env.config, 3, 12.0, 5.0)),
            list(entry_pose(env.config, 0, 25.0, 3.5)),
        ],
        "routes": [(3, 1), (0, 2)],
    }
    for aggressive in ("car_0", "car_1"):
        names = {agent: ("level2" if agent == aggressive else "level1") for agent in ("car_0", "car_1")}
        result = run_episode(
            env, {agent: make_policy(name) for agent, name in names.items()}, seed=0, scenario=options
        )
        assert result.outcome == "success"
        yielding = "car_1" if aggressive == "car_0" else "car_0"
        assert result.finish_step[aggressive] < result.finish_step[yielding]


def test_level_k_recursion_matches_its_definition(env):
    observations, infos = env.reset(seed=3)
    game = GameSnapshot(shared_model(env.config), infos["car_0"])
    # level-2 of car_0 is the best response to car_1's level-1 sequence, which is its best
    # response to car_0's level-0 sequence, which holds car_1 still.
    level0 = game.best_response(0, game.stationary_trajectory(1))[0]
    level1_other = game.best_response(1, game.trajectory(0, level0))[0]
    level2 = game.best_response(0, game.trajectory(1, level1_other))[0]
    assert game.level_leaf(0, 0) == level0
    assert game.level_leaf(1, 1) == level1_other
    assert game.level_leaf(0, 2) == level2


def fig3(env, opponent):
    return run_episode(
        env, {"car_0": make_policy("adaptive"), "car_1": make_policy(opponent)}, seed=0, scenario="fig3"
    )


def test_fig3_adaptive_passes_first_against_type1_and_yields_to_type2(env):
    against_type1 = fig3(env, "level1")
    against_type2 = fig3(env, "level2")
    for result in (against_type1, against_type2):
        assert result.outcome == "success"
    assert against_type1.finish_step["car_0"] < against_type1.finish_step["car_1"]
    assert against_type2.finish_step["car_0"] > against_type2.finish_step["car_1"]


def test_fig3_beliefs_identify_the_opponent_type(env):
    against_type1 = fig3(env, "level1").beliefs["car_0"]
    against_type2 = fig3(env, "level2").beliefs["car_0"]
    assert against_type1[0] == against_type2[0] == 0.5
    assert min(against_type1) < 0.5
    assert against_type1[-1] < 0.5
    assert against_type2[-1] >= 0.5
    assert all(0.0 <= p <= 1.0 for p in against_type1 + against_type2)


def test_belief_update_rule():
    controls = np.array(roundabout_env.RoundaboutConfig().actions)
    assert nearest_type(Action.ACCELERATE, Action.ACCELERATE, Action.HARD_BRAKE, controls) == 1
    assert (
        nearest_type(Action.DECELERATE, Action.MAINTAIN, Action.HARD_BRAKE, controls) is None
    )  # 2.5 from both
    assert nearest_type(Action.HARD_BRAKE, Action.MAINTAIN, Action.DECELERATE, controls) == 2


@pytest.mark.parametrize("name", ["random", "level0", "level1", "level2", "mixed", "adaptive"])
def test_same_seed_same_episode_for_every_policy(env, name):
    runs = [
        run_episode(env, {"car_0": make_policy(name), "car_1": make_policy("mixed")}, seed=11)
        for _ in range(2)
    ]
    np.testing.assert_array_equal(runs[0].trajectory, runs[1].trajectory)
    assert runs[0].actions == runs[1].actions
    assert runs[0].beliefs == runs[1].beliefs
    assert runs[0].outcome == runs[1].outcome


def test_mixed_opponent_type_comes_from_the_seed(env):
    types = []
    for seed in range(40):
        policy = make_policy("mixed")
        policy.reset("car_1", env.config, seed=seed)
        again = make_policy("mixed")
        again.reset("car_1", env.config, seed=seed)
        assert policy.k == again.k
        types.append(policy.k)
    assert set(types) == {1, 2}


def test_gym_default_opponent_is_the_mixed_level_k_driver():
    import gymnasium

    env = gymnasium.make("roundabout_env/Roundabout-v0")
    assert env.unwrapped.opponent.name == "mixed"
    env.reset(seed=0)
    assert env.unwrapped.opponent.k in (1, 2)


def test_make_policy_names_and_errors():
    assert {"random", "level0", "level1", "level2", "level-k", "adaptive", "mixed"} <= set(policy_names())
    assert make_policy("level-k", k=3).k == 3
    assert make_policy("level5").k == 5
    with pytest.raises(ValueError, match="known policies"):
        make_policy("level-z")
    with pytest.raises(ValueError, match="k >= 0"):
        make_policy("level-k", k=-1)
    with pytest.raises(ValueError, match="beta"):
        AdaptivePolicy(beta=1.5)


@pytest.mark.parametrize("name", ["level1", "adaptive", "random"])
def test_bad_observations_are_rejected(env, name):
    observations, infos = env.reset(seed=0)
    policy = make_policy(name)
    policy.reset("car_0", env.config, seed=0)
    with pytest.raises(ValueError, match="shape"):
        policy.act(observations["car_0"][:10], infos["car_0"])
    bad = observations["car_0"].copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        policy.act(bad, infos["car_0"])
    # the policy still works after the rejected calls
    assert 0 <= policy.act(observations["car_0"], infos["car_0"]) < 6


def test_unknown_agent_for_a_policy():
    with pytest.raises(ValueError, match="unknown agent"):
        LevelKPolicy(1).reset("car_7", roundabout_env.RoundaboutConfig())

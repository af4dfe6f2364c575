"""The traffic core (roundabout_env/core.py) and the N-car env built on it: φ1/φ4 over all pairs
against shapely, the transition against eq. (1), N-car encounters, observations, end rules,
the Gymnasium view, the renderer, and the errors for bad N-car input."""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pytest
from shapely.geometry import Polygon

import roundabout_env
from roundabout_env import (
    OUTCOMES,
    RESULT_NAMES,
    Action,
    Feature,
    RoundaboutConfig,
    RoundaboutModel,
    agent_names,
    core,
)
from roundabout_env.dynamics import step_pose
from roundabout_env.features import car_features
from roundabout_env.geometry import arm_axes, box_corners
from roundabout_env.observations import OBS_SIZE, SLOT_SIZE, observation_size
from roundabout_env.routes import advance_route
from roundabout_env.scenarios import _meeting_point, _travel_time, queue_gap, random_scenario
from roundabout_env.seeds import encounter_seeds

CFG = RoundaboutConfig()
MODEL = RoundaboutModel(CFG)
HL, HW, SHL, SHW = (float(z) for z in MODEL.zones)
R_O, W = CFG.outer_radius, CFG.lane_width
RING_MID = CFG.island_radius + CFG.ring_width / 2
MAINTAIN, ACCELERATE, HARD_BRAKE = int(Action.MAINTAIN), int(Action.ACCELERATE), int(Action.HARD_BRAKE)


@pytest.fixture(autouse=True)
def _quiet_unknown_option_warning():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*ignoring unknown reset option.*")
        yield


def ring(angle, speed=0.0, radius=RING_MID):
    """On the ring at polar ``angle`` [rad], heading counter-clockwise."""
    return [radius * math.cos(angle), radius * math.sin(angle), angle + math.pi / 2, float(speed)]


def entry(arm, distance, speed=0.0):
    u, n = arm_axes(arm)
    x, y = (R_O + distance) * u + n * W / 2
    return [float(x), float(y), math.atan2(-u[1], -u[0]), float(speed)]


def exit_lane(arm, distance, speed=0.0):
    u, n = arm_axes(arm)
    x, y = (R_O + distance) * u - n * W / 2
    return [float(x), float(y), math.atan2(u[1], u[0]), float(speed)]


def reset(n_cars, cars, routes, allow_invalid_start=False, **config):
    env = roundabout_env.parallel_env(config={"n_cars": n_cars, **config})
    options = {"initial_state": cars, "routes": routes, "allow_invalid_start": allow_invalid_start}
    observations, infos = env.reset(seed=0, options=options)
    return env, observations, infos


def traffic_of(poses, routes=((0, 2), (1, 3), (2, 0)), active=None):
    traffic = core.start_traffic(MODEL, poses, routes)
    if active is not None:
        traffic = traffic._replace(active=np.asarray(active, dtype=bool))
    return traffic


# -- φ1 and φ4 over all pairs, against shapely ----------------------------------------------------


def _shapely_pair_flags(poses, active, half_len, half_wid):
    """For each active car: does its zone share area with the zone of any other active car?"""
    zones = [Polygon(box_corners(x, y, h, half_len, half_wid)) for x, y, h, _ in poses]
    flags = []
    for i, zone in enumerate(zones):
        hit = any(
            j != i and active[j] and zone.intersection(other).area > 1e-9 for j, other in enumerate(zones)
        )
        flags.append(bool(active[i] and hit))
    return flags


def _three_car_states(count, seed=5):
    """Three cars around a point of the ring, a few metres apart at random headings, at rest."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        centre = ring(rng.uniform(-math.pi, math.pi))
        poses = []
        for _ in range(3):
            x = centre[0] + rng.uniform(-5.0, 5.0)
            y = centre[1] + rng.uniform(-5.0, 5.0)
            poses.append([x, y, rng.uniform(-math.pi, math.pi), 0.0])
        yield np.array(poses), rng.random(3) < 0.8


def test_three_car_collision_and_safety_equal_shapely_on_hand_placed_states():
    """φ1 (c-zones) and φ4 (s-zones) of each of three cars at rest: −1 exactly when its zone
    overlaps that of any other car on the road, as shapely computes it; cars off the road count
    for nobody. The core's transition and the env agree."""
    patterns = set()
    for poses, active in _three_car_states(300):
        traffic = traffic_of(poses, active=active)
        actions = np.where(active, MAINTAIN, core.NO_ACTION).astype(np.int64)
        after, phi, events = core.step(traffic, actions, MODEL)
        np.testing.assert_array_equal(after.poses, traffic.poses)  # at rest, MAINTAIN: nobody moves
        collision = _shapely_pair_flags(poses, active, HL, HW)
        safety = _shapely_pair_flags(poses, active, SHL, SHW)
        assert (phi[:, Feature.COLLISION] == -1.0).tolist() == collision
        assert (phi[:, Feature.SAFETY] == -1.0).tolist() == safety
        assert set(phi[:, Feature.COLLISION]) <= {0.0, -1.0} and set(phi[:, Feature.SAFETY]) <= {0.0, -1.0}
        assert [e == core.EVENT_COLLISION for e in events] == collision
        assert not phi[~active].any()
        patterns.add((sum(collision), sum(safety)))
    # the sample covers no overlap, one pair and all three cars, for both zones
    assert {(0, 0), (0, 2), (2, 2), (2, 3), (3, 3)} <= patterns


def test_the_env_reports_the_same_pair_features_for_three_cars():
    for poses, _ in _three_car_states(40, seed=8):
        routes = [(0, 2), (1, 3), (2, 0)]
        env, _, _ = reset(3, poses.tolist(), routes, allow_invalid_start=True)
        _, _, _, _, infos = env.step(dict.fromkeys(env.agents, MAINTAIN))
        collision = _shapely_pair_flags(poses, [True] * 3, HL, HW)
        safety = _shapely_pair_flags(poses, [True] * 3, SHL, SHW)
        for k, agent in enumerate(agent_names(3)):
            assert (infos[agent]["features"][Feature.COLLISION] == -1.0) == collision[k]
            assert (infos[agent]["features"][Feature.SAFETY] == -1.0) == safety[k]
            assert (RESULT_NAMES[infos[agent]["result"]] == "collision") == collision[k]


# -- the transition: eq. (1) and route progress for every active car, nothing else ---------------


def test_transition_is_eq1_and_route_progress_per_active_car_and_leaves_its_inputs_alone():
    rng = np.random.default_rng(3)
    routes = ((0, 2), (1, 3), (2, 0), (3, 1), (0, 3))
    for _ in range(50):
        poses = np.array([ring(rng.uniform(-math.pi, math.pi), rng.uniform(0, 5)) for _ in routes])
        traffic = traffic_of(poses, routes, active=rng.random(len(routes)) < 0.7)
        before = {name: np.array(value, copy=True) for name, value in traffic._asdict().items()}
        actions = np.where(traffic.active, rng.integers(0, 6, len(routes)), core.NO_ACTION)
        after, phi, _ = core.step(traffic, actions.astype(np.int64), MODEL)
        for name, value in traffic._asdict().items():
            np.testing.assert_array_equal(value, before[name], err_msg=name)
        for k in range(len(routes)):
            if not traffic.active[k]:
                np.testing.assert_array_equal(after.poses[k], poses[k])
                assert after.route_index[k] == traffic.route_index[k] and not phi[k].any()
                continue
            a, omega = MODEL.controls[actions[k]]
            expected = step_pose(*poses[k], a, omega, CFG.dt, CFG.v_max)
            assert tuple(after.poses[k]) == expected
            route = traffic.route(k)
            assert after.route_index[k] == advance_route(
                expected[0], expected[1], route, traffic.route_index[k]
            )
            assert phi[k, Feature.SPEED] == expected[3]


def test_with_two_cars_the_transition_gives_car_features():
    """N = 2: Φ of each car is :func:`car_features` against the other's new pose, bit for bit."""
    rng = np.random.default_rng(11)
    routes = ((1, 3), (2, 1))
    for _ in range(200):
        centre = ring(rng.uniform(-math.pi, math.pi), rng.uniform(0, 5))
        poses = np.array([centre, [centre[0] + rng.normal(0, 3), centre[1] + rng.normal(0, 3), 0.3, 2.0]])
        poses[1, 2] = rng.uniform(-math.pi, math.pi)
        traffic = traffic_of(poses, routes, active=[True, rng.random() < 0.7])
        actions = np.array([rng.integers(6), rng.integers(6) if traffic.active[1] else -1], dtype=np.int64)
        after, phi, _ = core.step(traffic, actions, MODEL)
        for k, j in ((0, 1), (1, 0)):
            if traffic.active[k]:
                expected = car_features(
                    after.poses[k],
                    traffic.route(k),
                    after.route_index[k],
                    traffic.exit_arm[k],
                    after.poses[j],
                    bool(traffic.active[j]),
                    MODEL.table,
                    MODEL.zones,
                )
                np.testing.assert_array_equal(phi[k], expected)


# -- n_cars in the config -----------------------------------------------------------------------


@pytest.mark.parametrize("bad", [0, 33, -1, 2.5, True, "3", None])
def test_a_bad_n_cars_is_refused_naming_field_value_and_range(bad):
    with pytest.raises(ValueError, match=r"RoundaboutConfig\.n_cars") as caught:
        RoundaboutConfig(n_cars=bad)
    assert repr(bad) in str(caught.value)
    if isinstance(bad, int) and not isinstance(bad, bool):
        assert "[1, 32]" in str(caught.value)
    with pytest.raises(ValueError, match=r"n_cars"):
        roundabout_env.parallel_env(config={"n_cars": bad})
    with pytest.raises(ValueError, match=r"n_cars"):
        gymnasium.make(roundabout_env.ENV_ID, config={"n_cars": bad})


def test_an_encounter_of_more_than_eight_cars_is_refused_naming_the_range_and_continuous_traffic():
    assert RoundaboutConfig(n_cars=9).n_cars == 9  # the traffic arrays may have up to 32 rows
    for make in (
        lambda: roundabout_env.parallel_env(config={"n_cars": 9}),
        lambda: gymnasium.make(roundabout_env.ENV_ID, config={"n_cars": 9}),
        lambda: gymnasium.make_vec(roundabout_env.ENV_ID, num_envs=2, config={"n_cars": 9}),
    ):
        with pytest.raises(ValueError, match=r"n_cars = 9: an encounter has n_cars in \[1, 8\].*continuous"):
            make()


def test_the_default_config_hash_is_unchanged_and_n_cars_enters_it_otherwise():
    assert RoundaboutConfig().config_hash() == "e97538cb34351502"  # the hash before n_cars existed
    assert RoundaboutConfig(n_cars=2).config_hash() == "e97538cb34351502"
    assert RoundaboutConfig(horizon=4).config_hash() == "22540a0cd1a0d760"
    hashes = {RoundaboutConfig(n_cars=n).config_hash() for n in range(1, 9)}
    assert len(hashes) == 8
    assert RoundaboutConfig(n_cars=3).to_dict()["n_cars"] == 3
    assert RoundaboutConfig().replace(**RoundaboutConfig(n_cars=5).to_dict()) == RoundaboutConfig(n_cars=5)


@pytest.mark.parametrize("n_cars", [1, 3, 4, 8])
def test_agents_spaces_and_observation_sizes_follow_n_cars(n_cars):
    env = roundabout_env.parallel_env(config={"n_cars": n_cars})
    observations, infos = env.reset(seed=1)
    assert env.possible_agents == env.agents == [f"car_{k}" for k in range(n_cars)]
    size = observation_size(n_cars)
    assert size == (25 if n_cars <= 2 else 25 + 14 * (n_cars - 2))
    for agent in env.agents:
        assert env.observation_space(agent).shape == (size,)
        assert observations[agent].shape == (size,) and env.observation_space(agent).contains(
            observations[agent]
        )
        assert infos[agent]["state"].shape == (n_cars, 4) and infos[agent]["active"].shape == (n_cars,)
        assert infos[agent]["exit_arm"].shape == infos[agent]["route_index"].shape == (n_cars,)
    gym_env = gymnasium.make(roundabout_env.ENV_ID, opponent="random", config={"n_cars": n_cars})
    assert gym_env.observation_space.shape == (size,)


def test_encounter_seeds_are_a_prefix_stable_stream():
    for seed in (0, 7, 123):
        two = encounter_seeds(seed).policies
        assert encounter_seeds(seed, 2).policies == two
        for n in range(1, 9):
            assert encounter_seeds(seed, n).policies == tuple(
                int(w) for w in np.random.SeedSequence(seed).generate_state(n)
            )
            assert encounter_seeds(seed, n).policies[:2] == two[:n]
    with pytest.raises(ValueError, match="n_cars"):
        encounter_seeds(0, 9)


# -- PettingZoo's own checks --------------------------------------------------------------------


@pytest.mark.parametrize("n_cars", [1, 3, 8])
def test_pettingzoo_parallel_api_test(n_cars):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(roundabout_env.parallel_env(config={"n_cars": n_cars}), num_cycles=300)


# -- N-car encounters -----------------------------------------------------------------------------


def _along_arm(pose, arm):
    u, _ = arm_axes(arm)
    return float(np.dot(pose[:2], u)) - R_O


def _arrival(config, start, speed, meeting):
    """Time [s] for a car ``start`` m before the ring at ``speed`` to reach the point ``meeting``
    m along its reference path, accelerating to v_max (the encounters' meeting rule)."""
    accel = max(a for a, _ in config.actions)
    return _travel_time(meeting - (config.arm_length - start), speed, accel, config.v_max)


@pytest.mark.parametrize("n_cars", [3, 5, 8])
def test_random_encounters_put_cars_on_entry_lanes_queued_apart_and_each_meets_another(n_cars):
    config = RoundaboutConfig(n_cars=n_cars)
    gap = queue_gap(config)
    assert gap == 8.0
    shared_arms = 0
    for seed in range(40):
        scenario = random_scenario(config, np.random.default_rng(seed))
        assert scenario.poses.shape == (n_cars, 4) and len(scenario.routes) == n_cars
        entries = [entry_arm for entry_arm, _ in scenario.routes]
        assert max(entries.count(arm) for arm in range(4)) == (1 if n_cars <= 4 else 2)
        starts = []
        for pose, (entry_arm, exit_arm) in zip(scenario.poses, scenario.routes):
            assert exit_arm != entry_arm
            start = _along_arm(pose, entry_arm)
            low, high = config.start_distance_range
            assert low - 1e-9 <= start <= high + 1e-9
            np.testing.assert_allclose(pose[:3], entry(entry_arm, start)[:3], atol=1e-9)
            starts.append(start)
        for a in range(n_cars):
            for b in range(a + 1, n_cars):
                if entries[a] == entries[b]:
                    shared_arms += 1
                    assert abs(starts[a] - starts[b]) >= gap
        # each car reaches the first point its route shares with some other car's within the window
        for a in range(n_cars):
            gaps = []
            for b in range(n_cars):
                meeting = None if b == a else _meeting_point(config, scenario.routes[a], scenario.routes[b])
                if meeting is None or entries[a] == entries[b]:
                    continue
                t_a = _arrival(config, starts[a], scenario.poses[a, 3], meeting[0])
                t_b = _arrival(config, starts[b], scenario.poses[b, 3], meeting[1])
                gaps.append(abs(t_a - t_b))
            assert gaps and min(gaps) <= config.meet_time_window + 1e-6, (seed, a)
        # a valid start: the env takes it placed by hand, s-zones apart where queued
        env = roundabout_env.parallel_env(config=config)
        env.reset(options=scenario.reset_options())
        _, _, _, _, infos = env.step(dict.fromkeys(env.agents, HARD_BRAKE))
    if n_cars > 4:
        assert shared_arms >= 40 * (n_cars - 4)


@pytest.mark.parametrize("n_cars", [1, 4, 8])
def test_a_seed_is_the_same_n_car_episode(n_cars):
    def play():
        env = roundabout_env.parallel_env(config={"n_cars": n_cars})
        rng = np.random.default_rng(4)
        observations, _ = env.reset(seed=9)
        trace = [observations["car_0"]]
        while env.agents:
            observations, rewards, _, _, _ = env.step({a: int(rng.integers(3)) for a in env.agents})
            trace.append(env.state_array)
            trace.extend(rewards.values())
        return trace, env.outcome, env.results

    first, second = play(), play()
    assert first[1:] == second[1:]
    for a, b in zip(first[0], second[0]):
        np.testing.assert_array_equal(a, b)


def test_named_two_car_scenarios_refuse_other_numbers_of_cars():
    with pytest.raises(ValueError, match=r"'fig3' places 2 car\(s\), but n_cars = 3"):
        roundabout_env.parallel_env(config={"n_cars": 3}).reset(options={"scenario": "fig3"})
    with pytest.raises(ValueError, match=r"'disturbed' places 1 or 2 car\(s\), but n_cars = 4"):
        roundabout_env.parallel_env(config={"n_cars": 4}).reset(options={"scenario": "disturbed"})
    env = roundabout_env.parallel_env(config={"n_cars": 1})
    env.reset(seed=2, options={"scenario": "disturbed"})
    assert env.state_array.shape == (1, 4)


# -- bad N-row initial_state and routes -----------------------------------------------------------


THREE = [entry(0, 15.0), entry(1, 15.0), entry(2, 15.0)]
THREE_ROUTES = [(0, 2), (1, 3), (2, 0)]


@pytest.mark.parametrize(
    "options, fragments",
    [
        (
            {"initial_state": THREE[:2], "routes": THREE_ROUTES},
            ["initial_state", "(3, 4)", "(2, 4)", "n_cars = 3"],
        ),
        ({"initial_state": THREE + [entry(3, 15.0)], "routes": THREE_ROUTES}, ["(3, 4)", "(4, 4)"]),
        ({"initial_state": THREE, "routes": THREE_ROUTES[:2]}, ["routes", "three", "n_cars = 3"]),
        ({"initial_state": THREE, "routes": [*THREE_ROUTES, (3, 1)]}, ["routes", "three"]),
        ({"initial_state": THREE, "routes": [(0, 2), (1, 3), (2, 2)]}, ["routes[2]", "differ"]),
        (
            {"initial_state": [THREE[0], THREE[1], entry(1, 16.0)], "routes": [(0, 2), (1, 3), (1, 0)]},
            ["not a valid start", "c-zones of car_1 and car_2 overlap"],
        ),
        (
            {"initial_state": [THREE[0], THREE[1], entry(1, 20.0)], "routes": [(0, 2), (1, 3), (2, 0)]},
            ["car_2", "entry lane of arm 1 (north)", "enters from arm 2 (west)"],
        ),
    ],
)
def test_bad_n_row_starts_are_refused_naming_what_is_wrong(options, fragments):
    env = roundabout_env.parallel_env(config={"n_cars": 3})
    with pytest.raises(ValueError) as caught:
        env.reset(options=options)
    for fragment in fragments:
        assert fragment in str(caught.value), f"{fragment!r} not in {caught.value}"


# -- observations with N > 2: one slot per other car, nearest first -------------------------------


def test_n_car_observation_slots_are_nearest_first_with_presence_flags():
    cars = [entry(0, 20.0, 1.0), entry(1, 5.0, 2.0), entry(2, 10.0, 3.0), exit_lane(3, 25.0, 4.0)]
    routes = [(0, 2), (1, 3), (2, 0), (0, 3)]
    env, observations, infos = reset(4, cars, routes)
    obs = observations["car_0"]
    assert obs.shape == (OBS_SIZE + 2 * SLOT_SIZE,)
    cars = env.state_array  # as placed, headings wrapped to [-π, π)
    me = cars[0]
    order = sorted(range(1, 4), key=lambda k: math.dist(cars[k][:2], me[:2]))
    c, s = math.cos(me[2]), math.sin(me[2])

    def slot(k, rank):
        pose = np.array(cars[k])
        reference = infos["car_0"]["current_reference"][k]
        if rank == 0:
            values = np.concatenate([obs[5:13], obs[15:17], obs[21:25]])
        else:
            base = OBS_SIZE + SLOT_SIZE * (rank - 1)
            values = obs[base : base + SLOT_SIZE]
        dx, dy = pose[0] - me[0], pose[1] - me[1]
        one_hot = np.eye(4)[routes[k][1]]
        expected = [*pose[:2], math.cos(pose[2]), math.sin(pose[2]), pose[3], 1.0]
        expected += [dx * c + dy * s, -dx * s + dy * c, *reference, *one_hot]
        np.testing.assert_array_equal(values, np.array(expected, dtype=np.float32))

    for rank, k in enumerate(order):
        slot(k, rank)
    assert order[0] == 1  # the nearest (north, 5 m out) is "the other car" of the 25-value table
    # car_3 stands on its exit lane past its objective: it leaves at the first step, its slot empties
    observations, _, terminations, _, _ = env.step(dict.fromkeys(env.agents, HARD_BRAKE))
    assert terminations["car_3"] and not env.active[3]
    obs = observations["car_0"]
    last = OBS_SIZE + SLOT_SIZE
    assert not obs[last : last + SLOT_SIZE].any()  # the third slot is empty, presence 0
    assert obs[OBS_SIZE + 5] == 1.0 and obs[10] == 1.0


def test_with_one_car_there_is_never_another():
    env = roundabout_env.parallel_env(config={"n_cars": 1})
    observations, _ = env.reset(seed=0)
    assert observations["car_0"].shape == (25,) and not observations["car_0"][5:13].any()
    assert not observations["car_0"][15:17].any() and not observations["car_0"][21:].any()


# -- end rules for N cars -----------------------------------------------------------------------


def lone_car_action(traffic, depth=3):
    """A lone car's best first action over all 6^depth sequences of its own reward, built with the
    core's single-car rollout step (:func:`roundabout_env.core.advance_car`)."""
    from roundabout_env.features import own_features, own_reward

    route, exit_arm = traffic.route(0), int(traffic.exit_arm[0])
    best = [-math.inf, 0]

    def search(pose, index, depth_now, value, first):
        for action in range(6):
            a, omega = MODEL.controls[action]
            x, y, h, v, k = core.advance_car(*pose, a, omega, route, index, CFG.dt, CFG.v_max)
            own = own_features(x, y, h, v, route, k, exit_arm, MODEL.table, MODEL.zones)
            total = value + CFG.discount**depth_now * own_reward(*own, MODEL.weights)
            start = action if depth_now == 0 else first
            if depth_now + 1 == depth:
                if total > best[0]:
                    best[0], best[1] = total, start
            else:
                search((x, y, h, v), k, depth_now + 1, total, start)

    search(tuple(traffic.poses[0]), int(traffic.route_index[0]), 0, 0.0, 0)
    return best[1]


@pytest.mark.parametrize("seed", range(5))
def test_a_lone_car_drives_to_its_objective(seed):
    env = roundabout_env.parallel_env(config={"n_cars": 1})
    env.reset(seed=seed)
    route_length = len(env.car_routes[0])
    while env.agents:
        _, rewards, terminations, truncations, infos = env.step({"car_0": lone_car_action(env.traffic)})
        assert not infos["car_0"]["features"][[Feature.COLLISION, Feature.SAFETY]].any()
    assert (
        env.results == {"car_0": "objective"}
        and env.outcome == "success" == OUTCOMES[infos["car_0"]["outcome"]]
    )
    assert infos["car_0"]["route_index"][0] == route_length
    assert terminations == {"car_0": True} and env.step_count < CFG.max_steps


def test_three_cars_all_reaching_their_objectives_is_success():
    goal = CFG.exit_reference_distance
    cars = [exit_lane(1, goal - 1.0, 5.0), exit_lane(2, goal - 2.0, 5.0), exit_lane(3, goal - 3.0, 5.0)]
    env, _, _ = reset(3, cars, [(0, 1), (0, 2), (0, 3)])
    while env.agents:
        _, _, _, _, infos = env.step(dict.fromkeys(env.agents, MAINTAIN))
    assert env.results == dict.fromkeys(agent_names(3), "objective")
    assert env.outcome == "success"


def test_a_collision_of_two_cars_is_the_outcome_while_a_third_reaches_its_objective():
    goal = CFG.exit_reference_distance
    rear = ring(0.0, CFG.v_max)
    front = ring(2 * HL / RING_MID + 0.1)  # just ahead on the ring, at rest
    cars = [rear, front, exit_lane(3, goal - 3.0, 5.0)]
    env, _, _ = reset(3, cars, [(3, 2), (3, 2), (2, 3)])
    _, _, terminations, _, infos = env.step(dict.fromkeys(env.agents, MAINTAIN))
    assert terminations == {"car_0": True, "car_1": True, "car_2": False}
    assert RESULT_NAMES[infos["car_0"]["result"]] == RESULT_NAMES[infos["car_1"]["result"]] == "collision"
    while env.agents:
        _, _, _, _, infos = env.step(dict.fromkeys(env.agents, MAINTAIN))
    assert env.results == {"car_0": "collision", "car_1": "collision", "car_2": "objective"}
    assert env.outcome == "collision" == OUTCOMES[infos["car_2"]["outcome"]]


def test_a_deadlock_of_three_waiting_cars():
    env, _, _ = reset(3, THREE, THREE_ROUTES)
    for _ in range(CFG.deadlock_steps):
        _, _, terminations, truncations, infos = env.step(dict.fromkeys(env.agents, HARD_BRAKE))
    assert truncations == dict.fromkeys(agent_names(3), True) and not any(terminations.values())
    assert env.outcome == "deadlock" and set(env.results.values()) == {"deadlock"}


# -- the Gymnasium view with N cars ---------------------------------------------------------------


class Braking:
    """A test policy: always the same action; records its resets."""

    name = "braking"

    def __init__(self, action=HARD_BRAKE):
        self.action, self.resets = action, []

    def reset(self, agent, config, seed=None):
        self.resets.append((agent, seed))

    def act(self, observation, info):
        return self.action


def test_gym_view_gives_each_other_car_its_own_policy_and_seed():
    policies = [Braking(), Braking(), Braking()]
    env = gymnasium.make(roundabout_env.ENV_ID, opponent=policies, config={"n_cars": 4})
    observation, info = env.reset(seed=5)
    assert observation.shape == (observation_size(4),)
    seeds = encounter_seeds(5, 4).policies
    assert [p.resets for p in policies] == [[(f"car_{k}", seeds[k])] for k in (1, 2, 3)]
    assert env.unwrapped.opponent is policies[0]
    env.step(MAINTAIN)
    assert env.unwrapped.parallel.state_array.shape == (4, 4)


def test_gym_view_with_one_car_has_no_opponent():
    env = gymnasium.make(roundabout_env.ENV_ID, config={"n_cars": 1})
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(lone_car_action(env.unwrapped.parallel.traffic))
        done = terminated or truncated
    assert info["outcome"] == "success" and env.unwrapped.opponent is None


def test_gym_view_refuses_one_policy_object_for_several_cars():
    with pytest.raises(ValueError, match=r"single policy object cannot drive the 2 other cars"):
        gymnasium.make(roundabout_env.ENV_ID, opponent=Braking(), config={"n_cars": 3})
    with pytest.raises(ValueError, match=r"sequence of 1 policies, but there are 2 other car"):
        gymnasium.make(roundabout_env.ENV_ID, opponent=[Braking()], config={"n_cars": 3})


def test_gym_view_drives_on_when_the_ego_leaves_the_road_and_two_others_may_still_collide():
    """car_0 runs off the road at once; car_1 runs into the back of car_2 some steps later: the
    encounter's outcome is the collision, which the view only knows by driving them on."""
    ego = [*entry(0, 15.0)[:2], math.pi / 2, CFG.v_max]
    ego[1] = W - HL - 0.2  # facing the arm's edge, nose 0.2 m from it
    rear, front = entry(1, 25.0, CFG.v_max), entry(1, 14.0)  # 11 m apart on the north entry lane
    env = gymnasium.make(
        roundabout_env.ENV_ID, opponent=[Braking(MAINTAIN), Braking(HARD_BRAKE)], config={"n_cars": 3}
    )
    env.reset(seed=0, options={"initial_state": [ego, rear, front], "routes": [(0, 2), (1, 0), (1, 0)]})
    _, _, terminated, _, info = env.step(MAINTAIN)
    assert terminated and info["result"] == "off_road"
    assert info["outcome"] == "collision"
    assert env.unwrapped.parallel.results == {"car_0": "off_road", "car_1": "collision", "car_2": "collision"}


# -- the renderer with N cars -------------------------------------------------------------------


def test_the_renderer_draws_every_car_in_its_colour_and_a_belief_bar_per_opponent():
    pytest.importorskip("pygame")
    from roundabout_env.rendering import CAR_COLOURS, RoundaboutRenderer

    model = RoundaboutModel(RoundaboutConfig(n_cars=8))
    renderer = RoundaboutRenderer(model, size=(300, 300))
    poses = np.array([ring(k * math.pi / 4) for k in range(8)])
    active = np.ones(8, dtype=bool)
    frame = renderer.draw(poses, active, 0.0)
    for k, colour in enumerate(CAR_COLOURS):
        assert np.all(frame == colour, axis=-1).sum() > 10, k
    active[5] = False
    assert np.all(renderer.draw(poses, active, 0.0) == CAR_COLOURS[5], axis=-1).sum() == 0

    def bar_pixels(beliefs, colour):
        drawn = RoundaboutRenderer(model, size=(300, 300)).draw(poses, np.ones(8, bool), 0.0, beliefs=beliefs)
        return int(np.all(drawn[200:] == colour, axis=-1).sum())

    plain = bar_pixels(None, CAR_COLOURS[3])
    assert bar_pixels({"car_0": {"car_3": 1.0}}, CAR_COLOURS[3]) > plain + 50  # a full bar in car_3's colour
    assert (
        bar_pixels({"car_0": {"car_3": 1.0, "car_4": 1.0}}, CAR_COLOURS[4])
        > bar_pixels(None, CAR_COLOURS[4]) + 50
    )
    with pytest.raises(ValueError, match=r"beliefs\['car_0'\] has opponent 'car_0'"):
        renderer.draw(poses, active, 0.0, beliefs={"car_0": {"car_0": 0.5}})
    with pytest.raises(ValueError, match=r"beliefs\['car_0'\]\['car_2'\] must be a probability"):
        renderer.draw(poses, active, 0.0, beliefs={"car_0": {"car_2": 1.5}})
    with pytest.raises(ValueError, match=r"poses must have shape \(8, 4\)"):
        renderer.draw(poses[:2], active, 0.0)

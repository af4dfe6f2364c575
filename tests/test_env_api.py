"""The environment's API: PettingZoo and Gymnasium checkers, determinism, infos, outcomes, routes."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
import warnings

import gymnasium
import numpy as np
import pytest

import roundabout_env
from roundabout_env import AGENTS, CAR_RESULTS, NO_OUTCOME, OUTCOMES, RESULT_NAMES, Action
from roundabout_env import geometry as G

MAINTAIN, ACCELERATE, HARD_BRAKE = int(Action.MAINTAIN), int(Action.ACCELERATE), int(Action.HARD_BRAKE)


def random_policy():
    from agents.policy import RandomPolicy

    return RandomPolicy()


@pytest.fixture(autouse=True)
def _quiet_unknown_option_warning():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*ignoring unknown reset option.*")
        yield


def run_subprocess(code: str) -> str:
    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120, cwd="/tmp"
    )
    assert result.returncode == 0, result.stderr
    return result.stdout


# -- the checkers of PettingZoo, Gymnasium and stable-baselines3 ------------------------------


def test_pettingzoo_parallel_api_test():
    from pettingzoo.test import parallel_api_test

    parallel_api_test(roundabout_env.parallel_env(), num_cycles=300)


def test_pettingzoo_parallel_seed_test():
    from pettingzoo.test import parallel_seed_test

    parallel_seed_test(roundabout_env.parallel_env, num_cycles=100)


def test_pettingzoo_aec_api_test():
    from pettingzoo.test import api_test

    api_test(roundabout_env.env(), num_cycles=300)


def test_gymnasium_check_env():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make("roundabout_env/Roundabout-v0", opponent=random_policy())
    check_env(env.unwrapped)


def test_stable_baselines3_check_env():
    from stable_baselines3.common.env_checker import check_env

    check_env(gymnasium.make("roundabout_env/Roundabout-v0", opponent=random_policy()), warn=True)


@pytest.mark.slow
def test_gymnasium_make_with_module_prefix_in_a_fresh_process():
    out = run_subprocess(
        """
        import sys
        import gymnasium
        assert "roundabout_env" not in sys.modules

        class Still:  # a policy object that needs no import of the package
            def reset(self, agent, config, seed=None):
                pass

            def act(self, observation, info):
                return 3

        env = gymnasium.make("roundabout_env:roundabout_env/Roundabout-v0", opponent=Still())
        observation, info = env.reset(seed=0)
        observation, reward, terminated, truncated, info = env.step(0)
        assert env.observation_space.contains(observation)
        loaded = sorted(m for m in sys.modules if m == "agents" or m.startswith("agents."))
        print("ok", observation.shape, loaded)
        """
    )
    assert out.split() == ["ok", "(25,)", "[]"]


@pytest.mark.slow
def test_import_does_not_import_agents():
    out = run_subprocess(
        """
        import sys
        import roundabout_env, roundabout_env.env, roundabout_env.gym_env, roundabout_env.features
        import roundabout_env.geometry, roundabout_env.routes, roundabout_env.scenarios
        env = roundabout_env.parallel_env()
        env.reset(seed=0)
        env.step({agent: 0 for agent in env.agents})
        print(sorted(m for m in sys.modules if m == "agents" or m.startswith("agents.")))
        """
    )
    assert out.strip() == "[]"


def test_spaces_are_cached_and_shared():
    env = roundabout_env.parallel_env()
    for agent in env.possible_agents:
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
        assert env.action_space(agent).n == 6
        assert env.observation_space(agent).dtype == np.float32


# -- determinism ---------------------------------------------------------------------------------


# mostly straight on, now and then braking or turning: episodes long enough to compare
ACTION_WEIGHTS = np.array([0.55, 0.2, 0.1, 0.05, 0.05, 0.05])


def run_parallel_episode(seed: int, action_seed: int) -> list:
    env = roundabout_env.parallel_env()
    rng = np.random.default_rng(action_seed)
    record = [env.reset(seed=seed)]
    while env.agents:
        actions = {agent: int(rng.choice(6, p=ACTION_WEIGHTS)) for agent in env.agents}
        result = env.step(actions)
        record.append(result)
        # every observation is a fresh array, not a reused buffer
        for observation in result[0].values():
            assert all(observation is not other for other in record[-2][0].values())
    record.append((env.outcome, env.results, env.step_count))
    return record


@pytest.mark.parametrize("seed", [0, 7])
def test_two_whole_parallel_episodes_with_one_seed_are_identical(seed, assert_same):
    first = run_parallel_episode(seed, action_seed=100 + seed)
    second = run_parallel_episode(seed, action_seed=100 + seed)
    assert len(first) > 10
    assert_same(first, second)
    assert first[-1][0] in OUTCOMES


def run_gym_episode(seed: int, action_seed: int) -> list:
    env = gymnasium.make("roundabout_env/Roundabout-v0", opponent=random_policy())
    rng = np.random.default_rng(action_seed)
    record = [env.reset(seed=seed)]
    done = False
    while not done:
        result = env.step(int(rng.choice(6, p=ACTION_WEIGHTS)))
        record.append(result)
        done = result[2] or result[3]
    return record


@pytest.mark.parametrize("seed", [2, 4])
def test_two_whole_gym_episodes_with_one_seed_are_identical(seed, assert_same):
    first = run_gym_episode(seed, action_seed=seed)
    second = run_gym_episode(seed, action_seed=seed)
    assert len(first) > 10
    assert_same(first, second)
    assert first[-1][4]["outcome"] in OUTCOMES
    assert first[-1][4]["result"] in CAR_RESULTS


def test_different_seeds_give_different_scenarios():
    env = roundabout_env.parallel_env()
    starts = []
    for seed in range(20):
        _, infos = env.reset(seed=seed)
        info = infos["car_0"]
        starts.append(
            (
                tuple(np.round(env.state_array.ravel(), 9)),
                tuple(zip(info["entry_arm"].tolist(), info["exit_arm"].tolist())),
            )
        )
    assert len(set(starts)) == 20
    assert len({routes for _, routes in starts}) > 3
    # a repeated seed repeats the scenario; no seed continues the generator
    env.reset(seed=3)
    again = env.state_array
    env.reset(seed=3)
    np.testing.assert_array_equal(env.state_array, again)
    env.reset()
    assert not np.array_equal(env.state_array, again)


@pytest.mark.parametrize("seed", range(12))
def test_random_scenarios_follow_the_design(seed, model, cfg):
    """Each car on the entry lane of a different arm, heading in, in the configured ranges."""
    env = roundabout_env.parallel_env()
    _, infos = env.reset(seed=seed)
    info = infos["car_0"]
    entries = info["entry_arm"]
    assert entries[0] != entries[1]
    for i in range(len(AGENTS)):
        x, y, heading, speed = env.state_array[i]
        entry, exit_ = int(info["entry_arm"][i]), int(info["exit_arm"][i])
        assert exit_ != entry and 0 <= exit_ < 4
        u, n = G.arm_axes(entry)
        # on the entry lane, or (close to the ring) in the arm's mouth, which counts as ring
        assert G.locate_point(x, y, model.table) in ((G.ENTRY_LANE, entry), (G.RING, -1))
        assert math.hypot(x, y) > cfg.outer_radius
        assert float(np.dot((x, y), n)) == pytest.approx(cfg.lane_width / 2)  # on the lane's centre line
        distance = float(np.dot((x, y), u)) - cfg.outer_radius
        low, high = cfg.start_distance_range
        assert low - 1e-9 <= distance <= high + 1e-9
        assert math.cos(heading) == pytest.approx(-u[0], abs=1e-9) and math.sin(heading) == pytest.approx(
            -u[1], abs=1e-9
        )
        assert cfg.start_speed_range[0] <= speed <= cfg.start_speed_range[1]
        np.testing.assert_array_equal(info["reference_point"][i], model.route(entry, exit_)[-1, :2])


# -- infos ---------------------------------------------------------------------------------------


#: The info keys of the parallel env (INFO_SPEC): (dtype kind, shape with N for n_cars); "" is a
#: Python int.
INFO_KEYS = {
    "features": ("f", (6,)),
    "state": ("f", ("N", 4)),
    "active": ("b", ("N",)),
    "entry_arm": ("i", ("N",)),
    "exit_arm": ("i", ("N",)),
    "route_index": ("i", ("N",)),
    "reference_point": ("f", ("N", 2)),
    "current_reference": ("f", ("N", 2)),
    "last_action": ("i", ("N",)),
    "step": ("", ()),
    "result": ("", ()),
    "outcome": ("", ()),
}


def assert_info_is_flat(info: dict, n_cars: int) -> None:
    """The info has exactly INFO_KEYS, each a Python int or an array of its dtype and shape."""
    assert set(info) == set(INFO_KEYS)
    for key, (kind, shape) in INFO_KEYS.items():
        value = info[key]
        if kind == "":
            assert type(value) is int, key
        else:
            assert isinstance(value, np.ndarray) and value.dtype.kind == kind, key
            assert value.shape == tuple(n_cars if d == "N" else d for d in shape), key


@pytest.mark.parametrize("n_cars", [2, 4])
def test_infos_have_the_same_flat_numeric_keys_at_reset_every_step_and_the_end(n_cars):
    env = roundabout_env.parallel_env(config={"n_cars": n_cars, "max_steps": 60})
    _, infos = env.reset(seed=1)
    rng = np.random.default_rng(0)
    seen_results, seen_outcomes = set(), set()
    while True:
        for info in infos.values():
            assert_info_is_flat(info, n_cars)
            seen_results.add(info["result"])
            seen_outcomes.add(info["outcome"])
        if not env.agents:
            break
        _, _, _, _, infos = env.step({agent: int(rng.integers(6)) for agent in env.agents})
    assert 0 in seen_results and len(seen_results) > 1
    assert seen_outcomes == {NO_OUTCOME, OUTCOMES.index(env.outcome)}


def test_infos_at_reset_and_after_a_step(cfg):
    env = roundabout_env.parallel_env()
    observations, infos = env.reset(seed=4)
    assert set(infos) == set(AGENTS) == set(observations)
    for agent in AGENTS:
        info = infos[agent]
        assert info["result"] == 0 and info["outcome"] == NO_OUTCOME
        np.testing.assert_array_equal(info["features"], np.zeros(6))
        np.testing.assert_array_equal(info["state"], env.state_array)
        assert info["state"].shape == (2, 4)
        assert info["last_action"].tolist() == [-1, -1]
        assert info["step"] == 0
        for k in range(len(AGENTS)):
            route = env.car_routes[k]
            np.testing.assert_array_equal(info["reference_point"][k], route[-1, :2])
            np.testing.assert_array_equal(info["current_reference"][k], route[info["route_index"][k], :2])
            assert (info["entry_arm"][k], info["exit_arm"][k]) == (
                env.traffic.entry_arm[k],
                env.traffic.exit_arm[k],
            )
    actions = {"car_0": int(Action.TURN_LEFT), "car_1": int(Action.DECELERATE)}
    observations, rewards, terminations, truncations, infos = env.step(actions)
    for agent in AGENTS:
        assert infos[agent]["last_action"].tolist() == [actions["car_0"], actions["car_1"]]
        assert infos[agent]["step"] == 1
        np.testing.assert_array_equal(infos[agent]["state"], env.state_array)
        assert infos[agent]["features"].shape == (6,)
        assert rewards[agent] == pytest.approx(float(np.dot(cfg.weights, infos[agent]["features"])))
        # the observation is the ego-centric view of the same state
        i = AGENTS.index(agent)
        x, y, heading, speed = env.state_array[i]
        np.testing.assert_allclose(
            observations[agent][:5], [x, y, math.cos(heading), math.sin(heading), speed], rtol=1e-6, atol=1e-5
        )
        np.testing.assert_allclose(
            observations[agent][13:15], infos[agent]["current_reference"][i], atol=1e-5
        )
        assert observations[agent][17 + infos[agent]["exit_arm"][i]] == 1.0


# -- outcomes ---------------------------------------------------------------------------------


def waiting(place, arm, distance=15.0):
    """Stationary on ``arm``'s entry lane, ``distance`` before the ring."""
    return place.entry(arm, distance)


def test_head_on_collision(cfg, place, placed_env):
    car_0 = place.ring(math.pi / 2, speed=cfg.v_max)
    gap = cfg.czone_length + 1.5  # apart now; each car drives v·Δt = 1.25 m towards the other
    c, s = math.cos(car_0[2]), math.sin(car_0[2])
    car_1 = [car_0[0] + gap * c, car_0[1] + gap * s, car_0[2] + math.pi, cfg.v_max]
    # car_1, straight ahead of car_0 on the curved ring, starts with its c-zone over the outer kerb
    env, _, infos = placed_env([car_0, car_1], [(0, 2), (2, 0)], allow_invalid_start=True)
    observations, rewards, terminations, truncations, infos = env.step({"car_0": MAINTAIN, "car_1": MAINTAIN})
    assert terminations == {"car_0": True, "car_1": True}
    assert truncations == {"car_0": False, "car_1": False}
    for agent in AGENTS:
        assert infos[agent]["features"][0] == -1.0
        assert RESULT_NAMES[infos[agent]["result"]] == "collision"
        assert OUTCOMES[infos[agent]["outcome"]] == "collision"
        assert rewards[agent] <= -cfg.weights[0]
    assert env.agents == [] and env.outcome == "collision"


def test_off_road_and_the_agents_list_shrinks(cfg, place, placed_env):
    # car_0 on the east arm, turned to face the arm's north edge, its front 0.5 m from it
    front = cfg.lane_width - cfg.czone_length / 2 - 0.5
    car_0 = place.arm(0, cfg.outer_radius + 15.0, front, math.pi / 2, cfg.v_max)
    env, _, _ = placed_env([car_0, waiting(place, 2)], [(0, 2), (2, 1)])
    _, _, terminations, truncations, infos = env.step({"car_0": MAINTAIN, "car_1": HARD_BRAKE})
    assert terminations == {"car_0": True, "car_1": False} and not any(truncations.values())
    assert RESULT_NAMES[infos["car_0"]["result"]] == "off_road" and infos["car_0"]["features"][1] == -1.0
    assert infos["car_1"]["result"] == 0 and infos["car_1"]["outcome"] == NO_OUTCOME
    assert env.agents == ["car_1"]
    assert env.active.tolist() == [False, True]
    # only car_1 acts now; car_0 has left the road and is nobody's obstacle
    observations, rewards, terminations, truncations, infos = env.step({"car_1": HARD_BRAKE})
    assert set(observations) == set(rewards) == set(infos) == {"car_1"}
    assert observations["car_1"][10] == 0.0
    while env.agents:
        _, _, terminations, truncations, infos = env.step({"car_1": HARD_BRAKE})
    assert RESULT_NAMES[infos["car_1"]["result"]] == "deadlock"
    assert OUTCOMES[infos["car_1"]["outcome"]] == "off_road" == env.outcome  # the first event decides


def test_deadlock(cfg, place, placed_env):
    env, _, _ = placed_env([waiting(place, 0), waiting(place, 2)], [(0, 2), (2, 1)])
    for step in range(1, cfg.deadlock_steps + 1):
        _, _, terminations, truncations, infos = env.step({agent: HARD_BRAKE for agent in env.agents})
        assert not any(terminations.values())
        if step < cfg.deadlock_steps:
            assert not any(truncations.values()) and env.agents == list(AGENTS)
    assert truncations == {"car_0": True, "car_1": True}
    assert {RESULT_NAMES[infos[a]["result"]] for a in AGENTS} == {"deadlock"}
    assert env.outcome == "deadlock" == OUTCOMES[infos["car_0"]["outcome"]]
    assert env.step_count == cfg.deadlock_steps


def test_timeout(place):
    env = roundabout_env.parallel_env(config={"max_steps": 5})
    cars = [place.entry(0, 20.0, 1.0), place.entry(2, 20.0, 1.0)]
    env.reset(options={"initial_state": cars, "routes": [(0, 2), (2, 1)]})
    for step in range(1, 6):
        _, _, terminations, truncations, infos = env.step({agent: MAINTAIN for agent in env.agents})
        assert not any(terminations.values())
        assert all(truncations.values()) == (step == 5)
    assert {RESULT_NAMES[infos[a]["result"]] for a in AGENTS} == {"timeout"}
    assert env.outcome == "timeout" and env.agents == []


def test_marking(cfg, place):
    env = roundabout_env.parallel_env(config={"max_steps": 3})
    # on the east arm's marking, heading in
    straddling = place.arm(0, cfg.outer_radius + 20.0, 0.2, math.pi, 1.0)
    env.reset(options={"initial_state": [straddling, waiting(place, 2)], "routes": [(0, 2), (2, 1)]})
    while env.agents:
        _, _, _, _, infos = env.step({agent: MAINTAIN for agent in env.agents})
        assert infos["car_0"]["features"][4] == -1.0 and infos["car_1"]["features"][4] == 0.0
    assert env.outcome == "marking"  # before the timeout that ended it


def _about_to_leave(place, arm, before_goal, lateral=None, speed=None):
    """On ``arm``'s exit lane heading out, ``before_goal`` metres before the objective point
    (by default on the lane's centre line, at full speed)."""
    cfg = place.config
    lateral = -cfg.lane_width / 2 if lateral is None else lateral
    speed = cfg.v_max if speed is None else speed
    return place.arm(arm, cfg.outer_radius + cfg.exit_reference_distance - before_goal, lateral, 0.0, speed)


def test_objective_and_success(cfg, place, placed_env):
    step_length = cfg.v_max * cfg.dt
    car_0 = _about_to_leave(place, 1, before_goal=0.5 * step_length)  # passes in step 1
    car_1 = _about_to_leave(place, 3, before_goal=2.5 * step_length)  # passes in step 3
    env, _, infos = placed_env([car_0, car_1], [(0, 1), (2, 3)])
    route_0 = env.car_routes[0]
    assert infos["car_0"]["route_index"][0] == len(route_0) - 1  # aiming at the objective
    _, _, terminations, _, infos = env.step({"car_0": MAINTAIN, "car_1": MAINTAIN})
    assert terminations == {"car_0": True, "car_1": False}
    assert RESULT_NAMES[infos["car_0"]["result"]] == "objective" and env.results["car_0"] == "objective"
    assert infos["car_0"]["route_index"][0] == len(route_0)
    assert env.agents == ["car_1"]
    _, _, terminations, _, infos = env.step({"car_1": MAINTAIN})
    assert terminations == {"car_1": False}
    _, _, terminations, _, infos = env.step({"car_1": MAINTAIN})
    assert terminations == {"car_1": True} and RESULT_NAMES[infos["car_1"]["result"]] == "objective"
    assert env.outcome == "success" == OUTCOMES[infos["car_1"]["outcome"]]


def test_objective_with_a_crossed_marking_is_not_success(cfg, place, placed_env):
    step_length = cfg.v_max * cfg.dt
    over_the_marking = -cfg.czone_width / 2 + 0.2  # the c-zone's side over the marking
    car_0 = _about_to_leave(place, 1, before_goal=0.5 * step_length, lateral=over_the_marking)
    car_1 = _about_to_leave(place, 3, before_goal=0.5 * step_length)
    env, _, _ = placed_env([car_0, car_1], [(0, 1), (2, 3)])
    _, _, terminations, _, infos = env.step({"car_0": MAINTAIN, "car_1": MAINTAIN})
    assert terminations == {"car_0": True, "car_1": True}
    assert RESULT_NAMES[infos["car_0"]["result"]] == RESULT_NAMES[infos["car_1"]["result"]] == "objective"
    assert infos["car_0"]["features"][4] == -1.0
    assert env.outcome == "marking"


def test_gates_advance_as_a_car_drives(cfg, place, placed_env):
    """A car driving in along its entry lane passes its route's reference points one by one: the
    current reference is always the first one still ahead of it."""
    start = place.entry(3, cfg.start_distance_range[1], cfg.v_max)
    env, _, infos = placed_env([start, waiting(place, 1)], [(3, 2), (1, 0)])
    route = env.car_routes[0]
    indices = []
    for _ in range(12):
        x, y, heading, _ = env.state_array[0]
        index = infos["car_0"]["route_index"][0]
        indices.append(index)
        ahead = np.einsum(
            "ij,ij->i", route[:, :2] - (x, y), route[:, 2:4]
        )  # of each point, along its direction
        assert ahead[index] > 0 and (index == 0 or ahead[index - 1] <= 0)
        _, _, _, _, infos = env.step({"car_0": MAINTAIN, "car_1": HARD_BRAKE})
    assert indices == sorted(indices)
    travelled = 11 * cfg.v_max * cfg.dt
    gaps = np.linalg.norm(np.diff(route[:, :2], axis=0), axis=1)
    assert indices[-1] - indices[0] >= int(travelled // gaps.max())


def test_gym_view_outcome_when_the_ego_finishes_first(place):
    env = gymnasium.make("roundabout_env/Roundabout-v0", opponent=random_policy())
    car_0 = _about_to_leave(place, 1, before_goal=0.1)
    options = {"initial_state": [car_0, waiting(place, 2)], "routes": [(0, 1), (2, 0)]}
    _, info = env.reset(seed=0, options=options)
    assert info["last_action"].tolist() == [-1, -1] and "result" not in info and "outcome" not in info
    _, reward, terminated, truncated, info = env.step(MAINTAIN)
    assert terminated and not truncated
    assert info["result"] == "objective"
    assert info["outcome"] in OUTCOMES  # the opponent drove on alone to the end
    assert env.unwrapped.parallel.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step(MAINTAIN)

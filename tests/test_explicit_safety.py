"""The safety check on the explicit controller's action (agents/explicit/safety.py): its verdicts
against every action sequence enumerated, the action it takes, and an encounter it saves."""

from __future__ import annotations

import numpy as np
import pytest

import roundabout_env
from agents import make_policy, run_episode
from agents.explicit import DEFAULT_MODEL_PATH
from agents.explicit.safety import ESCAPE_STEPS, SafetyCheck, _safe_depth, first_safe_action
from roundabout_env import AGENTS, RoundaboutConfig
from roundabout_env.core import advance_car
from roundabout_env.dynamics import step_pose
from roundabout_env.features import own_features, pair_features
from roundabout_env.model import shared_model

pytest.importorskip("torch")

CONFIG = RoundaboutConfig()
MODEL = shared_model(CONFIG)


def visited_states(episodes: int) -> list[tuple]:
    """(car, other pose, other present) of car_0 at every step of random-action encounters (cars
    that weave, brake and leave the road, so that many states are near a kerb or a marking), and
    each state again with the other car put 3-8 m ahead of it, at a random heading and speed."""
    env = roundabout_env.parallel_env()
    states = []
    for seed in range(episodes):
        rng = np.random.default_rng(seed)
        _, infos = env.reset(seed=seed)
        while "car_0" in env.agents:
            info = infos["car_0"]
            route = MODEL.route(int(info["entry_arm"][0]), int(info["exit_arm"][0]))
            pose = info["state"][0].copy()
            car = (pose, route, int(info["route_index"][0]), int(info["exit_arm"][0]))
            states.append((car, info["state"][1].copy(), bool(info["active"][1])))
            ahead, left = rng.uniform(3.0, 8.0), rng.uniform(-2.0, 2.0)
            c, s = np.cos(pose[2]), np.sin(pose[2])
            near = [pose[0] + ahead * c - left * s, pose[1] + ahead * s + left * c]
            states.append((car, np.array([*near, rng.uniform(-np.pi, np.pi), rng.uniform(0, 5)]), True))
            _, _, _, _, infos = env.step({agent: int(rng.integers(6)) for agent in env.agents})
    return states


def enumerated_safe(first: int, car, other, other_present: bool) -> bool:
    """Whether any of the 6^ESCAPE_STEPS sequences after ``first`` keeps the car off φ1, φ2, φ5
    at every step, the other car at constant velocity: the claim, enumerated with the env's
    own step and feature functions."""
    controls, dt, v_max = MODEL.controls, CONFIG.dt, CONFIG.v_max
    pose, route, index, exit_arm = car
    others = [tuple(other)]
    for _ in range(ESCAPE_STEPS + 1):
        others.append(step_pose(*others[-1], 0.0, 0.0, dt, v_max))

    def safe(x, y, h, v, k, t):
        off_road, _, marking, _ = own_features(x, y, h, v, route, k, exit_arm, MODEL.table, MODEL.zones)
        q = others[t]
        collision = pair_features(x, y, h, q[0], q[1], q[2], MODEL.zones)[0] if other_present else 0.0
        return off_road == 0.0 and marking == 0.0 and collision == 0.0

    def extend(x, y, h, v, k, actions):
        t = len(actions)
        if t == ESCAPE_STEPS + 1:
            return True
        for a in range(6):
            nx, ny, nh, nv, nk = advance_car(x, y, h, v, controls[a, 0], controls[a, 1], route, k, dt, v_max)
            if safe(nx, ny, nh, nv, nk, t + 1) and extend(nx, ny, nh, nv, nk, actions + (a,)):
                return True
        return False

    x, y, h, v, k = advance_car(*pose, controls[first, 0], controls[first, 1], route, index, dt, v_max)
    return safe(x, y, h, v, k, 1) and extend(x, y, h, v, k, (first,))


def test_the_verdicts_are_those_of_every_sequence_enumerated():
    states = visited_states(episodes=6)
    search = SafetyCheck(MODEL).search
    verdicts, by_the_other_car = {True: 0, False: 0}, 0
    for car, other, present in states[::3]:
        other_path = np.empty((ESCAPE_STEPS + 2, 4))
        other_path[0] = other
        for t in range(1, ESCAPE_STEPS + 2):
            other_path[t] = step_pose(*other_path[t - 1], 0.0, 0.0, CONFIG.dt, CONFIG.v_max)
        for first in range(6):
            passes = _safe_depth(first, car, other_path, present, search) == ESCAPE_STEPS + 1
            assert passes == enumerated_safe(first, car, other, present), (car[0], first)
            verdicts[passes] += 1
            by_the_other_car += present and not passes and enumerated_safe(first, car, other, False)
    # both verdicts were put to the test, and the other car decided some of them
    assert verdicts[True] > 20 and verdicts[False] > 20 and by_the_other_car > 5, (verdicts, by_the_other_car)


def test_the_nets_best_action_that_passes_is_taken_else_the_one_that_fails_latest():
    search = SafetyCheck(MODEL).search
    refused = kept = none_passed = 0
    for car, other, present in visited_states(episodes=6):
        passes = [enumerated_safe(a, car, other, present) for a in range(6)]
        order = np.array([1, 4, 5, 0, 2, 3], dtype=np.int64)  # accelerate first: often refused
        action = first_safe_action(order, car, other, present, search)
        if any(passes):
            assert action == next(a for a in order if passes[a])
            refused += not passes[order[0]]
            kept += passes[order[0]]
        else:
            other_path = np.empty((ESCAPE_STEPS + 2, 4))
            other_path[0] = other
            for t in range(1, ESCAPE_STEPS + 2):
                other_path[t] = step_pose(*other_path[t - 1], 0.0, 0.0, CONFIG.dt, CONFIG.v_max)
            depths = [_safe_depth(a, car, other_path, present, search) for a in order]
            assert action == order[int(np.argmax(depths))]
            none_passed += 1
    assert refused and kept and none_passed, (refused, kept, none_passed)


@pytest.mark.skipif(not DEFAULT_MODEL_PATH.exists(), reason="no shipped weights in this checkout")
def test_the_check_keeps_the_explicit_controller_on_the_road_in_encounter_319():
    """Encounter 319 against the mixed opponent: the shipped nets alone turn the ego off the road;
    with the check it reaches its objective (measured with the weights of this commit)."""
    env = roundabout_env.parallel_env()
    outcomes = {}
    for spec in ("explicit", "explicit:safety_check=true"):
        policies = {AGENTS[0]: make_policy(spec), AGENTS[1]: make_policy("mixed")}
        outcomes[spec] = run_episode(env, policies, seed=319).results["car_0"]
    assert outcomes == {"explicit": "off_road", "explicit:safety_check=true": "objective"}


@pytest.mark.parametrize("name", ["explicit", "explicit-mixed", "explicit-level1"])
def test_a_safety_check_that_is_not_a_bool_is_refused(name):
    with pytest.raises(ValueError, match="safety_check must be True or False"):
        make_policy(name, safety_check="yes")

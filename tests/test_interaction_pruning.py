"""Exact interaction pruning among N cars (agents.drivers.game.interacts): a car that cannot reach
another's zones over the horizon is left out of that car's search, and its prediction is not
computed for it; every action and value stays bit-identical to the search against every car."""

from __future__ import annotations

import numpy as np
import pytest

import roundabout_env
from agents import make_policy, run_episode
from agents.drivers.adaptive import AdaptiveDriver
from agents.drivers.game import PlannerDriver, reach_discs, slot_pools
from agents.drivers.level_k import LevelKDriver
from agents.drivers.quantal import QuantalLevelKDriver
from agents.drivers.tree_search import search_model
from agents.policy import empty_traffic, read_info
from roundabout_env import RoundaboutConfig
from roundabout_env.dynamics import step_pose
from roundabout_env.model import shared_model


class Recorder:
    """Drives like ``inner`` and keeps every info it was asked about."""

    def __init__(self, inner):
        self.inner, self.name, self.seen = inner, inner.name, []

    def reset(self, agent, config, seed=None):
        self.inner.reset(agent, config, seed)

    def act(self, observation, info):
        self.seen.append(info)
        return self.inner.act(observation, info)


def recorded_infos(config: RoundaboutConfig, seeds) -> list[dict]:
    """car_0's infos in encounters of an adaptive car_0 among mixed opponents."""
    env = roundabout_env.parallel_env(config=config)
    infos = []
    for seed in seeds:
        recorder = Recorder(make_policy("adaptive"))
        opponents = {agent: make_policy("mixed") for agent in env.possible_agents[1:]}
        run_episode(env, {"car_0": recorder, **opponents}, seed=seed)
        infos += recorder.seen
    return infos


def decide_all(driver, config, infos, prune: bool):
    """Every active car's decision at each recorded state: (actions (S, N), values (S, N, A),
    searches per state (S,)) of ``driver`` with pruning on or off."""
    driver.bind(1, config)
    driver.set_pruning(prune)
    driver.reset(0, tuple(range(config.n_cars)))
    traffic = empty_traffic(config)
    out = np.full((1, config.n_cars), -1, dtype=np.int64)
    actions, values, searches = [], [], []
    for info in infos:
        read_info(info, traffic, config)
        PlannerDriver.act(driver, traffic, traffic.active.copy(), out)
        actions.append(out.copy())
        values.append(driver._values.copy())
        searches.append(int((slot_pools(config, 0).leaves[0] >= 0).sum()))
    return np.array(actions), np.array(values), np.array(searches)


def test_reach_discs_hold_every_sequence():
    """After step d + 1, a car at any pose is within radii[d] of centres[d] whatever it does:
    random action sequences through eq. (1)."""
    config = RoundaboutConfig(horizon=6)
    model = search_model(shared_model(config))
    rng = np.random.default_rng(0)
    centres, radii = np.zeros((config.horizon, 2)), np.zeros(config.horizon)
    for _ in range(200):
        pose = np.array([*rng.uniform(-30, 30, 2), rng.uniform(-np.pi, np.pi), rng.uniform(0, config.v_max)])
        reach_discs(pose, model, centres, radii)
        x, y, heading, speed = pose
        for depth in range(config.horizon):
            accel, yaw_rate = model.controls[rng.integers(len(model.controls))]
            x, y, heading, speed = step_pose(x, y, heading, speed, accel, yaw_rate, config.dt, config.v_max)
            assert np.hypot(x - centres[depth, 0], y - centres[depth, 1]) <= radii[depth] + 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("n_cars", [3, 4, 6])
def test_pruned_drivers_decide_as_unpruned(n_cars):
    """Level-0/1/2 actions, the quantal driver's first-action values and the adaptive
    controller's actions along an episode are bit-identical with and without pruning, and the
    pruning leaves searches out."""
    config = RoundaboutConfig(n_cars=n_cars, horizon=4)
    infos = recorded_infos(config, range(2))
    pruned_total, unpruned_total = 0, 0
    drivers = [lambda k=k: LevelKDriver(k) for k in (0, 1, 2)]
    drivers += [lambda: QuantalLevelKDriver(k=2), lambda: AdaptiveDriver()]
    for make in drivers:
        pruned = decide_all(make(), config, infos, prune=True)
        unpruned = decide_all(make(), config, infos, prune=False)
        np.testing.assert_array_equal(pruned[0], unpruned[0])
        assert pruned[1].tobytes() == unpruned[1].tobytes()  # bit for bit, -0.0 and NaN included
        assert (pruned[2] <= unpruned[2]).all()
        pruned_total, unpruned_total = pruned_total + pruned[2].sum(), unpruned_total + unpruned[2].sum()
    assert pruned_total < unpruned_total


def test_far_car_is_left_out():
    """A car parked far from the others is never searched against: the level-1 decision of the
    others computes no level-0 prediction of it."""
    config = RoundaboutConfig(n_cars=3, horizon=4)
    env = roundabout_env.parallel_env(config=config)
    _, infos = env.reset(seed=0)
    info = dict(infos["car_0"])
    state = info["state"].copy()
    state[2] = [60.0, 60.0, 0.0, 0.0]  # far beyond any reach of the others within 4 steps
    info["state"] = state
    counts = {}
    for prune in (True, False):
        driver = LevelKDriver(1)
        traffic = empty_traffic(config)
        driver.bind(1, config)
        driver.set_pruning(prune)
        read_info(info, traffic, config)
        mask = np.array([[True, False, False]])
        out = np.full((1, 3), -1, dtype=np.int64)
        driver.act(traffic, mask, out)
        counts[prune] = (out[0, 0], slot_pools(config, 0).leaves[0, 2, 0] >= 0)
    assert counts[True][0] == counts[False][0]
    assert counts[False][1] and not counts[True][1]  # car 2's level-0 leaf: computed only unpruned

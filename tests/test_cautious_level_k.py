"""The cautious level-k variant of continuous traffic (``level2:cautious=true``; not the paper's
driver): its action against its definition on real encounter states, and what it changes
between two level-2 cars."""

from __future__ import annotations

import numpy as np
import pytest

import roundabout_env
from agents import make_policy, run_episode
from agents.drivers.game import LEVEL_K, LEVEL_K_CAUTIOUS
from agents.drivers.level_k import GameSnapshot, LevelKDriver
from roundabout_env import RoundaboutConfig
from roundabout_env.model import shared_model


def encounter_infos(config: RoundaboutConfig, seed: int, every: int = 5):
    """Every ``every``-th {agent: (observation, info)} of the cars on the road along an encounter
    of level-2 cars."""
    env = roundabout_env.parallel_env(config=config)
    policies = {agent: make_policy("level2") for agent in env.possible_agents}
    for agent in env.possible_agents:
        policies[agent].reset(agent, config)
    observations, infos = env.reset(seed=seed)
    seen, step = [], 0
    while env.agents:
        if step % every == 0:
            seen.append({agent: (observations[agent], infos[agent]) for agent in env.agents})
        actions = {agent: policies[agent].act(observations[agent], infos[agent]) for agent in env.agents}
        observations, _, _, _, infos = env.step(actions)
        step += 1
    return seen


@pytest.mark.parametrize(("n_cars", "seed"), [(2, 3), (4, 1)])
def test_the_cautious_action_is_the_best_worse_value_of_the_two_predictions(n_cars, seed):
    config = RoundaboutConfig(n_cars=n_cars)
    states = encounter_infos(config, seed)
    model = shared_model(config)
    checked = differs = 0
    for infos in states:
        for agent, (observation, info) in infos.items():
            car = int(agent.split("_")[1])
            game = GameSnapshot(model, info)
            for k in (1, 2):
                worse = np.minimum(
                    game.first_action_values(car, game.predictions(car, k)),
                    game.first_action_values(car, game.predictions(car, k + 1)),
                )
                policy = make_policy(f"level{k}:cautious=true")
                policy.reset(agent, config)
                action = policy.act(observation, info)
                assert action == int(np.argmax(worse))
                differs += action != game.first_action(game.level_leaf(car, k))
                checked += 1
    assert checked >= 20 and differs >= 1  # not the level-k action everywhere


def test_two_cautious_level2_cars_pass_where_two_level2_cars_crash():
    env = roundabout_env.parallel_env()
    for seed in (3, 32):  # the encounters of seeds 0-59 where two level-2 cars collide
        plain = run_episode(env, {agent: make_policy("level2") for agent in ("car_0", "car_1")}, seed=seed)
        assert plain.outcome == "collision"
        cautious = run_episode(
            env, {agent: make_policy("level2:cautious=true") for agent in ("car_0", "car_1")}, seed=seed
        )
        assert cautious.outcome == "success"


def test_the_paper_driver_is_not_cautious_and_the_flag_is_checked():
    assert LevelKDriver(2).kind == LEVEL_K and LevelKDriver(2, cautious=True).kind == LEVEL_K_CAUTIOUS
    assert LevelKDriver(2, cautious=True).levels_needed() == LevelKDriver(3).levels_needed()
    with pytest.raises(ValueError, match="cautious must be True or False"):
        make_policy("level2:cautious=1")

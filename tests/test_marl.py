"""The parallel env for multi-agent RL libraries: PettingZoo's max_cycles and state tests, the flat
global state, the absorbing view, RLlib's extra step, and the training reward per car.
tests/test_marl_clients.py runs the libraries themselves."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest
from pettingzoo.test import max_cycles_test, parallel_api_test
from pettingzoo.test.state_test import test_parallel_env as parallel_state_test
from pettingzoo.test.state_test import test_state as aec_state_test
from pettingzoo.test.state_test import test_state_space as state_space_test

import roundabout_env
from roundabout_env import NO_OUTCOME, RESULT_NAMES, Action, Feature
from roundabout_env.absorbing import AbsorbingParallelEnv
from roundabout_env.global_state import STATE_SLOT_SIZE, state_size
from roundabout_env.observations import position_bound
from roundabout_env.training_reward import RewardShaping

MAINTAIN, HARD_BRAKE = int(Action.MAINTAIN), int(Action.HARD_BRAKE)


def random_episode(env, seed: int, action_seed: int = 0):
    """Yield (observations, rewards, terminations, truncations, infos) of every step of a random
    episode of ``env`` reset with ``seed``."""
    env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    while env.agents:
        yield env.step({agent: int(rng.integers(6)) for agent in env.agents})


def _seeded(make, seed):
    """``make(max_cycles=...)`` of an env already reset with ``seed`` and its action spaces seeded:
    PettingZoo's max_cycles_test resets without a seed, and unseeded random play leaves the road
    within 4 steps in about 1 of 13 encounters (the test wants the cars to last 4 steps)."""

    def seeded_make(max_cycles):
        env = make(max_cycles=max_cycles)
        env.reset(seed=seed)
        for k, agent in enumerate(env.possible_agents):
            env.action_space(agent).seed(seed + k)
        return env

    return seeded_make


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pettingzoo_max_cycles_test_passes(seed):
    module = types.SimpleNamespace(
        parallel_env=_seeded(roundabout_env.parallel_env, seed), env=_seeded(roundabout_env.env, seed)
    )
    max_cycles_test(module)


def test_max_cycles_is_the_step_limit():
    env = roundabout_env.parallel_env(max_cycles=7, config={"n_cars": 3})
    assert env.config.max_steps == 7 and env.config.n_cars == 3
    steps = list(random_episode(env, seed=5))
    assert len(steps) <= 7
    assert roundabout_env.raw_env(max_cycles=9).unwrapped.config.max_steps == 9
    assert roundabout_env.parallel_env(max_cycles=50, config={"max_steps": 50}).config.max_steps == 50


@pytest.mark.parametrize("bad", [0, -3, 100_001, 2.5, "10", True])
def test_bad_max_cycles_is_refused(bad):
    with pytest.raises(ValueError, match=r"max_cycles \(the step limit, config max_steps\) must be an int"):
        roundabout_env.parallel_env(max_cycles=bad)


def test_max_cycles_and_a_different_max_steps_are_refused():
    with pytest.raises(ValueError, match=r"max_cycles=20 and config max_steps=50 are two step limits"):
        roundabout_env.parallel_env(max_cycles=20, config={"max_steps": 50})


# -- the global state ------------------------------------------------------------------------------


@pytest.mark.parametrize("n_cars", [1, 2, 4, 8])
def test_state_is_flat_float32_in_its_space_for_any_n(n_cars):
    env = roundabout_env.parallel_env(config={"n_cars": n_cars, "max_steps": 80})
    assert env.state_space.shape == (state_size(n_cars),) == (13 * n_cars,)
    assert env.state_space.dtype == np.float32
    env.reset(seed=2)
    states = [env.state()]
    for _ in random_episode(env, seed=2):
        states.append(env.state())
    for state in states:
        assert state.dtype == np.float32 and state.shape == (13 * n_cars,)
        assert env.state_space.contains(state)
    state_space_test(env)


def test_state_layout_per_car(cfg, place, placed_env):
    """Slot k holds car_k's pose, speed, route progress, current reference, exit arm and presence;
    a car that has left the road has an all-zero slot."""
    step = cfg.v_max * cfg.dt
    leaving = place.arm(
        1, cfg.outer_radius + cfg.exit_reference_distance - 0.5 * step, -cfg.lane_width / 2, 0.0, cfg.v_max
    )
    waiting = place.entry(2, 15.0)
    env, _, infos = placed_env([leaving, waiting], [(0, 1), (2, 3)])
    state, info = env.state(), infos["car_0"]
    for k in range(2):
        slot = state[STATE_SLOT_SIZE * k : STATE_SLOT_SIZE * (k + 1)]
        x, y, heading, v = info["state"][k]
        np.testing.assert_allclose(slot[:5], [x, y, math.cos(heading), math.sin(heading), v], rtol=1e-6)
        route_length = len(env.car_routes[k])
        assert slot[5] == pytest.approx(info["route_index"][k] / route_length)
        np.testing.assert_allclose(slot[6:8], info["current_reference"][k], rtol=1e-6)
        assert slot[8:12].tolist() == [1.0 if arm == info["exit_arm"][k] else 0.0 for arm in range(4)]
        assert slot[12] == 1.0
    env.step({"car_0": MAINTAIN, "car_1": HARD_BRAKE})
    assert env.results["car_0"] == "objective"
    state = env.state()
    assert not state[:STATE_SLOT_SIZE].any()  # car_0 left: zeros, presence 0
    assert state[STATE_SLOT_SIZE + 12] == 1.0 and state[STATE_SLOT_SIZE + 8 + 3] == 1.0


def test_state_space_bounds_are_the_observation_bounds(cfg):
    space = roundabout_env.parallel_env(config={"n_cars": 3}).state_space
    p = position_bound(cfg)
    assert space.high[0] == pytest.approx(p) and space.low[1] == pytest.approx(-p)
    assert space.high[4] == pytest.approx(cfg.v_max) and space.high[12] == 1.0
    np.testing.assert_array_equal(space.high[:13], space.high[13:26])


@pytest.mark.parametrize("n_cars", [2, 4])
def test_pettingzoo_state_tests_pass(n_cars):
    aec_state_test(roundabout_env.env(config={"n_cars": n_cars}), 300, seed=0)
    parallel_state_test(roundabout_env.parallel_env(config={"n_cars": n_cars}), 300)


# -- the end of an episode: RLlib's extra step --------------------------------------------------------


def test_a_last_step_that_terminates_one_car_and_truncates_the_other_can_be_stepped_again(cfg, place):
    """RLlib's ParallelPettingZooEnv sets ``__all__`` from all terminations and from all
    truncations separately, so this last step looks unfinished and it steps once more."""
    step = cfg.v_max * cfg.dt
    env = roundabout_env.parallel_env(max_cycles=1)
    leaving = place.arm(
        1, cfg.outer_radius + cfg.exit_reference_distance - 0.5 * step, -cfg.lane_width / 2, 0.0, cfg.v_max
    )
    env.reset(options={"initial_state": [leaving, place.entry(2, 15.0)], "routes": [(0, 1), (2, 3)]})
    _, _, terminations, truncations, infos = env.step({"car_0": MAINTAIN, "car_1": MAINTAIN})
    assert terminations == {"car_0": True, "car_1": False} and truncations == {"car_0": False, "car_1": True}
    assert not all(terminations.values()) and not all(truncations.values())  # RLlib: not __all__
    assert env.agents == [] and env.outcome == "timeout"
    # RLlib's next step, with the actions it still holds or none: nothing happens, all done
    for actions in ({"car_0": MAINTAIN, "car_1": MAINTAIN}, {}):
        observations, rewards, terminations, truncations, infos = env.step(actions)
        assert observations == rewards == terminations == truncations == infos == {}
        assert all(terminations.values()) and all(truncations.values())  # RLlib: __all__


# -- the absorbing view --------------------------------------------------------------------------------


@pytest.mark.parametrize("n_cars", [2, 4])
def test_absorbing_view_keeps_every_agent_every_step(n_cars):
    env = roundabout_env.parallel_env(absorbing=True, config={"n_cars": n_cars, "max_steps": 120})
    raw = roundabout_env.parallel_env(config={"n_cars": n_cars, "max_steps": 120})
    assert isinstance(env, AbsorbingParallelEnv) and env.unwrapped.config == raw.config
    observations, infos = env.reset(seed=4)
    raw_observations, _ = raw.reset(seed=4)
    assert list(observations) == env.possible_agents == env.agents
    rng = np.random.default_rng(1)
    finished_at = {}
    while env.agents:
        assert env.agents == env.possible_agents
        actions = {agent: int(rng.integers(6)) for agent in env.agents}  # finished cars' ignored
        observations, rewards, terminations, truncations, infos = env.step(actions)
        raw_step = raw.step({agent: actions[agent] for agent in raw.agents})
        assert list(observations) == list(rewards) == list(terminations) == list(infos) == env.possible_agents
        for agent in env.possible_agents:
            done = terminations[agent] or truncations[agent]
            if agent in raw_step[0]:  # still driving, or finishing now: the raw env's values
                np.testing.assert_array_equal(observations[agent], raw_step[0][agent])
                assert rewards[agent] == raw_step[1][agent]
                assert infos[agent]["result"] == raw_step[4][agent]["result"]
                if done:
                    finished_at[agent] = (terminations[agent], truncations[agent], infos[agent]["result"])
            else:  # absorbing: zeros and its own end, repeated
                assert not observations[agent].any() and observations[agent].dtype == np.float32
                assert rewards[agent] == 0.0 and not infos[agent]["features"].any()
                assert (terminations[agent], truncations[agent], infos[agent]["result"]) == finished_at[agent]
                assert set(infos[agent]) == set(raw_step[4][next(iter(raw_step[4]))])
    assert all(terminations[a] or truncations[a] for a in env.possible_agents)
    assert env.agents == [] and raw.agents == [] and infos["car_0"]["outcome"] != NO_OUTCOME
    assert env.step({}) == ({}, {}, {}, {}, {})
    assert env.state().shape == (13 * n_cars,)


def test_absorbing_view_still_refuses_unknown_agents_and_bad_flags():
    env = roundabout_env.parallel_env(absorbing=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="'car_5'"):
        env.step({"car_0": 0, "car_1": 0, "car_5": 0})
    with pytest.raises(ValueError, match="missing action"):
        env.step({"car_0": 0})
    with pytest.raises(ValueError, match="absorbing must be False, True, 'own' or 'end'"):
        roundabout_env.parallel_env(absorbing="yes")
    with pytest.raises(ValueError, match=r"done must be one of \('own', 'end'\)"):
        AbsorbingParallelEnv(roundabout_env.parallel_env(), done="never")


def test_absorbing_view_with_done_at_the_end_ends_every_agent_at_once():
    """done="end": no agent is done before the last car finishes; then each has its own flags,
    as in the "own" view of the same episode."""
    own = roundabout_env.parallel_env(absorbing=True, config={"n_cars": 4, "max_steps": 120})
    end = roundabout_env.parallel_env(absorbing="end", config={"n_cars": 4, "max_steps": 120})
    steps_own = list(random_episode(own, seed=6))
    steps_end = list(random_episode(end, seed=6))
    assert len(steps_own) == len(steps_end)
    assert any(any(step[2].values()) or any(step[3].values()) for step in steps_own[:-1])  # cars left early
    for step in steps_end[:-1]:
        assert not any(step[2].values()) and not any(step[3].values())
    assert steps_end[-1][2] == steps_own[-1][2] and steps_end[-1][3] == steps_own[-1][3]
    for a, b in zip(steps_own, steps_end):
        assert a[1] == b[1]


def test_raw_env_still_passes_the_parallel_api_test():
    parallel_api_test(roundabout_env.parallel_env(config={"n_cars": 3}), num_cycles=300)


# -- the training reward per car ---------------------------------------------------------------------


@pytest.mark.parametrize("n_cars", [2, 4])
def test_training_reward_per_car_is_the_single_agent_formula(n_cars, cfg):
    """reward="training": each car's (R − 5·φ3_prev + 500·1{objective} − 1000·1{other end})·0.01,
    with φ3_prev = φ3 at its first step, from the paper-reward run of the same episode."""
    paper = roundabout_env.parallel_env(config={"n_cars": n_cars, "max_steps": 150})
    training = roundabout_env.parallel_env(config={"n_cars": n_cars, "max_steps": 150}, reward="training")
    assert training.reward_shaping == RewardShaping()
    previous = {}
    ends = set()
    for step_paper, step_training in zip(random_episode(paper, seed=7), random_episode(training, seed=7)):
        _, rewards, terminations, truncations, infos = step_paper
        assert set(step_training[1]) == set(rewards)
        for agent, reward in rewards.items():
            phi3 = infos[agent]["features"][Feature.DISTANCE]
            result = RESULT_NAMES[infos[agent]["result"]]
            expected = (
                reward
                - 5.0 * previous.get(agent, phi3)
                + 500.0 * (result == "objective")
                - 1000.0 * (result not in (None, "objective"))
            ) * 0.01
            assert step_training[1][agent] == pytest.approx(expected, rel=1e-12, abs=1e-12)
            previous[agent] = phi3
            if result is not None:
                ends.add(result)
    assert ends  # the episode ended cars
    # the same per-step scale as the single-agent training reward: small, not −300 per step
    assert abs(step_training[1][agent]) < 50


def test_reward_option_is_checked():
    with pytest.raises(ValueError, match="reward must be 'paper', 'training'"):
        roundabout_env.parallel_env(reward="shaped")
    with pytest.raises(ValueError, match="scale must be > 0"):
        roundabout_env.parallel_env(reward=RewardShaping(scale=0.0))
    custom = roundabout_env.parallel_env(reward=RewardShaping(objective_bonus=100.0, progress=False))
    assert custom.reward_shaping.objective_bonus == 100.0 and not custom.reward_shaping.progress


def test_the_aec_form_of_the_absorbing_view_plays_to_the_last_car():
    env = roundabout_env.env(absorbing="end", config={"n_cars": 3, "max_steps": 60})
    env.reset(seed=2)
    for _agent in env.agent_iter():
        _, _, terminated, truncated, _ = env.last()
        env.step(None if terminated or truncated else MAINTAIN)
    assert None not in env.unwrapped.results.values() and env.unwrapped.outcome is not None

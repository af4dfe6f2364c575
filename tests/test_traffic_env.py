"""The two faces of continuous traffic: the PettingZoo parallel env with agents joining and
leaving (roundabout_env/traffic_env.py) and its global state, and the Gymnasium view of one ego
among the stream (roundabout_env/traffic_gym_env.py, roundabout_env/RoundaboutTraffic-v0)."""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pytest

with warnings.catch_warnings():  # pettingzoo.test imports an env through PettingZoo's deprecated API
    warnings.filterwarnings("ignore", message="The old environment creation API", category=DeprecationWarning)
    from pettingzoo.test.state_test import test_parallel_env as parallel_state_test
    from pettingzoo.test.state_test import test_state as aec_state_test
    from pettingzoo.test.state_test import test_state_space as state_space_test

import roundabout_env
from roundabout_env.global_state import STATE_SLOT_SIZE
from roundabout_env.observations import OBS_SIZE, SLOT_SIZE
from roundabout_env.traffic_env import traffic_parallel_env

HALF_AGENTS = {"flow": 600.0, "duration": 60.0, "mix": (("agent", 0.5), ("gap-acceptance", 0.5))}
GAP_ONLY = {"flow": 600.0, "duration": 120.0, "mix": (("gap-acceptance", 1.0),)}


def test_parallel_api_test_passes_with_agents_joining_and_leaving():
    from pettingzoo.test import parallel_api_test

    env = traffic_parallel_env(HALF_AGENTS)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(env, num_cycles=1000)
    # the one warning: the names a run can have (possible_agents) are more than the cars it had
    assert {str(w.message) for w in caught} <= {
        "No agents present but not all possible_agents are terminated or truncated"
    }


def test_each_name_is_one_vehicle_for_one_stretch_and_only_agent_cars_are_agents():
    env = traffic_parallel_env(HALF_AGENTS)
    observations, infos = env.reset(seed=2)
    seen: dict[str, list[int]] = {}
    step = 0
    while env.agents:
        for agent in env.agents:
            seen.setdefault(agent, []).append(step)
        actions = {agent: 1 for agent in env.agents}
        observations, rewards, terminations, truncations, infos = env.step(actions)
        assert set(observations) == set(rewards) == set(terminations) == set(infos)
        for agent, info in infos.items():
            assert agent == f"car_{info['vehicle']}"
            assert env.sim.vehicles[info["vehicle"]].driver == "agent"
        step += 1
    assert len(seen) >= 8
    for agent, steps in seen.items():
        assert steps == list(range(steps[0], steps[-1] + 1)), f"{agent} left and came back"
    drivers = {v.driver for v in env.sim.vehicles if v.entered is not None}
    assert drivers == {"agent", "gap-acceptance"}
    assert env.step({}) == ({}, {}, {}, {}, {})


def test_the_observation_holds_the_nearest_cars_padded_with_presence_flags():
    env = traffic_parallel_env(HALF_AGENTS, observed=3)
    observations, _ = env.reset(seed=0)
    assert env.observation_space("car_5").shape == (OBS_SIZE + 2 * SLOT_SIZE,)
    counts = set()
    while env.agents:
        for agent, observation in observations.items():
            if agent not in env.agents:
                continue
            assert env.observation_space(agent).contains(observation)
            row = env.sim.vehicles[int(agent[4:])].row
            others = int(env.traffic.active[0].sum()) - 1
            present = [observation[10]] + [observation[OBS_SIZE + SLOT_SIZE * s + 5] for s in range(2)]
            assert present == [1.0] * min(others, 3) + [0.0] * (3 - min(others, 3))
            for slot in range(min(others, 3), 3):
                if slot:
                    base = OBS_SIZE + SLOT_SIZE * (slot - 1)
                    assert not observation[base : base + SLOT_SIZE].any()
            poses = env.traffic.poses[0]
            gaps = sorted(
                np.hypot(*(poses[k, :2] - poses[row, :2]))
                for k in np.flatnonzero(env.traffic.active[0])
                if k != row
            )
            if gaps:  # slot 1 is the nearest car, its offset in the ego's frame
                assert np.hypot(observation[11], observation[12]) == pytest.approx(gaps[0], abs=1e-3)
            counts.add(min(others, 3))
        observations, *_ = env.step({agent: 0 for agent in env.agents})
    assert 3 in counts and min(counts) < 3  # full slots and padded ones both seen


def test_a_mix_without_agents_is_refused_by_the_parallel_env_and_one_with_agents_by_the_gym_view():
    with pytest.raises(ValueError, match=r"has no 'agent' share"):
        traffic_parallel_env(GAP_ONLY)
    with pytest.raises(ValueError, match=r"holds 'agent'"):
        gymnasium.make(roundabout_env.TRAFFIC_ENV_ID, arrivals=HALF_AGENTS)
    with pytest.raises(ValueError, match=r"warmup must be a time in \[0, duration = 120\) s, got 200"):
        gymnasium.make(roundabout_env.TRAFFIC_ENV_ID, arrivals=GAP_ONLY, warmup=200)


def test_the_gym_view_passes_gymnasiums_and_sb3s_checkers_and_replays_by_seed():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(roundabout_env.TRAFFIC_ENV_ID, arrivals=GAP_ONLY)
    check_env(env.unwrapped)
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    sb3_check_env(env.unwrapped)

    def episode(seed):
        observation, info = env.reset(seed=seed)
        assert info["time"] >= 30.0  # the ego arrives after the warm-up, among traffic
        trace = [observation]
        done = False
        while not done:
            observation, reward, terminated, truncated, info = env.step(1)
            trace.append(observation)
            done = terminated or truncated
        return np.array(trace), info["result"]

    first, again = episode(4), episode(4)
    np.testing.assert_array_equal(first[0], again[0])
    assert first[1] == again[1] in roundabout_env.RESULT_NAMES


def test_ppo_trains_on_the_gym_view():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    env = gymnasium.make(roundabout_env.TRAFFIC_ENV_ID, arrivals=GAP_ONLY)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(128)
    assert model.num_timesteps >= 128


# -- the global state ------------------------------------------------------------------------------


def test_the_global_state_has_one_slot_per_possible_agent_laid_out_as_the_encounters():
    env = traffic_parallel_env(HALF_AGENTS)
    vehicles = len(env.possible_agents)
    assert env.state_space.shape == (STATE_SLOT_SIZE * vehicles,) and env.state_space.dtype == np.float32
    with pytest.raises(RuntimeError, match="before reset"):
        env.state()
    observations, infos = env.reset(seed=1)
    sim, seen_others, left = env.sim, set(), set()
    while env.agents:
        state = env.state()
        assert state.dtype == np.float32 and env.state_space.contains(state)
        slots = state.reshape(vehicles, STATE_SLOT_SIZE)
        t = sim.traffic
        on_road = {int(sim.row_vehicle[row]): int(row) for row in np.flatnonzero(t.active[0])}
        assert set(np.flatnonzero(slots[:, 12])) == set(on_road)  # presence: the cars on the road
        for v, row in on_road.items():
            x, y, heading, speed = t.poses[0, row]
            np.testing.assert_allclose(
                slots[v, :5], [x, y, math.cos(heading), math.sin(heading), speed], rtol=1e-6, atol=1e-6
            )
            index, length = t.route_index[0, row], t.route_length[0, row]
            assert slots[v, 5] == pytest.approx(min(index, length) / length)
            np.testing.assert_allclose(slots[v, 6:8], t.routes[0, row, min(index, length - 1), :2], rtol=1e-6)
            assert slots[v, 8:12].tolist() == [float(arm == sim.vehicles[v].exit_arm) for arm in range(4)]
            if sim.vehicles[v].driver != "agent":
                seen_others.add(v)  # the mix's cars have their slots too
        for agent in env.agents:  # an agent's slot is its car's: slot v of car_v
            v = infos[agent]["vehicle"]
            assert agent == f"car_{v}" and slots[v, 12] == 1.0
        waiting_or_gone = [v for v in range(vehicles) if v not in on_road]
        assert not slots[waiting_or_gone].any()
        left.update(v.index for v in sim.vehicles if v.result is not None)
        observations, rewards, terminations, truncations, infos = env.step({agent: 1 for agent in env.agents})
    assert seen_others and left  # cars of the mix were in the state; cars that left are all zeros


def test_pettingzoo_state_tests_pass_and_the_state_replays_by_seed():
    from pettingzoo.utils.conversions import parallel_to_aec

    state_space_test(traffic_parallel_env(HALF_AGENTS))
    parallel_state_test(traffic_parallel_env(HALF_AGENTS))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        aec_state_test(parallel_to_aec(traffic_parallel_env(HALF_AGENTS)), 1000)
    # the one warning: after the run's last step every car has left the road (timeout), all zeros
    assert {str(w.message) for w in caught} <= {"State numpy array is all zeros."}

    def states(seed):
        env = traffic_parallel_env(HALF_AGENTS)
        env.reset(seed=seed)
        trace = [env.state()]
        while env.agents and len(trace) < 60:
            env.step({agent: 2 for agent in env.agents})
            trace.append(env.state())
        return np.array(trace)

    np.testing.assert_array_equal(states(5), states(5))
    assert not np.array_equal(states(5), states(6))

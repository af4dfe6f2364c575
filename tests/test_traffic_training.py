"""Training the ego of the traffic view (``roundabout train-rl --env traffic``): the run's files,
the model driving the view, the success flag, the input layer on traffic observations and the
refusal of a model in the other kind of env."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import roundabout_env
from agents import make_policy, run_episode
from agents.cli import main
from agents.registry import make_driver

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from agents.rl.features import RoundaboutFeatures, own_frame_values
from agents.rl.settings import TrainSettings
from agents.rl.training import train
from agents.rl.training_env import TrainingReward, make_training_env

#: Gap-acceptance traffic, the fast driver (tests/test_traffic_env.py's GAP_ONLY flow and mix).
GAP_FLOW, GAP_MIX = 600.0, "gap-acceptance"
GAP_ARRIVALS = {"flow": GAP_FLOW, "duration": 300.0, "mix": ((GAP_MIX, 1.0),)}


@pytest.fixture(scope="module")
def traffic_run(tmp_path_factory):
    """A tiny PPO run on the traffic view: 256 steps on two copies, evaluated twice on 2 runs."""
    out = tmp_path_factory.mktemp("traffic_ppo")
    settings = TrainSettings(
        env="traffic",
        traffic_flow=GAP_FLOW,
        traffic_mix=GAP_MIX,
        vec_env="dummy",
        n_envs=2,
        timesteps=256,
        eval_freq=128,
        eval_episodes=2,
        checkpoint_freq=0,
        demo_episodes=0,
        net_arch=(32, 32),
        progress_bar=False,
        verbose=0,
        algo_kwargs={"n_steps": 64, "batch_size": 64},
    )
    return out, train(settings, out)


def test_a_traffic_run_writes_its_files_and_its_model_says_what_made_it(traffic_run):
    out, summary = traffic_run
    for name in ("model.zip", "best_model.zip", "eval.csv", "train.json"):
        assert (out / name).is_file(), name
    lines = (out / "eval.csv").read_text().splitlines()
    assert lines[0] == "timesteps,success_rate,mean_training_return,mean_episode_length" and len(lines) == 3
    assert summary["timesteps_done"] >= 256 and summary["steps_per_second"] > 0
    assert json.loads((out / "train.json").read_text())["settings"]["env"] == "traffic"

    policy = make_policy("sb3", path=out / "model.zip")
    meta = policy.metadata
    assert meta["env"] == "traffic" and meta["opponent"] is None and meta["observed"] == 8
    assert meta["arrivals"]["flow"] == [GAP_FLOW] * 4 and meta["arrivals"]["mix"] == [[GAP_MIX, 1.0]]
    assert set(meta["versions"]) == {"roundabout_env", "stable_baselines3", "torch", "gymnasium"}
    env = gym.make(roundabout_env.TRAFFIC_ENV_ID, arrivals=meta["arrivals"])
    assert meta["config_hash"] == env.unwrapped.config.config_hash()
    assert policy.model.observation_space.shape == env.observation_space.shape == (25 + 14 * 7,)


def test_the_traffic_model_drives_the_view_to_the_end_of_an_episode(traffic_run):
    out, _ = traffic_run
    policy = make_policy("sb3", path=out / "model.zip")
    env = gym.make(roundabout_env.TRAFFIC_ENV_ID, arrivals=policy.metadata["arrivals"])
    observation, info = env.reset(seed=4)
    with pytest.raises(RuntimeError, match=r"act\(\) before reset"):
        policy.act(observation, info)
    policy.reset("ego", env.unwrapped.config, seed=4)
    actions, done = [], False
    while not done:
        actions.append(policy.act(observation, info))
        expected, _ = policy.model.predict(observation, deterministic=True)
        assert actions[-1] == int(expected)
        observation, reward, terminated, truncated, info = env.step(actions[-1])
        done = terminated or truncated
    assert info["result"] in roundabout_env.RESULT_NAMES and all(0 <= a < 6 for a in actions)
    with pytest.raises(ValueError, match=r"observation must have shape \(123,\)"):
        policy.act(observation[:25], info)


def test_a_traffic_model_is_refused_on_the_encounter_env_and_an_encounter_model_in_traffic(traffic_run):
    out, _ = traffic_run
    traffic_model = make_policy("sb3", path=out / "model.zip")
    encounter = gym.make(roundabout_env.ENV_ID, opponent="level0")
    with pytest.raises(
        ValueError, match="trained as the ego of roundabout_env/RoundaboutTraffic-v0.*n_cars = 2"
    ):
        traffic_model.reset("car_0", encounter.unwrapped.config, seed=0)
    with pytest.raises(ValueError, match="trained as the ego of roundabout_env/RoundaboutTraffic-v0"):
        run_episode(
            roundabout_env.parallel_env(), {"car_0": traffic_model, "car_1": make_policy("level0")}, seed=0
        )
    with pytest.raises(ValueError, match="trained as the ego of roundabout_env/RoundaboutTraffic-v0"):
        make_driver("sb3", path=out / "model.zip").bind(4, encounter.unwrapped.config)

    traffic = gym.make(roundabout_env.TRAFFIC_ENV_ID, arrivals=GAP_ARRIVALS)
    shipped = make_policy("ppo")
    with pytest.raises(
        ValueError,
        match="two-car observations.*car_0 of an encounter of roundabout_env/Roundabout-v0.*--env traffic",
    ):
        shipped.reset("car_0", traffic.unwrapped.config, seed=0)
    with pytest.raises(ValueError, match="two-car observations.*n_cars = 24"):
        shipped.reset("ego", traffic.unwrapped.config, seed=0)


def test_a_traffic_model_on_another_traffic_road_is_refused_unless_allowed(traffic_run):
    out, _ = traffic_run
    other = gym.make(roundabout_env.TRAFFIC_ENV_ID, arrivals=GAP_ARRIVALS, config={"deadlock_steps": 40})
    with pytest.raises(ValueError, match="trained on another RoundaboutConfig.*--env traffic"):
        make_policy("sb3", path=out / "model.zip").reset("ego", other.unwrapped.config)
    with pytest.warns(UserWarning, match="expect it to drive worse"):
        make_policy("sb3", path=out / "model.zip", allow_other_config=True).reset(
            "ego", other.unwrapped.config
        )


def _gap_acceptance_ego(env):
    """An action function driving the view's ego as a gap-acceptance car of the traffic would be
    (the driver bound to the view's road, its car reset in the ego's row)."""
    sim = env.unwrapped.sim
    driver = make_driver("gap-acceptance")
    driver.bind(1, sim.config)
    row = env.unwrapped._ego.row
    driver.reset_car(0, row, 0)
    mask = np.zeros((1, sim.capacity), dtype=bool)
    mask[0, row] = True
    out = np.full((1, sim.capacity), -1, dtype=np.int64)

    def act():
        driver.act(sim.traffic, mask, out)
        return int(out[0, row])

    return act


def test_is_success_is_true_exactly_when_the_ego_reached_its_objective():
    env = make_training_env(arrivals=GAP_ARRIVALS)
    assert isinstance(env, TrainingReward)
    ends = {}
    for seed in range(12):
        env.reset(seed=seed)
        act = _gap_acceptance_ego(env) if seed % 2 else None  # odd runs driven, even ones at random
        rng = np.random.default_rng(seed)
        done = False
        while not done:
            action = act() if act else int(rng.integers(6))
            observation, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            assert ("is_success" in info) == done
        assert "outcome" not in info  # the view's info: its success is the ego's result
        assert info["is_success"] == (info["result"] == "objective")
        ends.setdefault(info["result"], []).append(info["is_success"])
    assert "objective" in ends and len(ends) >= 2, ends  # both kinds of end seen


def test_the_input_layer_takes_a_traffic_observation_and_reads_its_first_25_values():
    env = gym.make(roundabout_env.TRAFFIC_ENV_ID, arrivals=GAP_ARRIVALS)
    observation, _ = env.reset(seed=1)
    for _ in range(8):
        observation, *_ = env.step(1)
    assert observation[25 + 5] == 1.0  # a second other car is observed (its slot's presence flag)
    layer = RoundaboutFeatures(env.observation_space)
    assert layer.features_dim == 123 + RoundaboutFeatures.EXTRA
    features = layer(torch.as_tensor(observation[None]))[0].numpy()
    bound = np.maximum(np.abs(env.observation_space.low), np.abs(env.observation_space.high))
    np.testing.assert_allclose(features[:123], observation / np.where(bound == 0, 1.0, bound), rtol=1e-6)
    assert np.all(np.abs(features[:123]) <= 1.0)
    # the own-frame values are those of the two-car layout's first 25 values (own car, nearest car)
    two_car = gym.spaces.Box(env.observation_space.low[:25], env.observation_space.high[:25])
    first = RoundaboutFeatures(two_car)(torch.as_tensor(observation[None, :25]))[0].numpy()
    np.testing.assert_array_equal(features[123:], first[25:])
    np.testing.assert_array_equal(
        features[123:], own_frame_values(torch.as_tensor(observation[None]), layer.position_bound)[0].numpy()
    )
    for space in (
        gym.spaces.Box(-1.0, 1.0, (30,)),
        gym.spaces.Box(-1.0, 1.0, (25, 2)),
        gym.spaces.Discrete(3),
    ):
        with pytest.raises(ValueError, match="RoundaboutFeatures needs the roundabout's observations"):
            RoundaboutFeatures(space)


def test_train_rl_refuses_the_encounter_only_parts_for_traffic(tmp_path, capsys):
    base = ["train-rl", "--env", "traffic", "--timesteps", "64", "--out", str(tmp_path / "run")]
    assert main(base) == 2
    assert "--vec-env dummy" in capsys.readouterr().err
    assert main([*base, "--vec-env", "dummy"]) == 2
    assert "--demo-episodes 0" in capsys.readouterr().err
    good = [*base, "--vec-env", "dummy", "--demo-episodes", "0"]
    assert main([*good, "--traffic-mix", "level1=zero"]) == 2
    assert "--traffic-mix" in capsys.readouterr().err
    assert main([*good, "--traffic-flow", "-5"]) == 2
    assert "ArrivalConfig.flow" in capsys.readouterr().err
    assert main([*good, "--traffic-mix", "agent=1"]) == 2
    assert "'agent'" in capsys.readouterr().err
    assert not (tmp_path / "run" / "model.zip").exists()

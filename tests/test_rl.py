"""RL baselines: training, saved models as policies, the training reward and the input layer."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import zipfile

import gymnasium as gym
import numpy as np
import pytest

import roundabout_env
from agents import make_policy, policy_names, run_episode
from agents.cli import main
from agents.media.plots import read_eval_curve
from agents.shipped_models import SB3_MODELS, SHIPPED_MODELS

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

from agents.rl.features import RoundaboutFeatures
from agents.rl.model_file import shipped_model_path
from agents.rl.settings import OPPONENTS, TrainSettings
from agents.rl.training import train
from agents.rl.training_env import TrainingReward


@pytest.mark.slow
def test_ppo_trains_saves_loads_and_drives_an_episode(tmp_path):
    settings = TrainSettings(
        algo="ppo",
        timesteps=2048,
        opponent="random",
        seed=3,
        n_envs=2,
        eval_freq=1024,
        eval_episodes=2,
        checkpoint_freq=1024,
        demo_episodes=0,
        net_arch=(64, 64),
        progress_bar=False,
        verbose=0,
    )
    summary = train(settings, tmp_path / "run")
    run = tmp_path / "run"
    for name in ("model.zip", "best_model.zip", "eval.csv", "train.json"):
        assert (run / name).is_file(), name
    assert list((run / "checkpoints").glob("ppo_*_steps.zip"))
    assert summary["timesteps_done"] >= 2048 and summary["steps_per_second"] > 0
    lines = (run / "eval.csv").read_text().splitlines()
    assert lines[0] == "timesteps,success_rate,mean_training_return,mean_episode_length" and len(lines) == 3
    assert 0.0 <= summary["last_eval"]["success_rate"] <= 1.0
    assert json.loads((run / "train.json").read_text())["settings"]["algo"] == "ppo"

    steps, success, episodes = read_eval_curve(run)
    assert steps.tolist() == [int(line.split(",")[0]) for line in lines[1:]] and episodes == 2
    assert success.tolist() == [e["success_rate"] for e in summary["evaluations"]]
    assert (
        main(
            ["plot-training", f"ppo={run}", "--reference", "adaptive=0.977", "--out", str(tmp_path / "c.png")]
        )
        == 0
    )
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(FileNotFoundError, match="no evaluation table.*nowhere"):
        read_eval_curve(tmp_path / "nowhere")
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="bad.csv.*timesteps,success_rate"):
        read_eval_curve(tmp_path / "bad.csv")

    policy = make_policy("sb3", path=run / "model.zip")
    assert policy.metadata["algo"] == "ppo" and policy.metadata["opponent"] == "random"
    env = roundabout_env.parallel_env()
    result = run_episode(env, {"car_0": policy, "car_1": make_policy("level0")}, seed=5)
    assert result.outcome in roundabout_env.OUTCOMES
    assert all(0 <= a < 6 for a in result.actions["car_0"])
    again = run_episode(
        env, {"car_0": make_policy("sb3", path=run / "model.zip"), "car_1": make_policy("level0")}, seed=5
    )
    assert again.actions == result.actions  # deterministic greedy actions
    assert policy.metadata["config_hash"] == env.config.config_hash()
    with pytest.raises(ValueError, match="trained on another RoundaboutConfig.*retrain"):
        policy.reset("car_0", env.config.replace(horizon=4))  # e.g. the defaults before issue 9
    lenient = make_policy("sb3", path=run / "model.zip", allow_other_config=True)
    with pytest.warns(UserWarning, match="trained on another RoundaboutConfig"):
        lenient.reset("car_0", env.config.replace(max_steps=150))


@pytest.mark.slow
def test_dqn_with_a_dagger_warm_start_trains_and_loads(tmp_path):
    settings = TrainSettings(
        algo="dqn",
        timesteps=300,
        opponent="random",
        seed=1,
        n_envs=1,
        vec_env="dummy",
        eval_freq=0,
        checkpoint_freq=0,
        demo_episodes=2,
        dagger_rounds=1,
        demo_epochs=2,
        teacher="level0",
        progress_bar=False,
        verbose=0,
        algo_kwargs={"learning_starts": 100},
    )
    summary = train(settings, tmp_path)
    warm = summary["warm_start"]
    assert warm["teacher"] == "level0" and len(warm["rounds"]) == 2
    assert warm["rounds"][1]["transitions"] > warm["rounds"][0]["transitions"] > 0
    assert warm["replay_buffer_transitions"] == warm["rounds"][1]["transitions"]
    policy = make_policy("sb3", path=tmp_path / "model.zip")
    assert policy.metadata["algo"] == "dqn" and policy.metadata["warm_start"]["teacher"] == "level0"
    result = run_episode(
        roundabout_env.parallel_env(), {"car_0": policy, "car_1": make_policy("random")}, seed=2
    )
    assert result.outcome in roundabout_env.OUTCOMES


@pytest.mark.parametrize("name", SB3_MODELS)
def test_shipped_models_load_from_package_data_and_act(name):
    policy = make_policy(name)
    assert policy.name == name and policy.metadata["opponent"] == "mixed"
    assert shipped_model_path(name).stat().st_size < 5 * 2**20
    env = gym.make(roundabout_env.ENV_ID, opponent="level0")
    observation, info = env.reset(seed=0)
    policy.reset("car_0", env.unwrapped.config, seed=0)
    action = policy.act(observation, info)
    assert isinstance(action, int) and 0 <= action < 6
    assert {"sb3", "ppo", "dqn"} <= set(policy_names())


@pytest.mark.slow
@pytest.mark.parametrize("name", SB3_MODELS)
def test_shipped_models_reach_their_measured_success_rate(name):
    """The floor of each shipped model and the measurement behind it: agents/shipped_models.py."""
    env = roundabout_env.parallel_env()
    outcomes = [
        run_episode(env, {"car_0": make_policy(name), "car_1": make_policy("mixed")}, seed=seed).outcome
        for seed in range(20)
    ]
    assert outcomes.count("success") >= SHIPPED_MODELS[name].success_floor, outcomes


def test_missing_model_file_is_a_clear_error(tmp_path):
    missing = tmp_path / "nope.zip"
    with pytest.raises(FileNotFoundError, match="no stable-baselines3 model file at .*nope.zip"):
        make_policy("sb3", path=missing)


def test_corrupt_model_files_are_clear_errors(tmp_path):
    garbage = tmp_path / "garbage.zip"
    garbage.write_bytes(b"this is not a zip file")
    with pytest.raises(ValueError, match="not a stable-baselines3 model file"):
        make_policy("sb3", path=garbage)
    empty = tmp_path / "empty.zip"
    with zipfile.ZipFile(empty, "w") as archive:
        archive.writestr("readme.txt", "hello")
    with pytest.raises(ValueError, match="not a stable-baselines3 model file"):
        make_policy("sb3", path=empty)
    broken = tmp_path / "broken.zip"  # a PPO 'data' entry but no parameters
    with zipfile.ZipFile(shipped_model_path("ppo")) as source, zipfile.ZipFile(broken, "w") as archive:
        archive.writestr("data", source.read("data"))
    with pytest.raises(ValueError, match="could not be loaded as a stable-baselines3 PPO model"):
        make_policy("sb3", path=broken)


def test_sb3_policy_needs_a_path_and_unknown_names_list_the_known_ones():
    with pytest.raises(ValueError, match="needs path=FILE"):
        make_policy("sb3")
    with pytest.raises(ValueError, match=r"unknown policy 'ppo3'.*'dqn'.*'ppo'.*'sb3'"):
        make_policy("ppo3")


def test_eval_csv_keeps_every_digit_of_the_step_count():
    from agents.rl.training import eval_csv_line

    row = {
        "timesteps": 1_099_648,
        "success_rate": 0.88,
        "mean_training_return": 9.564081,
        "mean_episode_length": 55.875,
    }
    assert eval_csv_line(row) == "1099648,0.88,9.56408,55.875"


def test_training_reward_is_progress_plus_the_paper_terms():
    base = gym.make(roundabout_env.ENV_ID, opponent="level0")
    wrapped = TrainingReward(
        gym.make(roundabout_env.ENV_ID, opponent="level0"),
        objective_bonus=500.0,
        failure_penalty=1000.0,
        scale=0.01,
    )
    base.reset(seed=11)
    wrapped.reset(seed=11)
    w = np.array(base.unwrapped.config.weights)
    previous = None
    for step in range(200):
        action = [1, 0, 0, 4, 1][step % 5]
        _, reward, terminated, truncated, info = base.step(action)
        _, shaped, wterminated, wtruncated, winfo = wrapped.step(action)
        phi = info["features"]
        assert math.isclose(reward, float(w @ phi), rel_tol=1e-9, abs_tol=1e-9)
        expected = reward - w[2] * (phi[2] if previous is None else previous)
        if "result" in info:
            expected += 500.0 if info["result"] == "objective" else -1000.0
        assert math.isclose(shaped, 0.01 * expected, rel_tol=1e-9, abs_tol=1e-9)
        previous = phi[2]
        assert (terminated, truncated) == (wterminated, wtruncated)
        if terminated or truncated:
            assert winfo["is_success"] == (info["outcome"] == "success")
            break
    else:
        pytest.fail("episode did not end")
    with pytest.raises(ValueError, match="scale must be > 0"):
        TrainingReward(base, scale=0.0)


def test_input_layer_scales_and_adds_own_frame_values():
    import torch

    space = roundabout_env.RoundaboutParallelEnv().observation_space("car_0")
    layer = RoundaboutFeatures(space)
    assert layer.features_dim == 34
    obs = np.zeros(25, dtype=np.float32)
    obs[0:5] = (20.0, 0.0, 0.0, 1.0, 3.0)  # at (20, 0) heading north
    obs[13:15] = (20.0, 5.0)  # reference 5 m ahead
    obs[5:11] = (20.0, 10.0, -1.0, 0.0, 2.0, 1.0)  # other car 10 m ahead heading west
    obs[11:13] = (10.0, 0.0)
    out = layer(torch.as_tensor(obs[None])).numpy()[0]
    high = space.high
    bound = np.maximum(np.abs(space.low), high)
    assert np.all(bound > 0)
    assert np.allclose(out[:25], obs / bound, atol=1e-6)
    assert np.allclose(out[25:27], (np.tanh(1.0), 0.0), atol=1e-6)  # reference ahead
    assert np.allclose(out[27:29], (0.0, 20.0 / high[0]), atol=1e-6)  # centre to the left
    assert math.isclose(out[29], 20.0 / high[0], rel_tol=1e-6)
    assert np.allclose(out[30:32], (0.0, 1.0), atol=1e-6)  # other heads 90° to the left of own
    assert np.allclose(out[32:34], (np.tanh(1.0), 0.0), atol=1e-6)
    assert np.all(np.abs(out) <= 1.0 + 1e-6)


def test_train_settings_are_validated(tmp_path):
    with pytest.raises(ValueError, match="algo must be one of"):
        TrainSettings(algo="sac").validate()
    with pytest.raises(ValueError, match="timesteps must be an integer >= 1"):
        TrainSettings(timesteps=0).validate()
    with pytest.raises(ValueError, match="vec_env"):
        TrainSettings(vec_env="ray").validate()
    with pytest.raises(ValueError, match="threads"):
        TrainSettings(threads=0).validate()
    with pytest.raises(ValueError, match="unknown policy 'nobody'"):
        train(TrainSettings(opponent="nobody", timesteps=10), tmp_path / "run")
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_batched_training_reward_and_sb3_adapter_match_the_single_env():
    """Each copy of the SB3 adapter over the vector env gets the single training env's shaped
    rewards, dones, terminal observations and is_success, autoresets included."""
    from agents.rl.training_env import make_training_env
    from agents.rl.vec_env import make_batched_training_env

    seeds = (4, 5, 6)
    venv = make_batched_training_env(len(seeds), opponent="level1")
    venv.seed(seeds[0])
    observations = venv.reset()
    singles = [make_training_env(opponent="level1") for _ in seeds]
    expected = [env.reset(seed=seed)[0] for env, seed in zip(singles, seeds)]
    np.testing.assert_array_equal(observations, expected)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(150):
        actions = np.where(rng.random(len(seeds)) < 0.5, 0, rng.integers(0, 6, size=len(seeds)))
        observations, rewards, dones, infos = venv.step(actions)
        for i, env in enumerate(singles):
            observation, reward, terminated, truncated, info = env.step(int(actions[i]))
            assert rewards[i] == np.float32(reward) and dones[i] == (terminated or truncated)
            if dones[i]:
                ends += 1
                np.testing.assert_array_equal(infos[i]["terminal_observation"], observation)
                assert infos[i]["is_success"] == info["is_success"]
                assert infos[i]["TimeLimit.truncated"] == (truncated and not terminated)
                observation, _ = env.reset()
            np.testing.assert_array_equal(observations[i], observation)
    assert ends >= len(seeds)
    venv.close()


#: The flags of ``roundabout train-rl`` and their defaults: public API (README), generated from
#: the fields of TrainSettings.
TRAIN_RL_DEFAULTS = {
    "--algo": "ppo",
    "--timesteps": 100_000,
    "--env": "encounter",
    "--traffic-flow": 300.0,
    "--traffic-mix": "level1=0.4,level2=0.3,adaptive=0.2,gap-acceptance=0.1",
    "--opponent": "mixed",
    "--seed": 0,
    "--n-envs": 64,
    "--vec-env": "batched",
    "--threads": 2,
    "--eval-freq": 10_000,
    "--eval-episodes": 20,
    "--checkpoint-freq": 50_000,
    "--learning-rate": 1e-4,
    "--gamma": 0.99,
    "--net-arch": (256, 256),
    "--objective-bonus": 500.0,
    "--failure-penalty": 1000.0,
    "--reward-scale": 0.01,
    "--paper-reward": True,  # the flag turns progress_reward off
    "--demo-episodes": 100,
    "--teacher": "level1",
    "--demo-epochs": 30,
    "--dagger-rounds": 3,
    "--no-progress-bar": True,
    "--out": "runs/rl",
}


def train_rl_parser():
    import argparse

    from agents.cli import build_parser

    (commands,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return commands.choices["train-rl"]


def test_train_rl_flags_are_the_settings_fields_with_their_defaults():
    from agents.dataclass_options import dataclass_from_args

    parser = train_rl_parser()
    flags = {a.option_strings[0]: a for a in parser._actions if a.option_strings and a.dest != "help"}
    assert list(flags) == [f for f in TRAIN_RL_DEFAULTS if f != "--out"] + ["--out"]
    for flag, default in TRAIN_RL_DEFAULTS.items():
        assert flags[flag].default == default, flag
    assert flags["--opponent"].choices == flags["--teacher"].choices == OPPONENTS
    assert dataclass_from_args(TrainSettings, parser.parse_args([])) == TrainSettings()
    args = parser.parse_args(
        [
            "--paper-reward",
            "--no-progress-bar",
            "--net-arch",
            "64,32",
            "--teacher",
            "level2",
            "--gamma",
            "0.9",
        ]
    )
    chosen = dataclass_from_args(TrainSettings, args)
    assert chosen == TrainSettings(
        progress_reward=False, progress_bar=False, net_arch=(64, 32), teacher="level2", gamma=0.9
    )


def test_train_rl_help_needs_neither_torch_nor_sb3():
    code = (
        "import sys\n"
        "from agents.cli import main\n"
        "try:\n"
        "    main(['train-rl', '--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules)\n"
        "assert not heavy, heavy\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0 and "--no-progress-bar" in done.stdout, done.stderr

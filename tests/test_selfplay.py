"""The MARL self-play benchmark's policy (agents/rl/selfplay_policy.py) drives real encounters
from its saved file and refuses a file of another config or format; the benchmark's training
loop (benchmarks/marl_selfplay.py, torchrl) runs, checkpoints and resumes."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

import roundabout_env
from agents import make_policy, run_episode
from roundabout_env import OUTCOMES

torch = pytest.importorskip("torch", reason="the self-play policy runs a torch network (the rl extra)")
from agents.rl.selfplay_policy import SelfPlayActor  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def test_a_saved_actor_drives_car_0_through_run_episode_and_the_same_seed_replays(selfplay_model):
    path = selfplay_model()
    env = roundabout_env.parallel_env()
    results = []
    for _ in range(2):
        policies = {"car_0": make_policy("selfplay", path=str(path)), "car_1": make_policy("level1")}
        results.append(run_episode(env, policies, seed=5))
    first, again = results
    assert first.outcome in OUTCOMES and first.steps >= 1
    assert (first.outcome, first.steps, first.actions) == (again.outcome, again.steps, again.actions)
    policy = make_policy("selfplay", path=str(path))
    assert policy.metadata["config_hash"] == env.config.config_hash()
    assert policy.metadata["made_with"] == {"settings": {"note": "test"}}
    assert len(policy.fingerprint) == 64


def test_the_actor_takes_one_observation_a_batch_and_all_cars_of_a_torchrl_batch():
    config = roundabout_env.parallel_env(config={"n_cars": 4}).config
    actor = SelfPlayActor(config, (16,))
    size = actor.scale.shape[0]
    assert actor(torch.zeros(size)).shape == (6,)
    assert actor(torch.zeros(7, 4, size)).shape == (7, 4, 6)


def test_a_model_of_another_config_is_refused_naming_both_hashes(selfplay_model):
    path = selfplay_model()
    four = roundabout_env.parallel_env(config={"n_cars": 4}).config
    policy = make_policy("selfplay", path=str(path))
    with pytest.raises(ValueError, match="trained on another RoundaboutConfig") as error:
        policy.reset("car_0", four, seed=0)
    assert four.config_hash() in str(error.value) and policy.metadata["config_hash"] in str(error.value)
    other = roundabout_env.parallel_env(config={"max_steps": 123}).config
    with pytest.raises(ValueError, match="allow_other_config"):
        policy.reset("car_0", other, seed=0)
    with pytest.warns(UserWarning, match="expect it to drive worse"):
        make_policy("selfplay", path=str(path), allow_other_config=True).reset("car_0", other, seed=0)
    with pytest.raises(ValueError, match="takes observations of 25 values .* have 39 .*n_cars = 3"):
        make_policy("selfplay", path=str(path), allow_other_config=True).reset(
            "car_0", roundabout_env.parallel_env(config={"n_cars": 3}).config
        )


def test_a_file_that_is_not_a_selfplay_model_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="no self-play model file"):
        make_policy("selfplay", path=str(tmp_path / "missing.pt"))
    torch.save({"format": "something else"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a self-play model file"):
        make_policy("selfplay", path=str(tmp_path / "other.pt"))
    (tmp_path / "text.pt").write_text("not torch")
    with pytest.raises(ValueError, match="not a self-play model file"):
        make_policy("selfplay", path=str(tmp_path / "text.pt"))


def test_the_benchmark_trains_checkpoints_and_resumes(tmp_path, monkeypatch):
    """Two batches of MAPPO without warm start, then a rerun with a larger budget continues
    from the checkpoint rather than starting again."""
    pytest.importorskip("torchrl", reason="the self-play benchmark trains with torchrl (the marl extra)")
    spec = importlib.util.spec_from_file_location("marl_selfplay", ROOT / "benchmarks" / "marl_selfplay.py")
    benchmark = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "marl_selfplay", benchmark)  # dataclasses look the module up
    spec.loader.exec_module(benchmark)
    small = {
        "frames_per_batch": 64,
        "minibatch": 32,
        "epochs": 1,
        "hidden": "16",
        "demo_episodes": 0,
        "eval_every": 128,
        "eval_episodes": 1,
    }
    out = tmp_path / "run"
    benchmark.train(benchmark.SelfPlaySettings(steps=128, **small), out, overwrite=False)
    first = torch.load(out / "checkpoint.pt", weights_only=False)["state"]
    assert first["frames"] == 128 and first["batches"] == 2
    assert (out / "eval.csv").read_text().splitlines()[0] == "timesteps,success_rate"
    policy = make_policy("selfplay", path=str(out / "policy.pt"))
    assert policy.metadata["made_with"]["frames"] == 128
    benchmark.train(benchmark.SelfPlaySettings(steps=192, **small), out, overwrite=False)
    assert torch.load(out / "checkpoint.pt", weights_only=False)["state"]["batches"] == 3
    with pytest.raises(SystemExit, match="other settings"):
        benchmark.train(benchmark.SelfPlaySettings(steps=192, **{**small, "epochs": 2}), out, overwrite=False)

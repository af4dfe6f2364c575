"""The distilled level-k drivers (explicit-level0/1/2, explicit-mixed): training NN_L, its weights
file, the drivers in the single and the vector env, and their bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import roundabout_env
from agents import make_policy, run_episode
from agents.cli import main as cli
from agents.drivers.level_k import LevelKDriver
from roundabout_env import RoundaboutConfig

torch = pytest.importorskip("torch")

from agents.explicit import DEFAULT_MODEL_PATH, ExplicitModelError, load_model
from agents.explicit.features import STATE_SIZE
from agents.explicit.level_k import ExplicitLevelKDriver, ExplicitLevelKPolicy
from agents.explicit.model_file import DEFAULT_PATHS, LEVEL_K_FORMAT
from agents.explicit.nets import build_torch_net

pytestmark = pytest.mark.xdist_group("explicit-level-k")


@pytest.fixture(scope="module")
def level_net(tmp_path_factory):
    """NN_L trained for 2 epochs on 200 records labelled without values."""
    root = tmp_path_factory.mktemp("level_k")
    data, weights = root / "data", root / "level_k.pt"
    made = cli(
        ["distill", "dataset", "--states", "200", "--out", str(data), "--shard-size", "100", "--no-values"]
    )
    assert made == 0
    assert cli(["distill", "level-k", "--data", str(data), "--out", str(root / "x.pt"), "--epochs", "1"]) != 0
    trained = cli(
        [
            "distill",
            "level-k",
            "--data",
            str(data),
            "--out",
            str(weights),
            "--epochs",
            "2",
            "--aux-weight",
            "0",
        ]
    )
    assert trained == 0
    return weights


@pytest.mark.slow
def test_numpy_forward_equals_torch(level_net):
    model = load_model(level_net, kind=LEVEL_K_FORMAT)
    entry = torch.load(level_net, weights_only=True)["nets"]["L"]
    net = build_torch_net("L", entry["arch"], entry["hyper"])
    net.load_state_dict(entry["state_dict"])
    net.eval()
    x = np.random.default_rng(0).normal(size=(30, STATE_SIZE)).astype(np.float32)
    levels = np.arange(30) % 3
    with torch.inference_mode():
        logits = net(torch.from_numpy(x), torch.nn.functional.one_hot(torch.from_numpy(levels), 3).float())
    np.testing.assert_array_equal(model.level_actions(x, levels), logits[:, :6].argmax(1).numpy())


@pytest.mark.slow
def test_distilled_drivers_drive_and_the_vector_env_plays_the_single_env(level_net):
    """explicit-mixed as the vector env's opponent takes, copy by copy, the actions the scalar
    policy takes in the single env on the same seeds; its levels are the exact mixed driver's."""
    seeds = [4, 5, 6, 7]
    venv = gym.make_vec(
        roundabout_env.ENV_ID, num_envs=len(seeds), opponent=ExplicitLevelKDriver(mixed=True, path=level_net)
    )
    observations, _ = venv.reset(seed=seeds)
    exact = LevelKDriver(mixed=True)
    exact.bind(len(seeds), venv.unwrapped.config)
    for copy, seed in enumerate(seeds):
        exact.reset(copy, roundabout_env.seeds.encounter_seeds(seed).policies)
    np.testing.assert_array_equal(venv.unwrapped.opponent.levels, exact.levels)
    singles = [
        gym.make(roundabout_env.ENV_ID, opponent=f"explicit-mixed:path={level_net}").unwrapped for _ in seeds
    ]
    single_observations = [env.reset(seed=seed)[0] for env, seed in zip(singles, seeds)]
    actions = np.random.default_rng(1).integers(6, size=(15, len(seeds)))
    done = np.zeros(len(seeds), dtype=bool)
    for row in actions:
        observations, rewards, terminated, truncated, _ = venv.step(row)
        for i, env in enumerate(singles):
            if done[i]:
                continue
            single_observations[i], reward, term, trunc, _ = env.step(int(row[i]))
            np.testing.assert_array_equal(observations[i], single_observations[i])
            assert rewards[i] == reward
            done[i] = term or trunc
    traffic = venv.unwrapped.traffic  # the same actions on one thread and on two
    mask = traffic.active.copy()
    actions_by_threads = []
    for threads in (1, 2):
        driver = ExplicitLevelKDriver(2, path=level_net, threads=threads)
        driver.bind(len(seeds), venv.unwrapped.config)
        out = np.full(mask.shape, -1, dtype=np.int64)
        driver.act(traffic, mask, out)
        actions_by_threads.append(out)
    np.testing.assert_array_equal(*actions_by_threads)
    assert (actions_by_threads[0][mask] >= 0).all()
    result = run_episode(
        roundabout_env.parallel_env(),
        {"car_0": ExplicitLevelKPolicy(0, path=level_net), "car_1": make_policy("level1")},
        seed=3,
    )
    assert result.outcome in roundabout_env.OUTCOMES and all(0 <= a < 6 for a in result.actions["car_0"])


@pytest.mark.slow
def test_bad_input_is_refused_clearly(level_net, tmp_path):
    from agents.distill.train import train, train_level_k
    from agents.errors import UsageError

    with pytest.raises(UsageError, match="NN_L trains on the level-k actions only"):
        train_level_k(level_net.parent / "data", tmp_path / "x.pt", progress=False)
    with pytest.raises(UsageError, match="labelled without values .* train with --aux-weight 0"):
        train(level_net.parent / "data", tmp_path / "x.pt", progress=False)  # the explicit controller's
    assert not (tmp_path / "x.pt").exists()
    with pytest.raises(ValueError, match="k must be 0, 1 or 2"):
        ExplicitLevelKDriver(3, path=level_net)
    with pytest.raises(ValueError, match="mixed must be True or False"):
        ExplicitLevelKDriver(mixed=1, path=level_net)
    policy = ExplicitLevelKPolicy(1, path=level_net)
    with pytest.raises(ValueError, match=r"n_cars in \{2\} only"):
        policy.reset("car_0", RoundaboutConfig(n_cars=4))
    with pytest.raises(ExplicitModelError, match="trained for config"):
        policy.reset("car_0", RoundaboutConfig(horizon=3))
    if DEFAULT_MODEL_PATH.exists():  # the explicit controller's file is not NN_L
        with pytest.raises(ExplicitModelError, match="not a distilled level-k weights file"):
            ExplicitLevelKDriver(1, path=DEFAULT_MODEL_PATH)
    damaged = tmp_path / "damaged.pt"
    data = bytearray(level_net.read_bytes())
    data[len(data) // 2] ^= 0xFF
    damaged.write_bytes(bytes(data))
    with pytest.raises(ExplicitModelError, match="damaged.pt"):
        ExplicitLevelKDriver(1, path=damaged)


@pytest.mark.skipif(not DEFAULT_PATHS[LEVEL_K_FORMAT].exists(), reason="no shipped NN_L in this checkout")
@pytest.mark.parametrize("name", ["explicit-level0", "explicit-level1", "explicit-level2", "explicit-mixed"])
def test_shipped_level_net_drives_a_full_episode(name):
    env = roundabout_env.parallel_env()
    result = run_episode(env, {"car_0": make_policy(name), "car_1": make_policy("mixed")}, seed=0)
    assert result.outcome in roundabout_env.OUTCOMES and not env.agents


@pytest.mark.slow
@pytest.mark.skipif(not DEFAULT_PATHS[LEVEL_K_FORMAT].exists(), reason="no shipped NN_L in this checkout")
@pytest.mark.parametrize(("level", "floor"), [(1, 0.865), (2, 0.855)])
def test_shipped_level_net_agrees_with_the_exact_drivers(level, floor):
    """Along its own trajectories against mixed on encounters 0-3, measured with the weights of this
    commit: level-1 88.58 %, level-2 87.85 % of actions the exact driver's (100 encounters: 90.33 %,
    92.70 %). Floors two points below; measure again after retraining."""
    from agents.distill.agreement import level_agreement

    summary = level_agreement(level, episodes=4, progress=False)
    assert summary.action_agreement >= floor, summary.lines()
    assert summary.optimal_rate >= summary.action_agreement


@pytest.mark.slow
def test_nets_trained_without_values_report_no_tie_aware_figure(level_net, tmp_path):
    """Records of --no-values have no values to tell an optimal action by: the table says so,
    where it once claimed 100 % "an optimal action, ties included"."""
    from agents.distill.settings import NetTrainSettings
    from agents.distill.train import train

    lines = []
    payload = train(
        level_net.parent / "data",
        tmp_path / "abc.pt",
        NetTrainSettings(epochs=1, aux_weight=0.0),
        progress=False,
        log=lines.append,
    )
    table = "\n".join(lines)
    assert "no values labelled, so no tie-aware figure" in table and "ties included" not in table
    assert "val_optimal_rate" not in payload["nets"]["A"]

"""The explicit (distilled NN) controller: data set, labels, training, weights file, policy."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import roundabout_env
from agents import AdaptivePolicy, LevelKPolicy, make_policy, run_episode
from agents.cli import main as cli
from agents.drivers.level_k import GameSnapshot
from roundabout_env import AGENTS, RoundaboutConfig
from roundabout_env.model import shared_model

torch = pytest.importorskip("torch")

from agents.distill.dataset import DatasetError, load_dataset, plan_jobs, read_shard, run_jobs
from agents.distill.labels import action_values, label_info, random_state, record_info
from agents.explicit import DEFAULT_MODEL_PATH, ExplicitModelError, load_model
from agents.explicit.features import PARALLEL_ROWS, STATE_SIZE, FeatureBuilder
from agents.explicit.model_file import save_model
from agents.explicit.nets import EXTRA_SIZE, build_torch_net
from agents.explicit.policy import ExplicitPolicy

# One pytest-xdist worker runs this module, so that it makes the data set and weights of `small` once.
pytestmark = pytest.mark.xdist_group("explicit")


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A data set of 240 records (4 shards) and weights trained on it for 2 epochs."""
    root = tmp_path_factory.mktemp("explicit")
    data, weights = root / "data", root / "small.pt"
    assert (
        cli(
            ["distill", "dataset", "--states", "240", "--out", str(data), "--shard-size", "80", "--seed", "3"]
        )
        == 0
    )
    assert (
        cli(
            [
                "distill",
                "train",
                "--data",
                str(data),
                "--out",
                str(weights),
                "--epochs",
                "2",
                "--batch-size",
                "64",
            ]
        )
        == 0
    )
    return data, weights


@pytest.mark.slow
def test_dataset_shards_metadata_and_resume(small, capsys):
    data, _ = small
    meta = json.loads((data / "meta.json").read_text())
    assert meta["config_hash"] == RoundaboutConfig().config_hash()
    assert (
        meta["solver"]["horizon"] == RoundaboutConfig().horizon
        and meta["package_version"] == roundabout_env.__version__
    )
    shards = sorted(data.glob("*/shard_*.npz"))
    assert [p.parent.name for p in shards] == ["closed", "closed", "random", "random"]
    shard_meta, arrays = read_shard(shards[0])
    assert (
        shard_meta["config_hash"] == meta["config_hash"]
        and "shard_seed" in shard_meta
        and shard_meta["records"] == len(arrays["ego"])
    )
    records = load_dataset(data)
    assert len(records["ego"]) == 240
    # an interrupted run: one shard lost, a half-written temporary left behind; the rerun makes only that one
    lost = shards[1]
    before = {p: p.stat().st_mtime_ns for p in shards if p != lost}
    lost.unlink()
    (lost.parent / ".shard_00001.999.tmp.npz").write_bytes(b"partial")
    jobs = plan_jobs(data, "closed", 120, 80, 3)
    summary = run_jobs(jobs)
    assert summary["made"] == 1 and summary["skipped"] == 1
    assert all(p.stat().st_mtime_ns == t for p, t in before.items())
    remade, _ = read_shard(lost)
    assert remade["records"] == 40
    np.testing.assert_array_equal(load_dataset(data)["poses"], records["poses"])  # same seeds, same states
    # a corrupt shard is reported with its path
    bad = data / "random" / "shard_00099.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match="shard_00099"):
        load_dataset(data)
    bad.unlink()


def _env_states(seed: int, steps: int):
    """(observations, infos) of a few steps of an adaptive-vs-mixed encounter."""
    env = roundabout_env.parallel_env()
    policies = {"car_0": make_policy("adaptive"), "car_1": make_policy("mixed")}
    observations, infos = env.reset(seed=seed)
    for agent in AGENTS:
        policies[agent].reset(agent, env.config, seed=seed)
    out = []
    for _ in range(steps):
        if len(env.agents) < 2:
            break
        out.append((observations, infos))
        observations, _, _, _, infos = env.step(
            {a: policies[a].act(observations[a], infos[a]) for a in env.agents}
        )
    return env, out


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 4])
def test_labels_equal_the_exact_solver(seed):
    """The stored labels are what the level-k drivers and the adaptive controller decide."""
    env, states = _env_states(seed, 40)
    model = shared_model(env.config)
    checked = 0
    for observations, infos in states[::4]:
        for ego, agent in enumerate(AGENTS):
            opponent = AGENTS[1 - ego]
            labels = label_info(model, infos[agent], ego)
            for k, key in ((1, "opp_type1"), (2, "opp_type2")):
                driver = LevelKPolicy(k)
                driver.reset(opponent, env.config)
                assert labels[key] == driver.act(observations[opponent], infos[opponent])
            assert labels["zeta"] == (labels["opp_type1"] != labels["opp_type2"])
            for eta, prior in (
                (1, 0.0),
                (2, 1.0),
            ):  # a fresh adaptive controller predicts type-2 iff P2 >= 0.5
                exact = AdaptivePolicy(prior=prior)
                exact.reset(agent, env.config)
                assert labels["ego_best"][eta - 1] == exact.act(observations[agent], infos[agent])
            game = GameSnapshot(model, infos[agent])
            q = action_values(game, ego, game.trajectory(1 - ego, game.level_leaf(1 - ego, 1)))
            assert int(np.argmax(q)) == labels["ego_best"][0]
            checked += 1
    assert checked >= 10


def test_random_states_are_valid_decision_states():
    model = shared_model(RoundaboutConfig())
    rng = np.random.default_rng(0)
    for _ in range(50):
        poses, arms, index, active = random_state(model, rng)
        info = record_info(poses, arms, index, active)
        for car in range(2):
            route = model.route(*arms[car])
            assert 0 <= index[car] < len(route)
            assert arms[car][0] != arms[car][1]
        assert active.any()
        GameSnapshot(model, info).level_leaf(int(np.flatnonzero(active)[0]), 1)  # the solver accepts it


@pytest.mark.slow
def test_trained_weights_load_and_drive_an_episode(small):
    _, weights = small
    policy = make_policy("explicit", path=weights)
    assert isinstance(policy, ExplicitPolicy)
    env = roundabout_env.parallel_env()
    result = run_episode(env, {"car_0": policy, "car_1": make_policy("mixed")}, seed=2)
    decisions = len(result.actions["car_0"])
    assert result.outcome in roundabout_env.OUTCOMES
    assert len(result.beliefs["car_0"]) == decisions == len(result.critical["car_0"])
    assert result.beliefs["car_0"][0] == 0.5 and all(0.0 <= b <= 1.0 for b in result.beliefs["car_0"])
    assert all(0 <= a < 6 for a in result.actions["car_0"])


@pytest.mark.slow
def test_numpy_forward_equals_torch(small):
    _, weights = small
    model = load_model(weights)
    payload = torch.load(weights, weights_only=True)
    x = np.random.default_rng(0).normal(size=(20, STATE_SIZE)).astype(np.float32)
    for name in "ABC":
        entry = payload["nets"][name]
        net = build_torch_net(name, entry["arch"], entry["hyper"])
        net.load_state_dict(entry["state_dict"])
        net.eval()
        k = EXTRA_SIZE[name]
        extra = np.zeros((20, k), dtype=np.float32)
        hot = np.arange(20) % max(k, 1)
        if k:
            extra[np.arange(20), hot] = 1.0
        with torch.inference_mode():
            expected = net(torch.from_numpy(x), torch.from_numpy(extra))[:, : model.nets[name].n_out].numpy()
        got = np.stack([model.nets[name].logits(x[i], int(hot[i]) if k else None) for i in range(20)])
        np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-4)


@pytest.mark.slow
def test_belief_logic_is_the_adaptive_controllers(small, monkeypatch):
    """NN_B says critical, NN_C says type-2: P2 follows (1-β)P2 + β exactly as the adaptive one."""
    _, weights = small
    policy = ExplicitPolicy(path=weights, beta=0.6)
    monkeypatch.setattr(policy.nets, "critical", lambda x: True)
    monkeypatch.setattr(policy.nets, "eta", lambda x, applied: 2)
    env = roundabout_env.parallel_env()
    result = run_episode(env, {"car_0": policy, "car_1": make_policy("level2")}, seed=5)
    beliefs = result.beliefs["car_0"]
    opponent_on_road = result.active[:, 1]
    expected = [0.5]
    for t in range(1, len(beliefs)):  # an update needs a critical previous state and an applied action
        expected.append(0.4 * expected[-1] + 0.6 if opponent_on_road[t - 1] else expected[-1])
    np.testing.assert_allclose(beliefs, expected)
    assert result.critical["car_0"] == [bool(a) for a in opponent_on_road[: len(beliefs)]]


@pytest.mark.slow
def test_corrupt_or_mismatched_weights_raise_a_clear_error(small, tmp_path):
    _, weights = small
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(weights.read_bytes()[:500])
    with pytest.raises(ExplicitModelError, match="corrupt"):
        load_model(truncated)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00" * 64)
    with pytest.raises(ExplicitModelError, match="garbage.pt"):
        make_policy("explicit", path=garbage)
    other = tmp_path / "other.pt"
    torch.save({"format": "something else"}, other)
    with pytest.raises(ExplicitModelError, match="not an explicit-controller weights file"):
        load_model(other)
    payload = torch.load(weights, weights_only=True)
    payload["feature_version"] = -1
    stale = tmp_path / "stale.pt"
    save_model(stale, payload)  # re-sealed: a valid checksum, so the feature version is what is wrong
    with pytest.raises(ExplicitModelError, match="feature version"):
        load_model(stale)
    payload["feature_version"] = torch.load(weights, weights_only=True)["feature_version"]
    payload["road_fingerprint"] = "0" * 16
    moved = tmp_path / "moved_road.pt"
    save_model(moved, payload)
    moved_policy = make_policy("explicit", path=moved)
    for _ in range(2):  # refused every time, not only on the first reset
        with pytest.raises(ExplicitModelError, match="road geometry"):
            moved_policy.reset("car_0", RoundaboutConfig())
    with pytest.raises(ExplicitModelError, match="no explicit-controller weights"):
        load_model(tmp_path / "missing.pt")
    policy = make_policy("explicit", path=weights)
    with pytest.raises(ExplicitModelError, match="trained for config"):
        policy.reset("car_0", RoundaboutConfig(v_max=6.0))
    with pytest.raises(ExplicitModelError, match="trained for config"):
        load_model(weights, RoundaboutConfig(horizon=3))


def test_features_match_between_the_traffic_arrays_and_records():
    env, states = _env_states(0, 10)
    builder = FeatureBuilder(shared_model(env.config))
    _, infos = states[-1]
    from agents.distill.labels import info_state
    from agents.policy import empty_traffic, read_info

    poses, arms, index, active = info_state(infos["car_0"])
    rows = builder.from_records(poses[None], arms[None], index[None], active[None], np.array([1]))
    traffic = empty_traffic(env.config)
    read_info(infos["car_1"], traffic, env.config)  # what the explicit controller's view reads
    np.testing.assert_allclose(rows[0], builder.from_traffic(traffic, 0, 1).astype(np.float32))


def test_feature_rows_are_the_same_on_the_calling_thread_and_shared_between_threads():
    """A few rows are built on the calling thread (no parallel region to wait for), many in one
    parallel call: every row bit-identical either way, and to the one-car vector."""
    venv = gym.make_vec(roundabout_env.ENV_ID, num_envs=12, opponent="random")
    venv.reset(seed=list(range(12)))
    for action in np.random.default_rng(0).integers(6, size=(6, 12)):
        venv.step(action)
    traffic = venv.unwrapped.traffic
    builder = FeatureBuilder(shared_model(venv.unwrapped.config))
    copies, cars = np.repeat(np.arange(12), 2), np.tile(np.arange(2), 12)
    assert len(copies) >= PARALLEL_ROWS > 3
    shared = builder.from_traffic_batch(traffic, copies, cars, np.empty((len(copies), STATE_SIZE)))
    few = builder.from_traffic_batch(traffic, copies[:3], cars[:3], np.empty((3, STATE_SIZE)))
    np.testing.assert_array_equal(few, shared[:3])
    for row, (b, car) in enumerate(zip(copies, cars)):
        np.testing.assert_array_equal(builder.from_traffic(traffic, int(b), int(car)), shared[row])
    assert np.ptp(shared, axis=0).max() > 0  # the cars' states differ


@pytest.mark.skipif(not DEFAULT_MODEL_PATH.exists(), reason="no shipped weights in this checkout")
@pytest.mark.parametrize("name", ["explicit", "distilled"])
def test_shipped_weights_drive_a_full_episode(name):
    policy = make_policy(name)
    model = load_model()
    assert model.config_hash == RoundaboutConfig().config_hash()
    assert DEFAULT_MODEL_PATH.stat().st_size < 5_000_000
    env = roundabout_env.parallel_env()
    result = run_episode(env, {"car_0": policy, "car_1": make_policy("mixed")}, seed=0)
    assert result.outcome in roundabout_env.OUTCOMES
    assert not env.agents and len(result.beliefs["car_0"]) == len(result.actions["car_0"])


@pytest.mark.slow
@pytest.mark.skipif(not DEFAULT_MODEL_PATH.exists(), reason="no shipped weights in this checkout")
def test_shipped_weights_agree_with_the_exact_controller():
    """On the decisions of 3 fixed encounters (seeds 0-2), measured with the weights of this commit
    (n = 7): actions 94.4 %, NN_B 97.0 % (seeds 0-4: 95.1 %, 97.1 %). Floors two points below;
    measure again after retraining."""
    from agents.distill.agreement import agreement

    summary = agreement(episodes=3, progress=False)
    assert summary.action_agreement >= 0.924, summary.lines()
    assert summary.critical_agreement >= 0.95, summary.lines()


@pytest.mark.slow
def test_dataset_on_ray_equals_the_local_one(small, tmp_path):
    """`roundabout distill dataset --backend ray` labels the same states with the same labels."""
    ray = pytest.importorskip("ray")
    import logging

    data, _ = small
    ray.init(
        address="local",
        num_cpus=2,
        include_dashboard=False,
        logging_level=logging.WARNING,
        log_to_driver=False,
    )
    try:
        on_ray = tmp_path / "on_ray"
        assert (
            cli(
                [
                    "distill",
                    "dataset",
                    "--states",
                    "240",
                    "--out",
                    str(on_ray),
                    "--shard-size",
                    "80",
                    "--seed",
                    "3",
                    "--backend",
                    "ray",
                    "--workers",
                    "2",
                ]
            )
            == 0
        )
    finally:
        ray.shutdown()
    local, remote = load_dataset(data), load_dataset(on_ray)
    assert sorted(local) == sorted(remote)
    for key in local:
        np.testing.assert_array_equal(local[key], remote[key])


def distill_parser(step: str):
    import argparse

    from agents.cli import build_parser

    def subcommands(parser):
        (found,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        return found.choices

    return subcommands(subcommands(build_parser())["distill"])[step]


def test_distill_flags_are_the_settings_fields_with_their_defaults():
    from agents.dataclass_options import dataclass_from_args
    from agents.distill.settings import LabellingSettings, NetTrainSettings

    train_args = distill_parser("train").parse_args(["--data", "D", "--out", "W.pt"])
    assert dataclass_from_args(NetTrainSettings, train_args) == NetTrainSettings()
    flags = {a.option_strings[0]: a.default for a in distill_parser("train")._actions if a.option_strings}
    assert {
        f: flags[f] for f in ("--arch", "--epochs", "--batch-size", "--lr", "--seed", "--aux-weight")
    } == {
        "--arch": "paper",
        "--epochs": 30,
        "--batch-size": 512,
        "--lr": 2e-3,
        "--seed": 0,
        "--aux-weight": 1.0,
    }
    dataset = distill_parser("dataset").parse_args(["--states", "9", "--out", "D", "--backend", "ray"])
    assert dataclass_from_args(LabellingSettings, dataset) == LabellingSettings(backend="ray")
    # build has one --seed, the training's, which also seeds the data
    build = distill_parser("build").parse_args(
        ["--data", "D", "--out", "W.pt", "--states", "9", "--seed", "4"]
    )
    assert dataclass_from_args(LabellingSettings, build).seed == 4
    assert dataclass_from_args(NetTrainSettings, build) == NetTrainSettings(seed=4)

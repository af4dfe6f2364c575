"""The vector env (roundabout_env/vector_env.py) and the drivers of the registered policies as its opponents.

The acceptance test: copy i reset with seed s plays exactly the single Gymnasium view's episode of
seed s, autoresets included, against every batched opponent (so the batched opponents take the
single policies' actions), with car_0 driven by the level-1 driver so that it often reaches its
objective and the opponent drives on alone.
"""

from __future__ import annotations

import gymnasium as gym
import numba
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import roundabout_env
from agents.drivers.game import check_threads
from agents.drivers.level_k import LevelKDriver, LevelKPolicy
from agents.registry import make_driver
from roundabout_env.vector_env import RoundaboutVectorEnv

SEEDS = (7, 8, 9)


def _single(opponent, config=None):
    return gym.make(roundabout_env.ENV_ID, opponent=opponent, config=config).unwrapped


class _Driver:
    """car_0 of one single env, driven by level-1 from that env's view."""

    def __init__(self, env, seed):
        self.env, self.policy = env, LevelKPolicy(1)
        self.observation, self.info = env.reset(seed=seed)
        self.policy.reset("car_0", env.config)
        self.done = False

    def action(self) -> int:
        return self.policy.act(self.observation, self.info) if not self.done else 0

    def step(self, action):
        self.observation, reward, terminated, truncated, self.info = self.env.step(action)
        self.done = terminated or truncated
        return self.observation, reward, terminated, truncated, self.info

    def reset(self):
        self.observation, self.info = self.env.reset()
        self.policy.reset("car_0", self.env.config)
        self.done = False
        return self.observation, self.info


def _play(opponent, steps, mode=AutoresetMode.NEXT_STEP, config=None):
    """Step the vector env and one single env per copy side by side; assert they agree. Returns
    the outcomes seen."""
    venv = RoundaboutVectorEnv(num_envs=len(SEEDS), opponent=opponent, autoreset_mode=mode, config=config)
    observations, infos = venv.reset(seed=list(SEEDS))
    drivers = [_Driver(_single(opponent, config), seed) for seed in SEEDS]
    np.testing.assert_array_equal(observations, [d.observation for d in drivers])
    np.testing.assert_array_equal(infos["encounter_seed"], SEEDS)
    outcomes = []
    for _ in range(steps):
        resetting = [d.done for d in drivers]
        actions = np.array([d.action() for d in drivers])
        observations, rewards, terminated, truncated, infos = venv.step(actions)
        for i, driver in enumerate(drivers):
            if resetting[i] and mode == AutoresetMode.NEXT_STEP:
                observation, info = driver.reset()
                assert (rewards[i], terminated[i], truncated[i]) == (0.0, False, False)
                assert infos["_encounter_seed"][i] and infos["encounter_seed"][i] == info["encounter_seed"]
                np.testing.assert_array_equal(observations[i], observation)
                continue
            observation, reward, term, trunc, info = driver.step(int(actions[i]))
            assert (rewards[i], terminated[i], truncated[i]) == (reward, term, trunc)
            step_infos = infos["final_info"] if (term or trunc) and mode == AutoresetMode.SAME_STEP else infos
            np.testing.assert_array_equal(step_infos["features"][i], info["features"])
            if term or trunc:
                assert step_infos["result"][i] == info["result"]
                assert step_infos["outcome"][i] == info["outcome"]
                outcomes.append(info["outcome"])
                if mode == AutoresetMode.SAME_STEP:
                    np.testing.assert_array_equal(infos["final_obs"][i], observation)
                    observation, info = driver.reset()
                    assert infos["encounter_seed"][i] == info["encounter_seed"]
            else:
                assert not step_infos.get("_outcome", np.zeros(len(SEEDS), bool))[i]
            np.testing.assert_array_equal(observations[i], observation)
    return outcomes


@pytest.mark.slow
@pytest.mark.parametrize("opponent", ["random", "level0", "level1", "level2", "mixed", "adaptive"])
def test_copies_play_the_single_env_episodes(opponent):
    outcomes = _play(opponent, steps=90)
    assert len(outcomes) >= len(SEEDS)  # every copy finished an episode and was reset
    if opponent != "random":
        assert "success" in outcomes  # car_0 reached its objective and the opponent drove on


#: Every registered policy name with a driver, as the vector env's opponent ("distilled" is
#: "explicit"; "level-k" is "levelK"; "explicit-levelK" is "explicit-mixed" at one level; "sb3" is
#: "ppo" or "dqn" with a file of its own; "selfplay" a small actor file of the test's config,
#: greedy and sampled).
EVERY_DRIVER = [
    "random", "level0", "level3", "mixed", "adaptive", "quantal", "noisy", "switching",
    "gap-acceptance", "explicit", "explicit-mixed", "ppo", "dqn", "selfplay", "selfplay:deterministic=false",
]  # fmt: skip

SHORT = {"max_steps": 12, "horizon": 3}


def _with_model(opponent: str, selfplay_model, config: dict | None) -> str:
    """The spec of ``opponent``, a self-play one with the path of a model file for ``config``."""
    name, _, rest = opponent.partition(":")
    if name != "selfplay":
        return opponent
    return ":".join([name, f"path={selfplay_model(config)}", *([rest] if rest else [])])


@pytest.mark.parametrize("opponent", EVERY_DRIVER)
def test_every_driver_plays_the_single_env_episodes_in_the_vector_env(opponent, selfplay_model):
    """Short encounters (12 steps, horizon 3) of three copies, autoresets included; the shipped
    learned drivers on the config they were trained on, for the first 20 steps."""
    if opponent in ("explicit", "explicit-mixed", "ppo", "dqn"):
        _play(opponent, steps=20)
    else:
        opponent = _with_model(opponent, selfplay_model, SHORT)
        assert len(_play(opponent, steps=26, config=SHORT)) >= len(SEEDS)


@pytest.mark.parametrize("opponent", ["level1", "adaptive", "quantal", "selfplay:deterministic=false"])
def test_one_driver_drives_every_other_car_of_three_as_the_single_env_does(opponent, selfplay_model):
    """N = 3: the vector env's one driver decides for car_1 and car_2 of each copy (the self-play
    actor in one forward pass for all of them); the single env drives each with a policy of its
    own."""
    config = {"n_cars": 3, **SHORT}
    opponent = _with_model(opponent, selfplay_model, config)
    assert len(_play(opponent, steps=26, config=config)) >= len(SEEDS)


def test_every_registered_name_has_a_driver_but_the_keyboard(selfplay_model):
    from agents.registry import make_policy, policy_names

    arguments = {"level-k": {"k": 1}, "selfplay": {"path": selfplay_model()}}
    for name in policy_names():
        if name in ("keyboard", "sb3"):  # sb3 needs a model file (test_rl.py drives one)
            continue
        policy = make_policy(name, **arguments.get(name, {}))
        assert callable(getattr(policy.driver, "act", None)), name
    assert {"explicit", "ppo", "dqn", "quantal", "noisy", "switching", "gap-acceptance"} <= set(
        policy_names()
    )


@pytest.mark.slow
def test_same_step_autoreset_matches_the_single_env():
    assert len(_play("level1", steps=70, mode=AutoresetMode.SAME_STEP)) >= len(SEEDS)


def test_mixed_levels_follow_the_policy_seeds():
    from agents.drivers.level_k import MixedLevelKPolicy

    venv = RoundaboutVectorEnv(num_envs=6, opponent="mixed")
    venv.reset(seed=100)
    expected = []
    for seed in range(100, 106):
        policy = MixedLevelKPolicy()
        policy.reset("car_1", venv.config, seed=roundabout_env.encounter_seeds(seed).policies[1])
        expected.append(policy.k)
    np.testing.assert_array_equal(venv.opponent.levels[:, 1], expected)
    assert len(set(expected)) == 2


def _trace(opponent, num_envs: int, seed: int, steps: int) -> list:
    """Everything a vector env returns over ``steps`` steps of random car_0 actions."""
    venv = RoundaboutVectorEnv(num_envs=num_envs, opponent=opponent)
    observations, _ = venv.reset(seed=seed)
    rng = np.random.default_rng(1)
    trace = [observations]
    for _ in range(steps):
        observations, rewards, terminated, truncated, _ = venv.step(rng.integers(0, 6, size=num_envs))
        trace += [observations, rewards, terminated, truncated]
    return trace


def _assert_same(first: list, second: list) -> None:
    assert len(first) == len(second)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("opponent", ["mixed", "adaptive"])
def test_thread_count_does_not_change_the_opponents_actions(opponent):
    # each thread searches with the node caches of its own slot
    threads = min(2, numba.config.NUMBA_NUM_THREADS)
    one, several = (_trace(make_driver(opponent, threads=n), 8, 40, 60) for n in (1, threads))
    _assert_same(one, several)


def test_same_seed_same_episodes():
    _assert_same(_trace("random", 4, 3, 80), _trace("random", 4, 3, 80))


def test_make_vec_and_spaces():
    envs = gym.make_vec(roundabout_env.ENV_ID, num_envs=5, opponent="random")
    assert isinstance(envs.unwrapped, RoundaboutVectorEnv)
    observations, _ = envs.reset(seed=0)
    assert observations.shape == (5, 25) and observations.dtype == np.float32
    assert envs.observation_space.contains(observations)
    assert envs.single_action_space == gym.spaces.Discrete(6)
    observations, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
    assert rewards.shape == terminated.shape == truncated.shape == (5,)
    assert infos["features"].shape == (5, 6)


def test_render_gives_a_frame_per_copy():
    venv = RoundaboutVectorEnv(num_envs=3, opponent="random", render_mode="rgb_array")
    venv.reset(seed=0)
    venv.step(np.zeros(3, dtype=np.int64))
    frames = venv.render()
    assert len(frames) == 3 and frames[0].ndim == 3 and frames[0].dtype == np.uint8
    assert not np.array_equal(frames[0], frames[1])  # different encounters
    venv.close()


def test_bad_input():
    with pytest.raises(ValueError, match="num_envs"):
        RoundaboutVectorEnv(num_envs=0, opponent="random")
    with pytest.raises(ValueError, match="render_mode"):
        RoundaboutVectorEnv(num_envs=1, opponent="random", render_mode="human")
    with pytest.raises(ValueError, match="autoreset_mode"):
        RoundaboutVectorEnv(num_envs=1, opponent="random", autoreset_mode=AutoresetMode.DISABLED)
    with pytest.raises(TypeError, match="batched opponent"):
        RoundaboutVectorEnv(num_envs=1, opponent=object())
    with pytest.raises(ValueError, match="no batched form"):
        RoundaboutVectorEnv(num_envs=1, opponent="keyboard")
    venv = RoundaboutVectorEnv(num_envs=2, opponent="random")
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.zeros(2, dtype=np.int64))
    with pytest.raises(ValueError, match="2 seeds|num_envs = 2"):
        venv.reset(seed=[1, 2, 3])
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        venv.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match="out of range"):
        venv.step(np.array([0, 6]))
    with pytest.raises(TypeError, match="integers"):
        venv.step(np.array([0.0, 1.0]))
    for threads in (0, 10_000, 1.5, True):
        with pytest.raises(ValueError, match="threads"):
            check_threads(threads)
    with pytest.raises(ValueError, match="k >= 0"):
        LevelKDriver(k=-1)
    with pytest.raises(ValueError, match="two-car states"):
        RoundaboutVectorEnv(num_envs=1, opponent="explicit", config={"n_cars": 3})
    with pytest.raises(RuntimeError, match="bind"):
        make_driver("level1").reset(0, (1, 2))
    with pytest.raises(ValueError, match="threads"):
        make_driver("level1", threads=0)

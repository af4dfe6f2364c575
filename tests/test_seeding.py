"""One reset seed is one encounter, whichever entry point plays it (issue 15).

The Gymnasium view with ``opponent=X`` and ``run_episode`` with car_1 = X must play the same
encounter for the same seed: same scenario, same opponent seed, hence (with car_0 replaying the
same actions) the same trajectory, rewards and outcome.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import roundabout_env
from agents import make_policy, run_episode

SEEDS = range(20)


class Replay:
    """Drives a car with a fixed list of actions, one per step."""

    name = "replay"

    def __init__(self, actions: list[int]):
        self.actions = list(actions)

    def reset(self, agent, config, seed=None) -> None:
        self._next = iter(self.actions)

    def act(self, observation, info) -> int:
        return next(self._next)


def gym_episode(opponent: str, seed: int | None, actions: list[int], env=None) -> dict:
    """car_0 of the Gymnasium view replays ``actions`` against ``opponent`` from ``reset(seed=seed)``
    (of ``env`` if given, else of a new env).

    Returns the states car_0 saw (float64 (T+1, 2, 4)), car_0's rewards, its terminal info, and
    the parallel env's final state and step count (the opponent may drive on after car_0)."""
    env = env or gymnasium.make(roundabout_env.ENV_ID, opponent=opponent)
    _, info = env.reset(seed=seed)
    states, rewards = [info["state"]], []
    for action in actions:
        _, reward, terminated, truncated, info = env.step(action)
        states.append(info["state"])
        rewards.append(reward)
        if terminated or truncated:
            break
    parallel = env.unwrapped.parallel
    return {
        "states": np.array(states),
        "rewards": rewards,
        "info": info,
        "terminated": terminated or truncated,
        "final_state": parallel.state_array,
        "final_step": parallel.step_count,
    }


def assert_same_encounter(result, gym: dict) -> None:
    """A run_episode result and a Gymnasium replay of its car_0 actions are the same encounter."""
    car_0_steps = len(result.actions["car_0"])
    assert gym["terminated"] and len(gym["rewards"]) == car_0_steps
    np.testing.assert_array_equal(gym["states"], result.trajectory[: car_0_steps + 1])
    assert gym["rewards"] == result.rewards["car_0"]
    assert gym["info"]["result"] == result.results["car_0"]
    assert gym["info"]["outcome"] == result.outcome
    if result.results["car_0"] == "objective":  # then the view drives the opponent on to the end
        np.testing.assert_array_equal(gym["final_state"], result.trajectory[-1])
        assert gym["final_step"] == result.steps


@pytest.mark.slow
@pytest.mark.parametrize("opponent", ["level2", "mixed", "random"])
def test_gymnasium_view_and_run_episode_play_the_same_encounter(opponent):
    env = roundabout_env.parallel_env()
    for seed in SEEDS:
        result = run_episode(env, {"car_0": make_policy("level1"), "car_1": make_policy(opponent)}, seed=seed)
        assert_same_encounter(result, gym_episode(opponent, seed, result.actions["car_0"]))


def test_the_gymnasium_opponent_gets_the_rule_s_car_1_seed():
    """The mixed opponent's type is drawn from its seed: over 20 seeds both types occur, and
    each is the type run_episode's car_1 gets for that seed."""
    types = []
    for seed in SEEDS:
        env = gymnasium.make(roundabout_env.ENV_ID, opponent="mixed")
        env.reset(seed=seed)
        reference = make_policy("mixed")
        reference.reset("car_1", env.unwrapped.config, seed=roundabout_env.encounter_seeds(seed).policies[1])
        assert env.unwrapped.opponent.k == reference.k
        types.append(reference.k)
    assert set(types) == {1, 2}


def test_an_unseeded_reset_continues_the_stream_and_names_its_encounter():
    """reset() after reset(seed=s) plays new encounters, the same ones after every reset(seed=s),
    and each is run_episode's encounter of the seed in the reset info's "encounter_seed"."""
    env = gymnasium.make(roundabout_env.ENV_ID, opponent="mixed")

    def encounters_after(seed: int) -> list[int]:
        env.reset(seed=seed)
        return [env.reset()[1]["encounter_seed"] for _ in range(3)]

    first = encounters_after(3)
    assert first == encounters_after(3) and len(set(first + [3])) == 4

    env.reset(seed=3)
    result = run_episode(
        roundabout_env.parallel_env(),
        {"car_0": make_policy("level1"), "car_1": make_policy("mixed")},
        seed=first[0],
    )
    env.reset(seed=3)
    assert_same_encounter(result, gym_episode("mixed", None, result.actions["car_0"], env=env))


def test_the_rule():
    seeds = roundabout_env.encounter_seeds(7)
    assert seeds.scenario == 7
    assert seeds.policies == tuple(
        int(s) for s in np.random.SeedSequence(7).generate_state(len(roundabout_env.AGENTS))
    )
    assert roundabout_env.encounter_seeds(7) == seeds and roundabout_env.encounter_seeds(8) != seeds
    assert roundabout_env.encounter_seeds(None).scenario is None and roundabout_env.encounter_seeds(
        None
    ).policies == (None, None)


@pytest.mark.parametrize(
    "env_kwargs, seed_key",
    [
        ({"opponent": "random"}, "encounter_seed"),  # car_0 of Roundabout-v0
        (  # the ego of RoundaboutTraffic-v0 among gap-acceptance traffic
            {"arrivals": {"flow": 300.0, "duration": 300.0, "mix": (("gap-acceptance", 1.0),)}},
            "run_seed",
        ),
    ],
    ids=["encounter", "traffic"],
)
def test_every_train_rl_evaluation_plays_the_same_encounters(env_kwargs, seed_key):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure

    from agents.rl.training import SameEncountersEval
    from agents.rl.training_env import make_training_env

    seen = []

    class RecordEncounters(gymnasium.Wrapper):
        def reset(self, **kwargs):
            observation, info = self.env.reset(**kwargs)
            seen.append(info[seed_key])
            return observation, info

    kwargs = {"env_kwargs": env_kwargs}
    model = PPO("MlpPolicy", make_vec_env(make_training_env, **kwargs), n_steps=64, seed=0, device="cpu")
    model.set_logger(configure(folder=None, format_strings=[]))
    eval_env = make_vec_env(make_training_env, wrapper_class=RecordEncounters, **kwargs)
    callback = SameEncountersEval(eval_env, 11, n_eval_episodes=3, eval_freq=1, verbose=0)
    callback.init_callback(model)
    for _ in range(2):
        callback.on_step()
    # per evaluation: its 3 encounters, then the one the vector env's auto-reset starts after the last
    first, second = seen[:4], seen[4:]
    assert first == second and first[0] == 11 and len(set(first)) == 4

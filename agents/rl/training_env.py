"""The environment RL trains on: car_0's Gymnasium view of an encounter, or the ego's of continuous
traffic (``roundabout_env/RoundaboutTraffic-v0``), inside the training reward wrapper.

The training reward is explained in the :mod:`agents.rl` docstring.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from agents.torch_threads import set_torch_threads
from roundabout_env import ENV_ID, TRAFFIC_ENV_ID, RoundaboutConfig
from roundabout_env.arrivals import ArrivalConfig
from roundabout_env.features import FEATURE_NAMES
from roundabout_env.training_reward import RewardShaping

_DISTANCE = FEATURE_NAMES.index("distance")


# -- training-time reward, for one env and for B copies ----------------------------------------
class _RewardShaping:
    """The training reward (:mod:`roundabout_env.training_reward`, written there once) of car_0,
    for a scalar step or arrays of B copies.

    Args: those of :class:`roundabout_env.training_reward.RewardShaping`.
    """

    def _init_shaping(self, config, objective_bonus, failure_penalty, scale, progress) -> None:
        try:
            self.shaping = RewardShaping(objective_bonus, failure_penalty, scale, progress)
        except ValueError as error:
            raise ValueError(f"{type(self).__name__}: {error}") from None
        self._weights = config.weights

    def _shape(self, reward, distance, previous_distance, objective, failed):
        """The shaped reward, float64 (B,) or a 0-d array; ``previous_distance`` NaN at the
        first step (:meth:`RewardShaping.shape`)."""
        return self.shaping.shape(reward, distance, previous_distance, objective, failed, self._weights)


def is_success(info: dict) -> bool:
    """Whether an episode that ended with ``info`` succeeded: the encounter's ``outcome`` is
    "success" (the paper's definition), or, in the traffic view (whose info has no ``outcome``), the
    ego reached its objective (``result`` "objective")."""
    if "outcome" in info:
        return info["outcome"] == "success"
    return info.get("result") == "objective"


class TrainingReward(_RewardShaping, gym.Wrapper):
    """The training reward of the module docstring on one env, plus ``info["is_success"]`` at
    the end of an episode (:func:`is_success`; SB3's ``EvalCallback`` logs its mean as
    ``eval/success_rate``). ``env`` is a Gymnasium view (car_0's of an encounter or the traffic
    view's ego, or a wrapper of one: it reads ``info["features"]`` and ``info["result"]``); the
    other arguments are :class:`_RewardShaping`'s."""

    def __init__(
        self,
        env: gym.Env,
        objective_bonus: float = 500.0,
        failure_penalty: float = 1000.0,
        scale: float = 0.01,
        progress: bool = True,
    ):
        gym.Wrapper.__init__(self, env)
        self._init_shaping(self.env.unwrapped.config, objective_bonus, failure_penalty, scale, progress)
        self._previous_distance = math.nan

    def reset(self, **kwargs):
        self._previous_distance = math.nan
        return self.env.reset(**kwargs)

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        phi3 = float(info["features"][_DISTANCE])
        previous, self._previous_distance = self._previous_distance, phi3
        result = info.get("result")
        shaped = self._shape(
            float(reward), phi3, previous, result == "objective", result not in (None, "objective")
        )
        if terminated or truncated:
            info["is_success"] = is_success(info)
        return observation, float(shaped), terminated, truncated, info


class BatchedTrainingReward(_RewardShaping, gym.vector.VectorWrapper):
    """:class:`TrainingReward` on a :class:`roundabout_env.vector_env.RoundaboutVectorEnv` (either
    autoreset mode): the same reward per copy, float64 (B,), and ``infos["is_success"]`` (bool
    (B,), mask ``_is_success``) where an episode ended (in ``final_info`` too with SAME_STEP)."""

    def __init__(
        self,
        env,
        objective_bonus: float = 500.0,
        failure_penalty: float = 1000.0,
        scale: float = 0.01,
        progress: bool = True,
    ):
        gym.vector.VectorWrapper.__init__(self, env)
        self._init_shaping(env.unwrapped.config, objective_bonus, failure_penalty, scale, progress)
        self._previous_distance = np.full(env.num_envs, np.nan)

    def reset(self, **kwargs):
        self._previous_distance[:] = np.nan
        return self.env.reset(**kwargs)

    def step(self, actions):
        observations, rewards, terminated, truncated, infos = self.env.step(actions)
        done = terminated | truncated
        ended = infos.get("final_info", infos)  # the step's infos of the copies that ended
        features = (
            np.where(done[:, None], ended["features"], infos["features"]) if done.any() else infos["features"]
        )
        phi3 = features[:, _DISTANCE]
        has_result = ended.get("_result", np.zeros(len(done), dtype=bool)) & done
        objective = has_result & (ended.get("result", np.full(len(done), None)) == "objective")
        shaped = self._shape(
            rewards.astype(np.float64), phi3, self._previous_distance, objective, has_result & ~objective
        )
        self._previous_distance = np.where(done, np.nan, phi3)
        restarted = infos.get("_encounter_seed", np.zeros(len(done), dtype=bool)) & ~done  # NEXT_STEP resets
        shaped[restarted] = 0.0
        self._previous_distance[restarted] = np.nan
        if done.any():
            success = done & (ended["outcome"] == "success")
            for target in {id(infos): infos, id(ended): ended}.values():
                target["is_success"], target["_is_success"] = success, done.copy()
        return observations, shaped, terminated, truncated, infos


def make_env(
    opponent="mixed",
    config: RoundaboutConfig | dict | None = None,
    threads: int | None = 1,
    arrivals: ArrivalConfig | dict | None = None,
) -> gym.Env:
    """The Gymnasium view: car_0 vs ``opponent`` (``arrivals`` None), or the ego of the traffic
    view among the traffic ``arrivals`` (``opponent`` unused); also sets torch to ``threads``
    threads in the process that makes it (a ``SubprocVecEnv`` worker). Module-level, so it pickles."""
    import roundabout_env  # noqa: F401  (registers ENV_ID and TRAFFIC_ENV_ID in this process)

    if threads is not None:
        set_torch_threads(threads)
    if arrivals is not None:
        return gym.make(TRAFFIC_ENV_ID, arrivals=arrivals, config=config)
    return gym.make(ENV_ID, opponent=opponent, config=config)


def make_training_env(
    opponent="mixed",
    config: RoundaboutConfig | dict | None = None,
    objective_bonus: float = 500.0,
    failure_penalty: float = 1000.0,
    scale: float = 0.01,
    progress: bool = True,
    arrivals: ArrivalConfig | dict | None = None,
) -> gym.Env:
    """:func:`make_env` (an encounter, or the traffic view of ``arrivals``) inside
    :class:`TrainingReward`: what ``train`` hands to ``make_vec_env``."""
    return TrainingReward(
        make_env(opponent, config, arrivals=arrivals),
        objective_bonus=objective_bonus,
        failure_penalty=failure_penalty,
        scale=scale,
        progress=progress,
    )

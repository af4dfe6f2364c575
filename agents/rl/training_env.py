"""The environment RL trains on: car_0's Gymnasium view inside the training reward wrapper.

The training reward is explained in the :mod:`agents.rl` docstring.
"""

from __future__ import annotations

import math

import gymnasium as gym

from agents.torch_threads import set_torch_threads
from roundabout_env import ENV_ID, RoundaboutConfig
from roundabout_env.features import FEATURE_NAMES

_DISTANCE = FEATURE_NAMES.index("distance")


# -- training-time wrapper and network input --------------------------------------------------
class TrainingReward(gym.Wrapper):
    """The training reward of the module docstring, plus ``info["is_success"]`` at the end of an
    episode (SB3's ``EvalCallback`` logs its mean as ``eval/success_rate``).

    Args:
        env: the Gymnasium view (or a wrapper of it).
        objective_bonus: added when car_0 reaches its objective (paper units, before scaling).
        failure_penalty: subtracted when car_0's episode ends without reaching its objective
            (collision, off road, deadlock, timeout).
        scale: the factor applied to the shaped reward.
        progress: replace the level of φ3 by its change (True), or keep the paper's reward.
    """

    def __init__(
        self,
        env: gym.Env,
        objective_bonus: float = 500.0,
        failure_penalty: float = 1000.0,
        scale: float = 0.01,
        progress: bool = True,
    ):
        super().__init__(env)
        for label, value in (
            ("objective_bonus", objective_bonus),
            ("failure_penalty", failure_penalty),
            ("scale", scale),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"TrainingReward: {label} must be a finite number, got {value!r}")
        if scale <= 0:
            raise ValueError(f"TrainingReward: scale must be > 0, got {scale!r}")
        self.objective_bonus = float(objective_bonus)
        self.failure_penalty = float(failure_penalty)
        self.scale = float(scale)
        self.progress = bool(progress)
        self._w3 = float(self.env.unwrapped.config.weights[_DISTANCE])
        self._previous_distance: float | None = None

    def reset(self, **kwargs):
        self._previous_distance = None
        return self.env.reset(**kwargs)

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        shaped = float(reward)
        if self.progress:
            phi3 = float(info["features"][_DISTANCE])
            previous = phi3 if self._previous_distance is None else self._previous_distance
            shaped -= self._w3 * previous
            self._previous_distance = phi3
        result = info.get("result")
        if result == "objective":
            shaped += self.objective_bonus
        elif result is not None:
            shaped -= self.failure_penalty
        if terminated or truncated:
            info["is_success"] = info.get("outcome") == "success"
        return observation, shaped * self.scale, terminated, truncated, info


def make_env(
    opponent="mixed", config: RoundaboutConfig | dict | None = None, threads: int | None = 1
) -> gym.Env:
    """The Gymnasium view (car_0 vs ``opponent``); also sets torch to ``threads`` threads in the
    process that makes it (a ``SubprocVecEnv`` worker). Module-level, so it pickles."""
    import roundabout_env  # noqa: F401  (registers ENV_ID in this process)

    if threads is not None:
        set_torch_threads(threads)
    return gym.make(ENV_ID, opponent=opponent, config=config)


def make_training_env(
    opponent="mixed",
    config: RoundaboutConfig | dict | None = None,
    objective_bonus: float = 500.0,
    failure_penalty: float = 1000.0,
    scale: float = 0.01,
    progress: bool = True,
) -> gym.Env:
    """:func:`make_env` inside :class:`TrainingReward`: what ``train`` hands to ``make_vec_env``."""
    return TrainingReward(
        make_env(opponent, config),
        objective_bonus=objective_bonus,
        failure_penalty=failure_penalty,
        scale=scale,
        progress=progress,
    )

"""The policy protocol: what drives a car, from its own observation and info only."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from roundabout_env import RoundaboutConfig
from roundabout_env.observations import OBS_SIZE


@runtime_checkable
class Policy(Protocol):
    """A driver. ``reset`` is called once per episode, ``act`` once per step of its car.

    A policy sees only its own car's observation (float32 (25,)) and info dict (see
    :class:`roundabout_env.RoundaboutParallelEnv`), never the env object or the other car's policy.
    """

    name: str

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None: ...

    def act(self, observation: np.ndarray, info: dict) -> int: ...


def check_observation(observation, policy_name: str) -> np.ndarray:
    """The observation as a float64 (OBS_SIZE,) array, or a ValueError saying what is wrong."""
    array = np.asarray(observation, dtype=np.float64)
    if array.shape != (OBS_SIZE,):
        raise ValueError(f"{policy_name}: observation must have shape ({OBS_SIZE},), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{policy_name}: observation contains NaN or inf at indices {np.flatnonzero(~np.isfinite(array)).tolist()}")
    return array


class RandomPolicy:
    """Uniformly random actions from a seeded generator."""

    name = "random"

    def __init__(self):
        self._rng = np.random.default_rng()
        self._n_actions = 6

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)
        self._n_actions = config.n_actions

    def act(self, observation, info) -> int:
        check_observation(observation, self.name)
        return int(self._rng.integers(self._n_actions))

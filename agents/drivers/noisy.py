"""The noisy level-k driver: a level-k driver that, with probability ε, applies a uniformly random
action instead (the "trembling hand" of behavioural game theory).

Each decision draws one uniform number and one random action from a generator made from the reset
seed, so the same seed gives the same actions. On a noisy step no search is run (the random
action does not need it); on the others the decision is exactly
:class:`agents.drivers.level_k.LevelKPolicy`'s.
"""

from __future__ import annotations

import numpy as np

from agents.drivers.level_k import LevelKPolicy
from agents.drivers.params import check_level, check_number
from agents.policy import check_config, check_flag, check_info, check_observation, check_reset
from roundabout_env import RoundaboutConfig


class NoisyLevelKPolicy:
    """Level-k with probability 1 − ε, a uniformly random action (of all A) with probability ε.

    Args:
        k: the level (1 or 2 are the paper's types; any k >= 0 works).
        epsilon: ε in [0, 1] (0: the exact level-k driver; 1: the random driver).
        exhaustive: the reference search instead of branch and bound (the same actions).

    ``noisy_steps`` flags, per decision, whether the random action was applied.
    """

    def __init__(self, k: int = 1, epsilon: float = 0.1, exhaustive: bool = False):
        self.k = check_level("noisy", "k", k)
        self.epsilon = check_number("noisy", "epsilon", epsilon, 0.0, 1.0)
        check_flag("exhaustive", exhaustive, "noisy policy")
        self.name = f"noisy{self.k}"
        self.params = {"k": self.k, "epsilon": self.epsilon}
        self._driver = LevelKPolicy(self.k, exhaustive)
        self._rng: np.random.Generator | None = None
        self._n_actions = 6
        self._n_cars = 2
        self.noisy_steps: list[bool] = []

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        check_config(config, self.name)
        self._driver.reset(agent, config, seed)
        self._rng = np.random.default_rng(seed)
        self._n_actions = config.n_actions
        self._n_cars = config.n_cars
        self.noisy_steps = []

    def act(self, observation, info) -> int:
        check_reset(self._rng is not None, self.name)
        check_observation(observation, self.name, self._n_cars)
        check_info(info, self.name, self._n_cars)
        noisy = bool(self._rng.random() < self.epsilon)
        random_action = int(self._rng.integers(self._n_actions))  # drawn every step: one stream per seed
        self.noisy_steps.append(noisy)
        return random_action if noisy else self._driver.act(observation, info)

"""The noisy level-k driver: a level-k driver that, with probability ε, applies a uniformly random
action instead (the "trembling hand" of behavioural game theory).

Each decision draws one uniform number and one random action from a generator made from the car's
policy seed, so the same seed gives the same actions. On a noisy step no search is run (the random
action does not need it); on the others the decision is exactly
:class:`agents.drivers.level_k.LevelKPolicy`'s (its driver's).
"""

from __future__ import annotations

import numpy as np

from agents.drivers.level_k import LevelKDriver
from agents.drivers.params import check_level, check_number
from agents.policy import DriverPolicy, check_bind, check_flag
from roundabout_env import RoundaboutConfig
from roundabout_env.vector_env import VectorTraffic


class NoisyLevelKDriver:
    """Level-k with probability 1 − ε, a uniformly random action (of all A) with probability ε,
    for any car among N in B copies (:class:`agents.policy.Driver`).

    Args:
        k: the level (1 or 2 are the paper's types; any k >= 0 works).
        epsilon: ε in [0, 1] (0: the exact level-k driver; 1: the random driver).
        exhaustive: the reference search instead of branch and bound (the same actions).
        threads: numba threads of the level-k driver's loop over the copies.

    ``noisy_steps`` (a view attribute) flags, per decision of a car, whether the random action was
    applied.
    """

    view_attributes = ("noisy_steps",)

    def __init__(self, k: int = 1, epsilon: float = 0.1, exhaustive: bool = False, threads: int = 1):
        self.k = check_level("noisy", "k", k)
        self.epsilon = check_number("noisy", "epsilon", epsilon, 0.0, 1.0)
        check_flag("exhaustive", exhaustive, "noisy policy")
        self.name = f"noisy{self.k}"
        self.params = {"k": self.k, "epsilon": self.epsilon}
        self.level_k = LevelKDriver(self.k, exhaustive=exhaustive, threads=threads)
        self._rngs: list | None = None

    def set_threads(self, threads: int) -> None:
        self.level_k.set_threads(threads)

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        num_envs = check_bind(config, num_envs, self.name)
        self.level_k.bind(num_envs, config)
        self._n_actions = config.n_actions
        self._rngs = [[None] * config.n_cars for _ in range(num_envs)]
        self._noisy = [[[] for _ in range(config.n_cars)] for _ in range(num_envs)]
        self._level_mask = np.zeros((num_envs, config.n_cars), dtype=bool)
        self._random = np.zeros((num_envs, config.n_cars), dtype=np.int64)

    def reset(self, copy: int, seeds: tuple) -> None:
        if self._rngs is None:
            raise RuntimeError(f"{self.name}: used before bind(num_envs, config)")
        self.level_k.reset(copy, seeds)
        self._rngs[copy] = [np.random.default_rng(seed) for seed in seeds]
        self._noisy[copy] = [[] for _ in seeds]

    def reset_car(self, copy: int, car: int, seed) -> None:
        if self._rngs is None:
            raise RuntimeError(f"{self.name}: used before bind(num_envs, config)")
        self.level_k.reset_car(copy, car, seed)
        self._rngs[copy][car] = np.random.default_rng(seed)
        self._noisy[copy][car] = []

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        """Each masked car draws (noisy?, a random action) from its generator, every decision (one
        stream per seed); the level-k driver decides for the cars that are not noisy."""
        self._level_mask[:] = mask
        for b, car in zip(*np.nonzero(mask)):
            rng = self._rngs[b][car]
            noisy = bool(rng.random() < self.epsilon)
            self._random[b, car] = int(rng.integers(self._n_actions))
            self._noisy[b][car].append(noisy)
            self._level_mask[b, car] = not noisy
        self.level_k.act(traffic, self._level_mask, out)
        noisy_now = mask & ~self._level_mask
        out[noisy_now] = self._random[noisy_now]

    def view_attribute(self, name: str, copy: int, car: int):
        """``noisy_steps``: car's flags in copy, one per decision."""
        return self._noisy[copy][car]


class NoisyLevelKPolicy(DriverPolicy):
    """The noisy level-k driver of one car (the scalar view of :class:`NoisyLevelKDriver`;
    ``k``, ``epsilon``, ``exhaustive`` as there; ``noisy_steps`` its flags)."""

    driver_class = NoisyLevelKDriver

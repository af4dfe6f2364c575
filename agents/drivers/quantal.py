"""The quantal level-k driver: level-k reasoning with a softmax over its first action.

The quantal level-k model of behavioural game theory (Stahl and Wilson; Camerer, Ho and Chong):
a level-k driver predicts the other cars' level-(k−1) sequences exactly as
:class:`agents.drivers.level_k.LevelKPolicy` does, but instead of always applying the first action
of its best response it draws the first action γ with probability

    P(γ) ∝ exp(Q(γ) / τ),

where Q(γ) is the best cumulative reward Σ λ^j R over the sequences that start with γ against
the predicted trajectory. Q comes from the same exact search
(:func:`agents.drivers.game.level_values`, the branch and bound with one exact search per first
action, compiled with the level-k driver's game), no second copy of it.

**What τ means.** Q is in the units of the stage reward R = wᵀΦ with w = [1000, 500, 5, 100, 50, 1]:
one unit is 1 m/s of speed held for one step, or 0.2 m of distance to go; an s-zone overlap costs
100, a collision 1000. So τ = 1 is sharp: an action one step of speed control worse (0.625 m/s
for a step, ≈ 0.6 units) keeps about half the best action's probability, an action that costs an
s-zone overlap has probability ≈ e^−100. τ → 0 is the exact level-k driver; τ → ∞ is uniform.

**Actions of equal value count once.** At v = v_max accelerating is maintaining, and near v = 0
decelerating is the hard brake: the two give the same next pose, the same subtree and
bit-identical Q. And where every move is worth exactly the same (the objective is reached
whatever the car does next), several distinct moves tie exactly. Actions whose Q is bit-identical
form one choice, with the probability exp(Q/τ) of one action, on the smallest of their indices
(the exact search's tie-break). So at a tiny τ the driver applies exactly the level-k driver's
action, and the adaptive controller, which compares the applied action with its predictions,
sees what the level-k driver would have reported; at a large τ the choices (not the actions)
become equally likely.

Randomness: one uniform number per decision, from a generator made from the car's policy seed, so
the same seed gives the same actions (in any copy of the vector env).
"""

from __future__ import annotations

import numpy as np

from agents.drivers.game import LEVEL_K_VALUES, PlannerDriver
from agents.drivers.params import check_level, check_number
from agents.policy import DriverPolicy, check_flag
from roundabout_env import RoundaboutConfig
from roundabout_env.vector_env import VectorTraffic


def tie_representatives(q: np.ndarray) -> list[int]:
    """For each action, the smallest action index of bit-identical Q (its choice)."""
    seen: dict[float, int] = {}
    return [seen.setdefault(float(value), action) for action, value in enumerate(q)]


def quantal_probabilities(q: np.ndarray, representative: list[int], temperature: float) -> np.ndarray:
    """P(γ) ∝ exp(Q(γ)/τ) over the choices; each choice's probability on its representative
    action (:func:`tie_representatives`), 0 on the actions that tie with a smaller one."""
    q = np.asarray(q, dtype=np.float64)
    chosen = sorted(set(representative))
    values = q[chosen]
    weights = np.exp((values - values.max()) / temperature)
    probabilities = np.zeros(len(q))
    probabilities[chosen] = weights / weights.sum()
    return probabilities


def quantal_choice(probabilities: np.ndarray, u: float) -> int:
    """The action of uniform draw u in [0, 1) under ``probabilities`` (never one that ties with a
    smaller action, even through rounding at the edge)."""
    cumulative = np.cumsum(probabilities)
    action = min(int(np.searchsorted(cumulative, u * cumulative[-1], side="right")), len(cumulative) - 1)
    while probabilities[action] == 0.0:
        action -= 1
    return action


class QuantalLevelKDriver(PlannerDriver):
    """Quantal level-k drivers (see the module docstring) of any car among N in B copies.

    Args:
        k: the level (1 or 2 are the paper's types; any k >= 0 works).
        temperature: τ > 0 in reward units (τ = 1 is sharp; see the module docstring).
        exhaustive: search every node (the reference search) instead of branch and bound; the
            same Q values, only slower.
        threads: threads deciding the copies' values (:class:`~agents.drivers.game.PlannerDriver`).

    ``probabilities`` (a view attribute) is each car's last decision's P(γ) (A,), for inspection.
    """

    kind = LEVEL_K_VALUES
    view_attributes = ("probabilities",)

    def __init__(self, k: int = 1, temperature: float = 1.0, exhaustive: bool = False, threads: int = 1):
        self.k = check_level("quantal", "k", k)
        self.temperature = check_number("quantal", "temperature", temperature, 0.0, low_open=True)
        self.name = f"quantal{self.k}"
        check_flag("exhaustive", exhaustive, "quantal policy")
        super().__init__(exhaustive, threads)
        self.params = {"k": self.k, "temperature": self.temperature}

    def levels_needed(self) -> int:
        return self.k + 1

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        super().bind(num_envs, config)
        self._levels[:] = self.k
        self._rngs = [[None] * config.n_cars for _ in range(self.num_envs)]
        self._probabilities = [[None] * config.n_cars for _ in range(self.num_envs)]

    def reset(self, copy: int, seeds: tuple) -> None:
        self.check_bound()
        self._rngs[copy] = [np.random.default_rng(seed) for seed in seeds]
        self._probabilities[copy] = [None] * len(seeds)

    def reset_car(self, copy: int, car: int, seed) -> None:
        self.check_bound()
        self._rngs[copy][car] = np.random.default_rng(seed)
        self._probabilities[copy][car] = None

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        super().act(traffic, mask, out)  # Q of every masked (copy, car) into self._values
        for b, car in zip(*np.nonzero(mask)):
            q = self._values[b, car]
            probabilities = quantal_probabilities(q, tie_representatives(q), self.temperature)
            self._probabilities[b][car] = probabilities
            out[b, car] = quantal_choice(probabilities, self._rngs[b][car].random())

    def view_attribute(self, name: str, copy: int, car: int):
        """``probabilities``: car's last P(γ) in copy (None before its first decision)."""
        return self._probabilities[copy][car]


class QuantalLevelKPolicy(DriverPolicy):
    """The quantal level-k driver of one car (the scalar view of :class:`QuantalLevelKDriver`;
    ``k``, ``temperature``, ``exhaustive`` as there; ``probabilities`` its last P(γ))."""

    driver_class = QuantalLevelKDriver

"""The quantal level-k driver: level-k reasoning with a softmax over its first action.

The quantal level-k model of behavioural game theory (Stahl and Wilson; Camerer, Ho and Chong):
a level-k driver predicts the other car's level-(k−1) sequence exactly as
:class:`agents.drivers.level_k.LevelKPolicy` does, but instead of always applying the first action
of its best response it draws the first action γ with probability

    P(γ) ∝ exp(Q(γ) / τ),

where Q(γ) is the best cumulative reward Σ λ^j R over the sequences that start with γ against
the predicted trajectory. Q comes from the same exact search
(:meth:`agents.drivers.level_k.GameSnapshot.first_action_values`, the branch and bound with one exact
search per first action), no second copy of it.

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

Randomness: one uniform number per decision, from a generator made from the reset seed, so the
same seed gives the same actions.
"""

from __future__ import annotations

import numpy as np

from agents.drivers.level_k import GameSnapshot, agent_index, node_caches, shared_model
from agents.drivers.params import check_level, check_number
from agents.policy import check_config, check_flag, check_info, check_observation, check_reset
from roundabout_env import RoundaboutConfig


def first_action_q(game: GameSnapshot, car: int, k: int) -> np.ndarray:
    """Q(γ) (A,): the best cumulative reward of each first action of ``car``'s level-k best
    response, against exactly the prediction the level-k driver makes (the other cars held still
    for k = 0, their level-(k−1) sequences for k ≥ 1, none that have left;
    :meth:`agents.drivers.level_k.GameSnapshot.predictions`)."""
    return game.first_action_values(car, game.predictions(car, k))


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


class QuantalLevelKPolicy:
    """Quantal level-k driver (see the module docstring).

    Args:
        k: the level (1 or 2 are the paper's types; any k >= 0 works).
        temperature: τ > 0 in reward units (τ = 1 is sharp; see the module docstring).
        exhaustive: search every node (the reference search) instead of branch and bound; the
            same Q values, only slower.

    ``probabilities`` holds the last decision's P(γ) (A,), for inspection.
    """

    def __init__(self, k: int = 1, temperature: float = 1.0, exhaustive: bool = False):
        self.k = check_level("quantal", "k", k)
        self.temperature = check_number("quantal", "temperature", temperature, 0.0, low_open=True)
        check_flag("exhaustive", exhaustive, "quantal policy")
        self.exhaustive = exhaustive
        self.name = f"quantal{self.k}"
        self.params = {"k": self.k, "temperature": self.temperature}
        self._model = None
        self._rng: np.random.Generator | None = None
        self.probabilities: np.ndarray | None = None

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        check_config(config, self.name)
        self._car = agent_index(agent, config.n_cars)
        self._model = shared_model(config)
        self._caches = node_caches(config)
        self._rng = np.random.default_rng(seed)

    def act(self, observation, info) -> int:
        check_reset(self._model is not None, self.name)
        n_cars = self._model.config.n_cars
        check_observation(observation, self.name, n_cars)
        check_info(info, self.name, n_cars)
        game = GameSnapshot(self._model, info, exhaustive=self.exhaustive, caches=self._caches)
        q = first_action_q(game, self._car, self.k)
        self.probabilities = quantal_probabilities(q, tie_representatives(q), self.temperature)
        u = self._rng.random()
        cumulative = np.cumsum(self.probabilities)
        action = int(np.searchsorted(cumulative, u * cumulative[-1], side="right"))
        action = min(action, len(cumulative) - 1)
        while self.probabilities[action] == 0.0:  # never land on a tied action (rounding at the edge)
            action -= 1
        return action

"""The adaptive game-theoretic controller (docs/design.md section 1; the paper's section IV-A),
for any number of cars.

The ego keeps one belief P2_j per other car j, the probability that car j is type-2
(aggressive), P2_j(0) = 0.5. At every step:

1. Belief update, car by car. If at the previous state the type-1 and type-2 predictions of car
   j's first action differed (a critical state *of car j*), car j's applied action
   ``info["last_action"]["car_j"]`` is compared with both: η_j is the type whose prediction is
   nearest in (a, ω), by argmin_k (a − a_k)² + (ω − ω_k)² [T-ITS]; then
   P2_j ← (1 − β) P2_j + β·1{η_j = 2}, β = 0.6. On an exact tie in that distance, outside car j's
   critical states, or once car j has left, P2_j is not updated.
2. Prediction: each other car on the road follows its type-2 (level-2) sequence if P2_j ≥ 0.5,
   else its type-1 (level-1) sequence, each computed with the roles switched (a level-k car
   best-responds to the level-(k−1) sequences of all the others, :mod:`agents.drivers.level_k`).
3. The ego best-responds to all those predicted trajectories at once and applies the first action.

A decision among N cars costs 3N − 1 searches (level 0 and 1 of every car, level 2 of the
others, the ego's response), each (car, level) computed once. With two cars this is the paper's
controller exactly.

``car_beliefs`` maps each other car's name to its history P2_j(0), P2_j(1), ...: one value per
decision, after that step's update; ``beliefs`` is the first other car's history (with two cars,
the opponent's, as the paper plots it). ``critical`` flags, per decision, whether the state was
critical for any other car; ``car_critical`` per car.
"""

from __future__ import annotations

import numpy as np

from agents.drivers.game import type_evidence, updated_belief
from agents.drivers.level_k import GameSnapshot, agent_index, node_caches, shared_model
from agents.policy import applied_action, check_config, check_flag, check_info, check_observation, check_reset
from roundabout_env import RoundaboutConfig, agent_names


def nearest_type(applied: int, type1_action: int, type2_action: int, controls: np.ndarray) -> int | None:
    """:func:`type_evidence` with None on an exact tie."""
    eta = type_evidence(int(applied), int(type1_action), int(type2_action), controls)
    return None if eta == 0 else int(eta)


class AdaptivePolicy:
    """Adaptive level-k controller with one belief P2 per other car.

    Args:
        beta: update step size β in [0, 1] (paper: 0.6).
        prior: P2(0), the initial probability that another car is type-2 (paper: 0.5).
        exhaustive: search every node (the reference) instead of branch and bound; the same
            decisions, only slower.
    """

    name = "adaptive"

    def __init__(self, beta: float = 0.6, prior: float = 0.5, exhaustive: bool = False):
        for label, value in (("beta", beta), ("prior", prior)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
                raise ValueError(f"adaptive policy: {label} must be a number in [0, 1], got {value!r}")
        check_flag("exhaustive", exhaustive, "adaptive policy")
        self.exhaustive = exhaustive
        self.beta = float(beta)
        self.prior = float(prior)
        self._model = None
        self._car = 0
        self._agents = agent_names(2)
        self._others: list[int] = [1]
        self.car_beliefs: dict[str, list[float]] = {}
        self.car_critical: dict[str, list[bool]] = {}
        self.critical: list[bool] = []
        self._pending: dict[int, object] = {}

    @property
    def beliefs(self) -> list[float]:
        """The first other car's P2 history (with two cars: the opponent's), one value per decision."""
        if not self._others:
            return []
        return self.car_beliefs.get(self._agents[self._others[0]], [])

    @property
    def belief(self) -> float:
        """Current P2 of the first other car (with two cars: the opponent)."""
        return self.beliefs[-1] if self.beliefs else self.prior

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        check_config(config, self.name)
        self._car = agent_index(agent, config.n_cars)
        self._model = shared_model(config)
        self._caches = node_caches(config)
        self._agents = agent_names(config.n_cars)
        self._others = [j for j in range(config.n_cars) if j != self._car]
        self.car_beliefs = {self._agents[j]: [] for j in self._others}
        self.car_critical = {self._agents[j]: [] for j in self._others}
        self.critical = []
        self._pending = {}

    def _observed_type(self, info: dict, car: int) -> int | None:
        """η of car's applied action at the previous state, critical for car, or None (no
        update: the previous state was not critical for it, it has left, or a tie).
        Subclasses estimate η differently (the explicit controller: NN_C)."""
        applied = applied_action(info, car)
        if car not in self._pending or applied is None:
            return None
        type1_action, type2_action = self._pending[car]
        return nearest_type(int(applied), type1_action, type2_action, self._model.controls)

    def _update_belief(self, info: dict, car: int) -> float:
        history = self.car_beliefs[self._agents[car]]
        p2 = history[-1] if history else self.prior
        if not history:
            return p2
        eta = self._observed_type(info, car)
        if eta is not None:
            p2 = updated_belief(p2, eta, self.beta)
        return p2

    def act(self, observation, info) -> int:
        check_reset(self._model is not None, self.name)
        n_cars = self._model.config.n_cars
        check_observation(observation, self.name, n_cars)
        check_info(info, self.name, n_cars)
        p2 = {}
        for car in self._others:
            p2[car] = self._update_belief(info, car)
            self.car_beliefs[self._agents[car]].append(p2[car])
        return self._decide(observation, info, p2)

    def _decide(self, observation, info: dict, p2: dict[int, float]) -> int:
        """The action at beliefs p2 ({other car index: P2}); records which cars' states are
        critical and keeps in ``_pending`` what the next belief updates need. Subclasses decide
        differently."""
        game = GameSnapshot(self._model, info, exhaustive=self.exhaustive, caches=self._caches)
        ego = self._car
        self._pending = {}
        present = set(game.others(ego))
        predicted = {}
        for car in self._others:
            is_critical = False
            if car in present:
                type1 = game.level_leaf(car, 1)
                type2 = game.level_leaf(car, 2)
                type1_first, type2_first = game.first_action(type1), game.first_action(type2)
                is_critical = type1_first != type2_first
                if is_critical:
                    self._pending[car] = (type1_first, type2_first)
                predicted[car] = game.level_trajectory(car, 2 if p2[car] >= 0.5 else 1)
            self.car_critical[self._agents[car]].append(is_critical)
        self.critical.append(any(self.car_critical[self._agents[car]][-1] for car in self._others))
        leaf, _ = game.best_response(ego, predicted)
        return game.first_action(leaf)

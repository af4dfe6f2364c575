"""The adaptive game-theoretic controller (docs/design.md section 1; the paper's section IV-A).

The ego keeps a belief P2 that the opponent is type-2 (aggressive), P2(0) = 0.5. At every step:

1. Belief update. If at the previous state the type-1 and type-2 predictions of the opponent's
   first action differed (a critical state), the opponent's applied action ``info["last_action"]``
   is compared with both: η is the type whose prediction is nearest in (a, ω), by
   argmin_k (a − a_k)² + (ω − ω_k)² [T-ITS]; then P2 ← (1 − β) P2 + β·1{η = 2}, β = 0.6. On an
   exact tie in that distance, or outside critical states, the belief is not updated.
2. Prediction: the opponent's sequence is its type-2 (level-2) sequence if P2 ≥ 0.5, else its
   type-1 (level-1) sequence, each computed with the roles switched.
3. The ego best-responds to that predicted trajectory and applies the first action.

``beliefs`` is the history P2(0), P2(1), ...: one value per decision, after that step's update.
``critical`` flags, per decision, whether the state was critical.
"""

from __future__ import annotations

import numpy as np

from agents.drivers.level_k import GameSnapshot, agent_index, node_caches, shared_model
from agents.policy import check_config, check_flag, check_info, check_observation, check_reset
from roundabout_env import AGENTS, RoundaboutConfig


def nearest_type(applied: int, type1_action: int, type2_action: int, controls: np.ndarray) -> int | None:
    """1 or 2: the driver type whose predicted action is nearest to the applied one in (a, ω);
    None on an exact tie."""
    d1 = float(np.sum((controls[applied] - controls[type1_action]) ** 2))
    d2 = float(np.sum((controls[applied] - controls[type2_action]) ** 2))
    if d1 == d2:
        return None
    return 1 if d1 < d2 else 2


class AdaptivePolicy:
    """Adaptive level-k controller with belief P2 over the opponent's type.

    Args:
        beta: update step size β in [0, 1] (paper: 0.6).
        prior: P2(0), the initial probability that the opponent is type-2 (paper: 0.5).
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
        self.beliefs: list[float] = []
        self.critical: list[bool] = []
        self._pending: tuple[int, int] | None = None

    @property
    def belief(self) -> float:
        """Current P2, the probability that the opponent is type-2."""
        return self.beliefs[-1] if self.beliefs else self.prior

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        check_config(config, self.name)
        self._car = agent_index(agent)
        self._model = shared_model(config)
        self._caches = node_caches(config)
        self.beliefs = []
        self.critical = []
        self._pending = None

    def _observed_type(self, info: dict) -> int | None:
        """η of the opponent's applied action at the previous (critical) state, or None (no
        update: the previous state was not critical, the opponent has left, or a tie).
        Subclasses estimate η differently (the explicit controller: NN_C)."""
        opponent = AGENTS[1 - self._car]
        applied = info.get("last_action", {}).get(opponent)
        if self._pending is None or applied is None:
            return None
        type1_action, type2_action = self._pending
        return nearest_type(int(applied), type1_action, type2_action, self._model.controls)

    def _update_belief(self, info: dict) -> float:
        p2 = self.belief
        eta = self._observed_type(info)
        if eta is not None:
            p2 = (1.0 - self.beta) * p2 + self.beta * (1.0 if eta == 2 else 0.0)
        return p2

    def act(self, observation, info) -> int:
        check_reset(self._model is not None, self.name)
        check_observation(observation, self.name)
        check_info(info, self.name)
        p2 = self._update_belief(info) if self.beliefs else self.prior
        self.beliefs.append(p2)
        return self._decide(observation, info, p2)

    def _decide(self, observation, info: dict, p2: float) -> int:
        """The action at belief p2; records whether the state is critical and keeps in
        ``_pending`` what the next belief update needs. Subclasses decide differently."""
        game = GameSnapshot(self._model, info, exhaustive=self.exhaustive, caches=self._caches)
        ego, opponent = self._car, 1 - self._car
        if not game.other_present(ego):
            self.critical.append(False)
            self._pending = None
            return game.level_sequence(ego, 0)[0]
        type1 = game.level_leaf(opponent, 1)
        type2 = game.level_leaf(opponent, 2)
        type1_first = game.first_action(type1)
        type2_first = game.first_action(type2)
        is_critical = type1_first != type2_first
        self.critical.append(is_critical)
        self._pending = (type1_first, type2_first) if is_critical else None
        predicted = type2 if p2 >= 0.5 else type1
        leaf, _ = game.best_response(ego, game.trajectory(opponent, predicted))
        return game.first_action(leaf)

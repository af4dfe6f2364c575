"""The explicit (distilled) adaptive controller: the paper's online scheme with three networks.

At every step, as :class:`agents.drivers.adaptive.AdaptivePolicy` does, and with its belief logic (the
same ``_update_belief``; only the η estimate is a network here):

1. Belief update: if NN_B found the previous state critical, NN_C maps (previous state, the
   opponent's applied action) to η ∈ {1, 2} and P2 ← (1 − β) P2 + β·1{η = 2}.
2. NN_B decides whether the current state is critical (ζ), which arms the next update.
3. NN_A gives the ego's action for the current state and η = 2 if P2 ≥ 0.5, else 1.

``beliefs`` and ``critical`` are kept exactly as by the adaptive controller. With the opponent off
the road the state is not critical and NN_A gives the ego's action alone (its opponent-token is
empty). The nets run in numpy (:class:`agents.explicit.nets.NumpyNet`); the weights are read once
per file with torch.
"""

from __future__ import annotations

import numpy as np

from agents.drivers.adaptive import AdaptivePolicy
from agents.explicit.features import STATE_SIZE, FeatureBuilder
from agents.explicit.model_file import load_model
from agents.policy import applied_action, check_cars, check_config
from roundabout_env import RoundaboutConfig


class ExplicitPolicy(AdaptivePolicy):
    """The adaptive controller with NN_A, NN_B, NN_C in place of the tree searches.

    Args:
        path: weights file (default: the weights shipped in ``agents/models/explicit.pt``).
        beta, prior: as for :class:`~agents.drivers.adaptive.AdaptivePolicy`.
    """

    name = "explicit"

    def __init__(self, path=None, beta: float = 0.6, prior: float = 0.5):
        super().__init__(beta=beta, prior=prior)
        self.nets = load_model(path)
        self.path = self.nets.path
        self.fingerprint = self.nets.payload[
            "sha256"
        ]  # the weights' checksum (agents.policy.model_fingerprint)
        self._builder: FeatureBuilder | None = None
        self._buffer = np.empty(STATE_SIZE)

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        check_config(config, self.name)
        check_cars(
            config, self.name, why="its nets were trained on two-car states; use 'adaptive' for more cars"
        )
        self.nets.check_config(config)
        super().reset(agent, config, seed)
        self._builder = FeatureBuilder(self._model)

    def _observed_type(self, info: dict, car: int) -> int | None:
        """NN_C's η at the previous state (kept in ``_pending`` when NN_B found it critical)."""
        if car not in self._pending:
            return None
        applied = applied_action(info, car)
        if applied is None:
            return None
        return self.nets.eta(self._pending[car], int(applied))

    def _decide(self, observation, info: dict, p2: dict[int, float]) -> int:
        """NN_B: is the state critical; NN_A: the action for η = 2 if p2 >= 0.5 else 1."""
        opponent = 1 - self._car
        x = self.nets.normalise(self._builder.from_info(info, self._car, self._buffer))
        self._pending = {}
        if not info["active"][opponent]:
            self.critical.append(False)
            self.car_critical[self._agents[opponent]].append(False)
            return self.nets.action(x, 1)
        is_critical = self.nets.critical(x)
        self.critical.append(is_critical)
        self.car_critical[self._agents[opponent]].append(is_critical)
        if is_critical:
            self._pending[opponent] = x
        return self.nets.action(x, 2 if p2[opponent] >= 0.5 else 1)

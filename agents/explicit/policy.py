"""The explicit (distilled) adaptive controller: the paper's online scheme with three networks.

At every step, as :class:`agents.drivers.adaptive.AdaptivePolicy` does, and with its belief state
(:class:`agents.drivers.game.AdaptiveState`, the same histories; only the η estimate is a network here):

1. Belief update: if NN_B found the previous state critical, NN_C maps (previous state, the
   opponent's applied action) to η ∈ {1, 2} and P2 ← (1 − β) P2 + β·1{η = 2}.
2. NN_B decides whether the current state is critical (ζ), which arms the next update.
3. NN_A gives the ego's action for the current state and η = 2 if P2 ≥ 0.5, else 1; with
   ``safety_check`` the first of NN_A's actions, best first, that passes a short kinematic
   look-ahead (:mod:`agents.explicit.safety`, not in the paper).

``beliefs`` and ``critical`` are kept exactly as by the adaptive controller. With the opponent off
the road the state is not critical and NN_A gives the ego's action alone (its opponent-token is
empty). The nets run in numpy (:class:`agents.explicit.nets.NumpyNet`); the weights are read once
per file with torch.
"""

from __future__ import annotations

import numpy as np

from agents.drivers.adaptive import AdaptiveDriver, AdaptivePolicy
from agents.drivers.game import updated_belief
from agents.explicit.features import STATE_SIZE, FeatureBuilder
from agents.explicit.model_file import load_model
from agents.explicit.safety import SafetyCheck
from agents.policy import check_cars, check_flag
from roundabout_env import RoundaboutConfig
from roundabout_env.model import shared_model
from roundabout_env.vector_env import VectorTraffic


class ExplicitDriver(AdaptiveDriver):
    """The adaptive controller with NN_A, NN_B, NN_C in place of the tree searches, for car 0 or
    1 of two-car encounters in B copies (:class:`agents.policy.Driver`; its beliefs, critical
    flags and histories are the adaptive driver's).

    Args:
        path: weights file (default: the weights shipped in ``agents/models/explicit.pt``).
        beta, prior: as for :class:`~agents.drivers.adaptive.AdaptiveDriver`.
        safety_check: true to take NN_A's best action that passes the look-ahead of
            :mod:`agents.explicit.safety` (an addition to the paper's scheme), false (the default)
            for NN_A's action as the paper applies it.
    """

    name = "explicit"

    def __init__(self, path=None, beta: float = 0.6, prior: float = 0.5, safety_check: bool = False):
        super().__init__(beta=beta, prior=prior)
        check_flag("safety_check", safety_check, "explicit")
        self.safety_check = safety_check
        self.nets = load_model(path)
        self.path = self.nets.path
        self.fingerprint = self.nets.payload[
            "sha256"
        ]  # the weights' checksum (agents.policy.model_fingerprint)
        self._buffer = np.empty(STATE_SIZE)

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        check_cars(
            config, self.name, why="its nets were trained on two-car states; use 'adaptive' for more cars"
        )
        self.nets.check_config(config)
        super().bind(num_envs, config)
        model = shared_model(config)
        self._builder = FeatureBuilder(model)
        self._safety = SafetyCheck(model) if self.safety_check else None
        #: the normalised state of each (copy, car)'s last decision, where NN_B found it critical
        self.critical_states: dict[tuple[int, int], np.ndarray] = {}
        #: NN_C's η of each (copy, car)'s last belief update (None: no update at that decision)
        self.last_eta: dict[tuple[int, int], int | None] = {}

    def reset(self, copy: int, seeds: tuple) -> None:
        super().reset(copy, seeds)
        for car in range(2):
            self.critical_states.pop((copy, car), None)
            self.last_eta.pop((copy, car), None)

    def _decide(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        """Per masked (copy, car): the belief update by NN_C's η at the previous state if NN_B
        found it critical; NN_B: is the state critical; NN_A: the action for η = 2 if P2 ≥ 0.5
        else 1 (alone on the road: NN_A's action alone, not critical)."""
        self.check_bound()
        state = self._adaptive
        for b, car in zip(*np.nonzero(mask)):
            opponent = 1 - car
            previous = self.critical_states.pop((b, car), None)
            applied = int(traffic.last_action[b, opponent])
            self.last_eta[(b, car)] = None
            if not state.decided[b, car]:
                state.beliefs[b, car, opponent] = self.prior
            elif previous is not None and applied >= 0:
                eta = self.last_eta[(b, car)] = self.nets.eta(previous, applied)
                state.beliefs[b, car, opponent] = updated_belief(
                    state.beliefs[b, car, opponent], eta, self.beta
                )
            state.decided[b, car] = True
            x = self.nets.normalise(self._builder.from_traffic(traffic, b, car, self._buffer))
            is_critical = bool(traffic.active[b, opponent]) and self.nets.critical(x)
            state.critical[b, car, opponent] = is_critical
            if is_critical:
                self.critical_states[(b, car)] = x
            eta = 2 if traffic.active[b, opponent] and state.beliefs[b, car, opponent] >= 0.5 else 1
            out[b, car] = self._action(x, eta, traffic, b, car)

    def _action(self, x: np.ndarray, eta: int, traffic: VectorTraffic, b: int, car: int) -> int:
        """NN_A's action for η, through the safety check when it is on."""
        if self._safety is None:
            return self.nets.action(x, eta)
        return self._safety.action(self.nets.action_logits(x, eta), traffic, b, car)


class ExplicitPolicy(AdaptivePolicy):
    """The explicit controller of one car (the scalar view of :class:`ExplicitDriver`; ``path``,
    ``beta``, ``prior`` as there); its beliefs and critical flags read as the adaptive controller's."""

    driver_class = ExplicitDriver

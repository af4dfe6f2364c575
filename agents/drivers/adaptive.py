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

A decision among N cars costs at most 3N searches (level 0 and 1 of every car, level 2 of the
others, the ego's response), each (car, level) computed once. With two cars this is the paper's
controller exactly.

``car_beliefs`` maps each other car's name to its history P2_j(0), P2_j(1), ...: one value per
decision, after that step's update; ``beliefs`` is the first other car's history (with two cars,
the opponent's, as the paper plots it). ``critical`` flags, per decision, whether the state was
critical for any other car; ``car_critical`` per car.
"""

from __future__ import annotations

import numpy as np

from agents.drivers.game import ADAPTIVE, PlannerDriver, type_evidence
from agents.policy import DriverPolicy, check_flag
from roundabout_env import RoundaboutConfig, agent_names
from roundabout_env.vector_env import VectorTraffic


def nearest_type(applied: int, type1_action: int, type2_action: int, controls: np.ndarray) -> int | None:
    """:func:`agents.drivers.game.type_evidence` with None on an exact tie."""
    eta = type_evidence(int(applied), int(type1_action), int(type2_action), controls)
    return None if eta == 0 else int(eta)


def check_belief_parameters(beta, prior, what: str = "adaptive policy") -> tuple[float, float]:
    """(β, P2(0)) as floats in [0, 1], or a ValueError."""
    for label, value in (("beta", beta), ("prior", prior)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
            raise ValueError(f"{what}: {label} must be a number in [0, 1], got {value!r}")
    return float(beta), float(prior)


class AdaptiveDriver(PlannerDriver):
    """Adaptive level-k controllers (:class:`agents.policy.Driver`) of any car among N in B
    copies, with one belief P2 per (copy, car, other car): the compiled decision
    :func:`agents.drivers.game.adaptive_action`.

    Args:
        beta: update step size β in [0, 1] (paper: 0.6).
        prior: P2(0), the initial probability that another car is type-2 (paper: 0.5).
        exhaustive: search every node (the reference) instead of branch and bound; the same
            decisions, only slower.
        threads: threads deciding the copies (:class:`~agents.drivers.game.PlannerDriver`).

    Per (copy, car) it keeps the histories a scalar view reads (``view_attributes``): each other
    car's P2 after every decision, whether each decision's state was critical for it, and for
    any of them.
    """

    kind = ADAPTIVE
    name = "adaptive"
    view_attributes = ("car_beliefs", "car_critical", "critical", "beliefs", "belief")

    def __init__(self, beta: float = 0.6, prior: float = 0.5, exhaustive: bool = False, threads: int = 1):
        self.beta, self.prior = check_belief_parameters(beta, prior)
        check_flag("exhaustive", exhaustive, "adaptive policy")
        super().__init__(exhaustive, threads)

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        super().bind(num_envs, config)
        self._agents = agent_names(config.n_cars)
        self._history: list[dict] = [{} for _ in range(self.num_envs)]

    def reset(self, copy: int, seeds: tuple) -> None:
        self.check_bound()
        state = self._adaptive
        state.beliefs[copy] = self.prior
        state.decided[copy] = False
        state.pending[copy] = -1
        state.critical[copy] = False
        self._history[copy] = {}

    def reset_car(self, copy: int, car: int, seed) -> None:
        """A new car in row ``car``: its beliefs of every other car, and every other car's belief
        of it, back to the prior; its histories empty."""
        self.check_bound()
        state = self._adaptive
        state.beliefs[copy, car, :] = self.prior
        state.beliefs[copy, :, car] = self.prior
        state.decided[copy, car] = False
        state.pending[copy, car] = -1
        state.pending[copy, :, car] = -1
        state.critical[copy, car] = False
        state.critical[copy, :, car] = False
        self._history[copy].pop(car, None)

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        self._decide(traffic, mask, out)
        self._record(mask)

    def _decide(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        """The decisions, updating the beliefs, pending actions and critical flags of
        ``self._adaptive`` (:class:`agents.drivers.game.AdaptiveState`). Subclasses decide
        differently (the explicit controller: its nets)."""
        super().act(traffic, mask, out)

    def _record(self, mask: np.ndarray) -> None:
        state = self._adaptive
        for b, car in zip(*np.nonzero(mask)):
            history = self._history[b].get(car)
            if history is None:
                others = [j for j in range(len(self._agents)) if j != car]
                history = self._history[b][car] = ({j: [] for j in others}, {j: [] for j in others}, [])
            beliefs, critical, any_critical = history
            for j in beliefs:
                beliefs[j].append(float(state.beliefs[b, car, j]))
                critical[j].append(bool(state.critical[b, car, j]))
            any_critical.append(bool(state.critical[b, car].any()))

    def view_attribute(self, name: str, copy: int, car: int):
        """Car's histories in copy: ``car_beliefs`` {other agent: [P2 per decision]},
        ``car_critical`` {other agent: [bool per decision]}, ``critical`` [bool per decision: for
        any other car], ``beliefs`` the first other car's P2 history (with two cars: the
        opponent's, as the paper plots it), ``belief`` its current P2 (the prior before the first
        decision)."""
        others = [j for j in range(len(self._agents)) if j != car]
        beliefs, critical, any_critical = self._history[copy].get(
            car, ({j: [] for j in others}, {j: [] for j in others}, [])
        )
        if name == "car_beliefs":
            return {self._agents[j]: history for j, history in beliefs.items()}
        if name == "car_critical":
            return {self._agents[j]: history for j, history in critical.items()}
        if name == "critical":
            return any_critical
        first = beliefs.get(others[0], []) if others else []
        if name == "beliefs":
            return first
        return first[-1] if first else self.prior


class AdaptivePolicy(DriverPolicy):
    """Adaptive level-k controller with one belief P2 per other car, for one car (the scalar view
    of :class:`AdaptiveDriver`; ``beta``, ``prior``, ``exhaustive`` as there). ``car_beliefs``,
    ``beliefs``, ``belief``, ``critical`` and ``car_critical`` read this car's histories."""

    driver_class = AdaptiveDriver

"""How often the explicit controller does what the exact adaptive controller would, along its
own trajectories (:func:`agreement`); and how often a distilled level-k driver does what the exact
level-k driver would, along its own (:func:`level_agreement`).

The explicit controller drives car_0 against the paper's test opponent (``mixed``: a level-1 or
level-2 driver drawn from the seed) on the seeded random encounters 0..N-1, the encounters of
``roundabout reproduce``. At every decision the exact solver is asked, on the same traffic state
and with the *explicit controller's* belief P2 (the same belief history), what the adaptive
controller would do: the first action of the ego's best response to the opponent's type-η
trajectory, η = 2 if P2 ≥ 0.5 else 1. Counted:

* action agreement: explicit action == exact action, over all decisions; also counted with exact
  ties (the explicit action is one of the equally best first actions) and the share of
  decisions whose regret (best value − value of the explicit action, in reward units; 5 = 1 m of
  distance to go) is below 1;
* critical agreement: NN_B's ζ == the exact ζ (opponent on the road);
* η agreement: at belief updates where both the explicit and the exact controller see the
  previous state as critical, NN_C's η == nearest_type's η (exact ties excluded);
* the closed-loop outcome of each encounter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.distill.labels import action_values, label_snapshot
from agents.drivers.adaptive import nearest_type
from agents.drivers.level_k import GameSnapshot
from agents.explicit.policy import ExplicitPolicy
from agents.policy import agent_index, applied_action
from roundabout_env.model import shared_model


class ShadowedExplicitPolicy(ExplicitPolicy):
    """The explicit controller, with the exact solver's answer recorded beside each decision."""

    name = "explicit"

    def reset(self, agent, config, seed=None):
        super().reset(agent, config, seed)
        self.log: list[dict] = []
        self._exact_pending: tuple[int, int] | None = None

    def act(self, observation, info) -> int:
        applied = applied_action(info, 1 - self._car)
        nn_pending = (0, self._car) in self.driver.critical_states
        action = super().act(observation, info)
        p2 = self.beliefs[-1]
        game = GameSnapshot(shared_model(self.driver.config), info)
        type1, type2, best1, best2 = label_snapshot(game, self._car)
        exact_eta = None
        if nn_pending and self._exact_pending is not None and applied is not None and len(self.beliefs) > 1:
            exact_eta = nearest_type(int(applied), *self._exact_pending, game.model.controls)
        nn_eta = self.driver.last_eta.get((0, self._car)) if nn_pending and applied is not None else None
        present = type1 >= 0
        exact_critical = present and type1 != type2
        opponent = 1 - self._car
        predicted = (
            None
            if not present
            else game.trajectory(opponent, game.level_leaf(opponent, 2 if p2 >= 0.5 else 1))
        )
        q = action_values(game, self._car, predicted)
        regret = float(q.max() - q[action])
        self._exact_pending = (type1, type2) if exact_critical else None
        self.log.append(
            {
                "action": int(action),
                "exact_action": int(best2 if p2 >= 0.5 else best1),
                "regret": regret,
                "critical": bool(self.critical[-1]),
                "exact_critical": bool(exact_critical),
                "present": bool(present),
                "eta": nn_eta,
                "exact_eta": exact_eta,
            }
        )
        return action


@dataclass
class AgreementSummary:
    episodes: int
    decisions: int
    action_agreement: float
    optimal_rate: float
    regret_below_1: float
    critical_agreement: float
    critical_decisions: int
    eta_agreement: float
    eta_updates: int
    success_rate: float
    outcomes: dict

    def lines(self) -> list[str]:
        return [
            f"episodes: {self.episodes}, decisions of the explicit controller: {self.decisions}",
            "action agreement with the exact adaptive controller (same belief history): "
            f"{100 * self.action_agreement:.2f} %",
            f"  an optimal action (exact ties count): {100 * self.optimal_rate:.2f} %; regret below 1 reward "
            f"unit (0.2 m of distance): {100 * self.regret_below_1:.2f} %",
            f"critical-state (NN_B) agreement: {100 * self.critical_agreement:.2f} % (exact critical states: "
            f"{self.critical_decisions})",
            f"η (NN_C) agreement at belief updates: {100 * self.eta_agreement:.2f} % of {self.eta_updates}",
            f"closed-loop success of the explicit controller: {100 * self.success_rate:.1f} %  outcomes "
            f"{self.outcomes}",
        ]


def _episode(job) -> dict:
    seed, path = job
    import roundabout_env
    from agents.experiments.runner import run_episode
    from agents.registry import make_policy

    env = roundabout_env.parallel_env()
    ego = ShadowedExplicitPolicy(path=path)
    result = run_episode(env, {"car_0": ego, "car_1": make_policy("mixed")}, seed=seed)
    return {"seed": seed, "outcome": result.outcome, "log": ego.log}


def agreement(
    episodes: int = 100, path=None, workers: int = 1, first_seed: int = 0, progress: bool = True
) -> AgreementSummary:
    """Run the explicit controller on encounters first_seed..first_seed+episodes-1 and count."""
    from agents.experiments.parallel import imap_ordered

    jobs = [(seed, None if path is None else str(path)) for seed in range(first_seed, first_seed + episodes)]
    rows, outcomes = [], {}
    for result in imap_ordered(
        _episode, jobs, workers=workers, description="agreement" if progress else None
    ):
        rows.extend(result["log"])
        outcomes[result["outcome"]] = outcomes.get(result["outcome"], 0) + 1
    action = np.array([r["action"] == r["exact_action"] for r in rows])
    present = [r for r in rows if r["present"]]
    critical = np.array([r["critical"] == r["exact_critical"] for r in present])
    etas = [r for r in rows if r["eta"] is not None and r["exact_eta"] is not None]
    return AgreementSummary(
        episodes=episodes,
        decisions=len(rows),
        action_agreement=float(action.mean()) if len(rows) else float("nan"),
        optimal_rate=float(np.mean([r["regret"] <= 0.0 for r in rows])) if rows else float("nan"),
        regret_below_1=float(np.mean([r["regret"] < 1.0 for r in rows])) if rows else float("nan"),
        critical_agreement=float(critical.mean()) if len(present) else float("nan"),
        critical_decisions=int(sum(r["exact_critical"] for r in rows)),
        eta_agreement=float(np.mean([r["eta"] == r["exact_eta"] for r in etas])) if etas else float("nan"),
        eta_updates=len(etas),
        success_rate=outcomes.get("success", 0) / episodes,
        outcomes=dict(sorted(outcomes.items())),
    )


@dataclass
class LevelAgreementSummary:
    """Agreement of a distilled level-k driver (car_0) with the exact level-k driver along its own
    trajectories against ``mixed``: the share of decisions where both give the same action."""

    level: int
    episodes: int
    decisions: int
    action_agreement: float
    optimal_rate: float
    success_rate: float
    outcomes: dict

    def lines(self) -> list[str]:
        return [
            f"episodes: {self.episodes}, decisions of explicit-level{self.level}: {self.decisions}",
            f"action agreement with the exact level{self.level} driver on the same states: "
            f"{100 * self.action_agreement:.2f} %",
            f"  an optimal action of the level-{self.level} search (exact ties count): "
            f"{100 * self.optimal_rate:.2f} %",
            f"closed-loop success of explicit-level{self.level}: {100 * self.success_rate:.1f} %  outcomes "
            f"{self.outcomes}",
        ]


class ShadowedLevelKPolicy:
    """A distilled level-k driver whose every decision is logged beside the exact level-k
    driver's on the same state (:class:`agents.policy.Policy`; the exact answer from a
    :class:`GameSnapshot` of the info): (distilled action, exact action, whether the distilled
    action's best value equals the best of all, an exact tie)."""

    def __init__(self, level: int, path=None):
        from agents.explicit.level_k import ExplicitLevelKPolicy

        self.distilled = ExplicitLevelKPolicy(level, path=path)
        self.level, self.name = level, self.distilled.name

    def reset(self, agent, config, seed=None):
        self.distilled.reset(agent, config, seed)
        self.log: list[tuple[int, int, bool]] = []
        self._car = agent_index(agent, config.n_cars)
        self._model = shared_model(config)

    def act(self, observation, info) -> int:
        action = self.distilled.act(observation, info)
        game = GameSnapshot(self._model, info)
        exact = game.first_action(game.level_leaf(self._car, self.level))
        q = game.first_action_values(self._car, game.predictions(self._car, self.level))
        self.log.append((action, exact, bool(q[action] == q.max())))
        return action


def _level_episode(job) -> dict:
    seed, level, path = job
    import roundabout_env
    from agents.experiments.runner import run_episode
    from agents.registry import make_policy

    env = roundabout_env.parallel_env()
    ego = ShadowedLevelKPolicy(level, path)
    result = run_episode(env, {"car_0": ego, "car_1": make_policy("mixed")}, seed=seed)
    return {"outcome": result.outcome, "log": ego.log}


def level_agreement(
    level: int, episodes: int = 100, path=None, workers: int = 1, first_seed: int = 0, progress: bool = True
) -> LevelAgreementSummary:
    """Drive car_0 with ``explicit-level{level}`` against ``mixed`` on encounters first_seed ..
    first_seed + episodes − 1 and count its agreement with the exact level-k driver."""
    from agents.experiments.parallel import imap_ordered

    seeds = range(first_seed, first_seed + episodes)
    jobs = [(seed, level, None if path is None else str(path)) for seed in seeds]
    rows, outcomes = [], {}
    description = f"explicit-level{level} agreement" if progress else None
    for result in imap_ordered(_level_episode, jobs, workers=workers, description=description):
        rows.extend(result["log"])
        outcomes[result["outcome"]] = outcomes.get(result["outcome"], 0) + 1
    return LevelAgreementSummary(
        level=level,
        episodes=episodes,
        decisions=len(rows),
        action_agreement=float(np.mean([a == b for a, b, _ in rows])) if rows else float("nan"),
        optimal_rate=float(np.mean([optimal for _, _, optimal in rows])) if rows else float("nan"),
        success_rate=outcomes.get("success", 0) / episodes,
        outcomes=dict(sorted(outcomes.items())),
    )

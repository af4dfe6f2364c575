"""What one encounter produced: :class:`EpisodeResult`, returned by
:func:`agents.experiments.runner.run_episode`, saved by :mod:`agents.media.episode_file` and drawn by
:mod:`agents.media`. A module of its own, below both the experiments and the media (docs/design.md
section 3), so that drawing or saving an episode imports nothing that runs one."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class EpisodeResult:
    """What one encounter produced.

    Attributes:
        outcome: the env's episode outcome (success, collision, off_road, marking, deadlock, timeout).
        results: agent -> the car's own result (objective, collision, off_road, deadlock, timeout).
        finish_step: agent -> step at which it reached its objective, or None.
        trajectory: float64 (T+1, N, 4), (x, y, θ, v) of the N cars at steps 0..T.
        active: bool (T+1, N), which cars were on the road.
        actions: agent -> list of the actions it applied, one per step it was on the road.
        rewards: agent -> list of its stage rewards.
        beliefs: agent -> P2 history, for adaptive cars (policies with a ``beliefs`` list; with
            more than two cars, the history of the belief about the first other car).
        car_beliefs: agent -> {other agent -> P2 history}, one belief per other car, for adaptive
            cars that keep them (``car_beliefs``).
        critical: agent -> per-decision critical-state flags, for adaptive cars.
        decision_times: agent -> seconds per decision.
        frames: H×W×3 uint8 frames at steps 0..T when recorded, else empty.
        seed: the reset seed.
        names: agent -> the name of the policy that drove it.
        stopped: True if ``on_step`` ended the episode before its end (then outcome may be None).
    """

    outcome: str
    results: dict
    finish_step: dict
    trajectory: np.ndarray
    active: np.ndarray
    actions: dict
    rewards: dict
    beliefs: dict
    critical: dict
    decision_times: dict
    seed: int | None
    car_beliefs: dict = field(default_factory=dict)
    frames: list = field(default_factory=list)
    names: dict = field(default_factory=dict)
    stopped: bool = False

    @property
    def steps(self) -> int:
        return len(self.trajectory) - 1

    @property
    def interactive(self) -> bool:
        """At least one critical state seen by an adaptive car."""
        return any(any(flags) for flags in self.critical.values())

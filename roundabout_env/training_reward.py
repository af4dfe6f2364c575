"""The training reward: the paper's stage reward reshaped so that RL learns to drive, written once
for the parallel env (``parallel_env(reward="training")``, per car) and the single-agent wrappers
of ``agents.rl`` (car_0, one env or B copies).

The paper's stage reward R = wᵀΦ carries the level of the distance still to go, 5·φ3, worth −300
to −500 per step at the start of an encounter, so the return of a clean 60-step drive (about
−10 000) is far below that of leaving the road at once (−500, and the car's episode ends): an
agent trained on R learns to drive off the road. The training reward replaces the level of φ3 by
its change:

    r = (R − w3·φ3_prev + bonus·1{objective} − penalty·1{ended otherwise}) · scale

i.e. 5 points per metre of progress along the route, the paper's collision (−1000), off-road
(−500), safety (−100) and marking (−50) penalties and speed term as they are, a bonus when the car
reaches its objective (default 500) and a penalty when its episode ends any other way: collision,
off road, deadlock or timeout (default 1000). Without that penalty, agents find two cheap ways
out early in training: leaving the road to escape the marking penalty, or braking to a stop and
waiting for the deadlock. All of it times ``scale`` (default 0.01). At the first step of an
episode φ3_prev is taken as φ3 (no progress term).

The scale, with the defaults: a car driving its route at v_max = 5 m/s earns about
(5·1.25 + 5)·0.01 ≈ 0.11 per step; reaching the objective adds 5; a collision costs about
−(1000 + 1000 + 100)·0.01 = −21, leaving the road about −15, a deadlock or timeout −10. A clean
encounter's return is about +10, against −10k to −70k of R.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .features import Feature


@dataclass(frozen=True)
class RewardShaping:
    """The training reward's parameters (module docstring); a ValueError names a bad one.

    Args:
        objective_bonus: added when the car reaches its objective (paper units, before scaling).
        failure_penalty: subtracted when the car's episode ends without reaching its objective.
        scale: the factor applied to the shaped reward (> 0).
        progress: replace the level of φ3 by its change (True), or keep the paper's reward.
    """

    objective_bonus: float = 500.0
    failure_penalty: float = 1000.0
    scale: float = 0.01
    progress: bool = True

    def __post_init__(self) -> None:
        for label in ("objective_bonus", "failure_penalty", "scale"):
            value = getattr(self, label)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{label} must be a finite number, got {value!r}")
            object.__setattr__(self, label, float(value))
        if self.scale <= 0:
            raise ValueError(f"scale must be > 0, got {self.scale!r}")
        object.__setattr__(self, "progress", bool(self.progress))

    def shape(self, reward, distance, previous_distance, objective, failed, weights):
        """The training reward of one step: float64 (B,) from arrays of B cars or copies (or a
        0-d array from scalars). ``reward`` R; ``distance`` this step's φ3 and
        ``previous_distance`` the last step's (NaN at the first step of an episode: taken as
        ``distance``); ``objective`` and ``failed`` bool: the car's episode ended that way in
        this step; ``weights`` the config's w."""
        shaped = np.asarray(reward, dtype=np.float64)
        if self.progress:
            previous = np.where(np.isnan(previous_distance), distance, previous_distance)
            shaped = shaped - float(weights[Feature.DISTANCE]) * previous
        shaped = (
            shaped + self.objective_bonus * np.asarray(objective) - self.failure_penalty * np.asarray(failed)
        )
        return shaped * self.scale

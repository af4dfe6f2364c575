"""Recovery from disturbed states: a lone level-0 car started where a swerve leaves it.

The sample behind ``tests/test_recovery.py`` and ``benchmarks/recovery.py`` (docs/road.md):
state i of the moving sample is :func:`roundabout_env.scenarios.disturbed_scenario` drawn with
seed ``first_seed + i`` at 0–2.5 m/s, state i of the at-rest sample with seed
``first_seed + REST_SEED_OFFSET + i`` at v = 0, so the two samples are independent and a failure
found by either can be replayed by the other. The car recovers when its result is "objective".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.experiments.runner import run_episode
from agents.registry import make_policy
from roundabout_env.scenarios import (
    DISTURBED_SPEED_RANGE,
    Scenario,
    disturbed_region,
    disturbed_scenario,
)

#: Offset of the at-rest seeds from the moving ones.
REST_SEED_OFFSET = 100_000


@dataclass(frozen=True)
class RecoveryRun:
    """One disturbed start and how the lone car ended: seed, region ("ring" or "mouth"),
    start pose (4,) = (x, y, θ, v), and car_0's result."""

    seed: int
    region: str
    start: np.ndarray
    result: str

    @property
    def recovered(self) -> bool:
        return self.result == "objective"


def disturbed_start(config, seed: int, at_rest: bool) -> Scenario:
    """The disturbed state drawn with ``seed``: moving (0–2.5 m/s) or at rest."""
    speeds = (0.0, 0.0) if at_rest else DISTURBED_SPEED_RANGE
    return disturbed_scenario(config, np.random.default_rng(seed), speed_range=speeds)


def recovery_sample(env, count: int, at_rest: bool, first_seed: int = 0) -> list[RecoveryRun]:
    """``count`` disturbed starts, each driven by level-0 in ``env`` (a parallel env) to its end."""
    runs = []
    for i in range(count):
        seed = first_seed + i + (REST_SEED_OFFSET if at_rest else 0)
        scenario = disturbed_start(env.config, seed, at_rest)
        policies = {"car_0": make_policy("level0"), "car_1": make_policy("level0")}
        result = run_episode(env, policies, seed=0, scenario=scenario.reset_options()).results["car_0"]
        runs.append(
            RecoveryRun(seed, disturbed_region(env.config, *scenario.poses[0, :2]), scenario.poses[0], result)
        )
    return runs

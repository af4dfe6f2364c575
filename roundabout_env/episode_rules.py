"""The rules that end an encounter, written once: the parallel env, the Gymnasium view and the
vector env all call these (docs/traffic_core.md).

A car's result is a code: the traffic core's end events (collision, off road, objective), then
the two truncations (deadlock, timeout); RESULT_NAMES[code] is the env's ``info["result"]``. An
encounter's outcome is a code into OUTCOMES.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import core

OUTCOMES = ("success", "collision", "off_road", "marking", "deadlock", "timeout")
CAR_RESULTS = ("objective", "collision", "off_road", "deadlock", "timeout")

RESULT_NONE, RESULT_COLLISION, RESULT_OFF_ROAD, RESULT_OBJECTIVE = (
    core.EVENT_NONE,
    core.EVENT_COLLISION,
    core.EVENT_OFF_ROAD,
    core.EVENT_OBJECTIVE,
)
RESULT_DEADLOCK, RESULT_TIMEOUT = 4, 5
RESULT_NAMES = (None, "collision", "off_road", "objective", "deadlock", "timeout")
assert set(RESULT_NAMES[1:]) == set(CAR_RESULTS)
#: An outcome code while the encounter runs.
NO_OUTCOME = -1
_SUCCESS, _COLLISION, _OFF_ROAD, _MARKING, _DEADLOCK, _TIMEOUT = range(len(OUTCOMES))


def result_codes(results) -> np.ndarray:
    """int64 (N,): the codes of car results given by name (None while a car drives)."""
    return np.array([RESULT_NAMES.index(result) for result in results], dtype=np.int64)


@njit(cache=True)
def cut_short(still_on_road, stopped_steps, steps, deadlock_steps, max_steps):
    """The truncation of every car still on the road: RESULT_DEADLOCK when no such car has moved
    faster than the stop speed for ``deadlock_steps`` steps, RESULT_TIMEOUT at ``max_steps``
    steps, else RESULT_NONE."""
    if still_on_road and stopped_steps >= deadlock_steps:
        return RESULT_DEADLOCK
    if still_on_road and steps >= max_steps:
        return RESULT_TIMEOUT
    return RESULT_NONE


@njit(cache=True)
def episode_outcome(results, marking):
    """The outcome code of a finished encounter from its cars' result codes (N,) and whether a
    marking was crossed: collision, then off road, marking, deadlock, timeout; else success."""
    for code, outcome in ((RESULT_COLLISION, _COLLISION), (RESULT_OFF_ROAD, _OFF_ROAD)):
        for k in range(results.shape[0]):
            if results[k] == code:
                return outcome
    if marking:
        return _MARKING
    for code, outcome in ((RESULT_DEADLOCK, _DEADLOCK), (RESULT_TIMEOUT, _TIMEOUT)):
        for k in range(results.shape[0]):
            if results[k] == code:
                return outcome
    return _SUCCESS


@njit(cache=True)
def outcome_may_change(results, active):
    """Whether the cars still on the road (active bool (N,)) could change the outcome once car_0
    is done: they can after car_0 reached its objective; after car_0 left the road only a later
    collision can, which needs two cars and no collision yet."""
    left = 0
    collided = False
    for k in range(active.shape[0]):
        left += active[k]
        collided |= results[k] == RESULT_COLLISION
    if left == 0:
        return False
    return results[0] == RESULT_OBJECTIVE or (not collided and left >= 2)


@njit(cache=True)
def outcome_once_car_0_left(results):
    """The outcome code when car_0 left the road and the cars still on it cannot change the outcome
    (:func:`outcome_may_change` is False): collision if any car collided, else off road."""
    for k in range(results.shape[0]):
        if results[k] == RESULT_COLLISION:
            return _COLLISION
    return _OFF_ROAD

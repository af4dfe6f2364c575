"""No dead ends: a lone level-0 car recovers from disturbed states on the ring and in the mouths.

A disturbed state (:func:`roundabout_env.scenarios.disturbed_scenario`) is what a swerve to avoid
another car leaves behind: one car anywhere on the circulating area (uniform by area over the ring
and the arms' mouths), heading within 60° of the counter-clockwise direction, at 0–2.5 m/s (a hard
stop takes under 1 m), its c-zone on the road, breaking no marking, and able to stop on the road;
its route one it can still follow. The other car is parked beyond its own objective and leaves at
the first step. The car is driven by ``level0`` at the default horizon (n = 7). Issue 9 asks for 99 %; no road
shape tried reaches it (docs/road.md has the figures and the cause: a car that cannot reverse
and pivots its box about its centre stops nose-in at a kerb or at the start of a marking it must
not cross, and cannot leave), so this test holds today's figures (94.3 % moving, 95.3 % at rest)
as floors against regressions, one point below each.

The sample is :mod:`agents.experiments.recovery`'s, which benchmarks/recovery.py also prints and draws.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import roundabout_env
from agents.experiments.recovery import disturbed_start, recovery_sample
from roundabout_env.geometry import (
    RING,
    box_direction_violation,
    box_off_road,
    locate_point,
)
from roundabout_env.scenarios import (
    DISTURBED_HEADING_SPREAD_DEG,
    DISTURBED_SPEED_RANGE,
    disturbed_region,
)

MOVING_STATES = 300
RESTING_STATES = 150
#: Floors one point below the measured 94.3 % (moving) and 95.3 % (at rest); the goal is 99 %.
REQUIRED_RATE = {False: 0.933, True: 0.943}


@pytest.fixture(scope="module")
def env():
    return roundabout_env.parallel_env()  # the default config, n = 7


def test_disturbed_states_are_what_the_test_claims(env):
    """The sample covers the ring and the mouths, with the stated headings and speeds, legal starts."""
    cfg, table = env.config, env.model.table
    hl, hw = cfg.czone_length / 2, cfg.czone_width / 2
    regions = []
    for seed in range(200):
        scenario = disturbed_start(cfg, seed, at_rest=False)
        (x, y, heading, speed), parked = scenario.poses
        (entry, exit_arm), _ = scenario.routes
        assert locate_point(x, y, table)[0] == RING
        tangent = math.atan2(y, x) + math.pi / 2
        off = (heading - tangent + math.pi) % (2 * math.pi) - math.pi
        assert abs(off) <= math.radians(DISTURBED_HEADING_SPREAD_DEG) + 1e-9
        assert DISTURBED_SPEED_RANGE[0] <= speed <= DISTURBED_SPEED_RANGE[1]
        assert not box_off_road(x, y, heading, hl, hw, table)
        assert not box_direction_violation(x, y, heading, hl, hw, exit_arm, table)
        # the parked car is far out on an exit lane, past its objective
        assert math.hypot(parked[0], parked[1]) > cfg.outer_radius + cfg.exit_reference_distance
        regions.append(disturbed_region(cfg, x, y))
    assert 0.2 < regions.count("mouth") / len(regions) < 0.8
    assert np.all(disturbed_start(cfg, 7, at_rest=True).poses[:, 3] == 0.0)


def test_the_parked_car_leaves_at_the_first_step(env):
    env.reset(options=disturbed_start(env.config, 0, at_rest=False).reset_options())
    env.step({"car_0": 0, "car_1": 0})
    assert env.results["car_1"] == "objective" and env.agents == ["car_0"]


@pytest.mark.parametrize(
    ("at_rest", "count"), [(False, MOVING_STATES), (True, RESTING_STATES)], ids=["moving", "at_rest"]
)
@pytest.mark.slow
def test_a_lone_level0_car_recovers_from_disturbed_states(env, at_rest, count):
    runs = recovery_sample(env, count, at_rest)
    rate = sum(run.recovered for run in runs) / count
    failures = [(run.seed, run.result, run.start.round(2).tolist()) for run in runs if not run.recovered]
    assert rate >= REQUIRED_RATE[at_rest], (
        f"{100 * rate:.1f} % of {count} recovered; failures (seed, result, start): {failures}"
    )

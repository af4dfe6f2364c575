"""A car's route: the reference points φ3 pulls it along, from its entry lane to its objective.

With a 1 s look-ahead, an L1 pull towards one far reference point would drag a car the short way,
against the circulation, for any exit but the next one. So each car follows a chain of reference
points (DESIGN.md section 2): one on its entry lane just before the ring, one every
``ring_waypoint_spacing_deg`` counter-clockwise around the ring's centre line, one on its exit lane
just after the ring, and the objective reference point on the exit lane's centre line,
``exit_reference_distance`` beyond the ring. A reference point is passed when the car's centre
crosses the gate through it (a segment across the road, perpendicular to the direction of travel);
the car then aims at the next one. Passing the last gate, whose half-width is half a lane so the car
must be in its exit lane, is reaching the objective.

A route is a float64 array (K, 6); row k = (x, y, dir_x, dir_y, gate_half_width, rest) where
(x, y) is the point [m], (dir_x, dir_y) the unit direction of travel through its gate,
gate_half_width [m], and rest [m] the L1 length of the route from point k to the end.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .config import RoundaboutConfig
from .geometry import N_ARMS, arm_axes

#: Distance of the entry and exit reference points beyond the ring's outer radius [m].
MOUTH_OFFSET = 2.0


def build_route(config: RoundaboutConfig, entry_arm: int, exit_arm: int) -> np.ndarray:
    """The route (K, 6) of a car entering from ``entry_arm`` and leaving by ``exit_arm`` (0..3)."""
    for name, arm in (("entry_arm", entry_arm), ("exit_arm", exit_arm)):
        if isinstance(arm, bool) or not isinstance(arm, (int, np.integer)) or not 0 <= arm < N_ARMS:
            raise ValueError(f"{name} must be an arm index 0..3 (east, north, west, south), got {arm!r}")
    if entry_arm == exit_arm:
        raise ValueError(f"exit_arm must differ from entry_arm, got both {entry_arm}")
    r_o, w = config.outer_radius, config.lane_width
    ring_centre = config.island_radius + config.ring_width / 2.0
    gate = config.route_gate_half_width
    rows = []
    u, n = arm_axes(entry_arm)
    rows.append((*((r_o + MOUTH_OFFSET) * u + n * w / 2), *(-u), gate))
    turn_deg = ((exit_arm - entry_arm) % N_ARMS) * 90.0
    steps = int(round(turn_deg / config.ring_waypoint_spacing_deg))
    for j in range(1, steps):
        angle = math.radians(entry_arm * 90.0 + j * config.ring_waypoint_spacing_deg)
        rows.append((ring_centre * math.cos(angle), ring_centre * math.sin(angle), -math.sin(angle), math.cos(angle), gate))
    u, n = arm_axes(exit_arm)
    rows.append((*((r_o + MOUTH_OFFSET) * u - n * w / 2), *u, gate))
    rows.append((*((r_o + config.exit_reference_distance) * u - n * w / 2), *u, w / 2))
    route = np.zeros((len(rows), 6))
    route[:, :5] = rows
    legs = np.abs(np.diff(route[:, :2], axis=0)).sum(axis=1)
    route[:-1, 5] = np.cumsum(legs[::-1])[::-1]
    return route


@njit(cache=True)
def advance_route(x, y, route, index):
    """The route index after the car's centre (x, y) [m] has passed any gates from ``index`` on.
    ``index == len(route)`` means the objective is reached."""
    while index < route.shape[0]:
        dx = x - route[index, 0]
        dy = y - route[index, 1]
        along = dx * route[index, 2] + dy * route[index, 3]
        lateral = -dx * route[index, 3] + dy * route[index, 2]
        if along >= 0.0 and abs(lateral) <= route[index, 4]:
            index += 1
        else:
            break
    return index


@njit(cache=True)
def distance_to_go(x, y, route, index):
    """L1 distance [m] from (x, y) to the current reference point plus the rest of the route."""
    k = min(index, route.shape[0] - 1)
    return abs(route[k, 0] - x) + abs(route[k, 1] - y) + route[k, 5]

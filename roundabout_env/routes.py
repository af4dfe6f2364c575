"""A car's route: the reference points φ3 pulls it along, from its entry lane to its objective.

With a 1 s look-ahead, an L1 pull towards one far reference point would drag a car the short way,
against the circulation, for any exit but the next one, and a car aiming at a point around the
ring straight from its entry lane drives at the island before it can turn. So each car follows a
chain of reference points (docs/design.md section 2) laid every ``route_spacing`` metres along a
drivable reference path: its entry lane's centre line, a right-turn arc of radius
``turn_path_radius`` onto the ring's centre circle, counter-clockwise around the ring, a right-turn
arc of the same radius onto the exit lane's centre line, and that line out to the objective
reference point, ``exit_reference_distance`` beyond the ring. The arcs are tangent to the lines
and to the ring's centre circle.

A reference point is passed when the car's centre crosses the gate through it (a segment across
the path, perpendicular to it, of half-width ``route_gate_half_width``); the car then aims at the
next one. Passing the last gate, whose half-width is half a lane so the car must be in its exit
lane, is reaching the objective.

A route is a float64 array (K, 6); row k = (x, y, dir_x, dir_y, gate_half_width, rest) where
(x, y) is the point [m], (dir_x, dir_y) the unit direction of the path there, gate_half_width [m],
and rest [m] the L1 length of the route from point k to the end.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .config import RoundaboutConfig
from .geometry import N_ARMS

#: Spacing of the dense polyline the reference points are resampled from [m].
_PATH_RESOLUTION = 0.05


def _arc(centre, radius, start_angle, end_angle) -> np.ndarray:
    """Points (M, 2) on a circular arc from start_angle to end_angle [rad] (either direction)."""
    count = max(2, int(math.ceil(abs(end_angle - start_angle) * radius / _PATH_RESOLUTION)) + 1)
    angles = np.linspace(start_angle, end_angle, count)
    return np.column_stack([centre[0] + radius * np.cos(angles), centre[1] + radius * np.sin(angles)])


def _line(start, end) -> np.ndarray:
    count = max(2, int(math.ceil(math.dist(start, end) / _PATH_RESOLUTION)) + 1)
    return np.linspace(start, end, count)


def _rotate(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return points @ np.array([[c, s], [-s, c]])


def turn_arc_centre(config: RoundaboutConfig) -> tuple[float, float]:
    """Centre (x_c, w/2 + ρ) [m] of the east arm's entry turn arc (its exit arc is the mirror
    image in the x axis): the arc of radius ρ tangent to the entry lane's centre line and to the
    ring's centre circle."""
    w, rho = config.lane_width, config.turn_path_radius
    ring_centre = config.island_radius + config.ring_width / 2.0
    return math.sqrt((ring_centre + rho) ** 2 - (w / 2 + rho) ** 2), w / 2 + rho


def merge_angle(config: RoundaboutConfig) -> float:
    """Polar angle [rad] from an arm's axis at which its turn arcs touch the ring's centre circle:
    a route joins the ring this far counter-clockwise of its entry arm and leaves it this far
    before its exit arm."""
    x_c, y_c = turn_arc_centre(config)
    return math.atan2(y_c, x_c)


def reference_path(config: RoundaboutConfig, entry_arm: int, exit_arm: int) -> np.ndarray:
    """The dense reference path (M, 2) [m] from the entry lane's far end to the objective point."""
    w, rho = config.lane_width, config.turn_path_radius
    ring_centre = config.island_radius + config.ring_width / 2.0
    arm_end = config.outer_radius + config.arm_length
    # Built for the east arm (entry lane y = +w/2 heading west, exit lane y = -w/2 heading east),
    # then rotated onto the real arms.
    x_c, _ = turn_arc_centre(config)
    merge = merge_angle(config)
    turn = ((exit_arm - entry_arm) % N_ARMS) * math.pi / 2
    entry_centre = np.array([x_c, w / 2 + rho])
    entry_part = np.vstack(
        [
            _line((arm_end, w / 2), (x_c, w / 2)),
            _arc(entry_centre, rho, 1.5 * math.pi, merge + math.pi),
            _arc((0.0, 0.0), ring_centre, merge, turn - merge),
        ]
    )
    exit_centre = np.array([x_c, -(w / 2 + rho)])
    exit_part = np.vstack(
        [
            _arc(exit_centre, rho, math.pi - merge, math.pi / 2),
            _line((x_c, -w / 2), (config.outer_radius + config.exit_reference_distance, -w / 2)),
        ]
    )
    return np.vstack(
        [
            _rotate(entry_part, entry_arm * math.pi / 2),
            _rotate(exit_part, exit_arm * math.pi / 2),
        ]
    )


def build_route(config: RoundaboutConfig, entry_arm: int, exit_arm: int) -> np.ndarray:
    """The route (K, 6) of a car entering from ``entry_arm`` and leaving by ``exit_arm`` (0..3)."""
    for name, arm in (("entry_arm", entry_arm), ("exit_arm", exit_arm)):
        if isinstance(arm, bool) or not isinstance(arm, (int, np.integer)) or not 0 <= arm < N_ARMS:
            raise ValueError(f"{name} must be an arm index 0..3 (east, north, west, south), got {arm!r}")
    if entry_arm == exit_arm:
        raise ValueError(f"exit_arm must differ from entry_arm, got both {entry_arm}")
    path = reference_path(config, entry_arm, exit_arm)
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    arc_length = np.concatenate([[0.0], np.cumsum(steps)])
    count = int(math.ceil(arc_length[-1] / config.route_spacing))
    stations = np.linspace(arc_length[-1] - count * config.route_spacing, arc_length[-1], count + 1)
    stations = stations[stations >= 0.0]
    points = np.column_stack(
        [np.interp(stations, arc_length, path[:, 0]), np.interp(stations, arc_length, path[:, 1])]
    )
    ahead = np.column_stack(
        [
            np.interp(np.minimum(stations + _PATH_RESOLUTION, arc_length[-1]), arc_length, path[:, 0]),
            np.interp(np.minimum(stations + _PATH_RESOLUTION, arc_length[-1]), arc_length, path[:, 1]),
        ]
    )
    behind = np.column_stack(
        [
            np.interp(np.maximum(stations - _PATH_RESOLUTION, 0.0), arc_length, path[:, 0]),
            np.interp(np.maximum(stations - _PATH_RESOLUTION, 0.0), arc_length, path[:, 1]),
        ]
    )
    directions = ahead - behind
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    route = np.zeros((len(points), 6))
    route[:, 0:2] = points
    route[:, 2:4] = directions
    route[:, 4] = config.route_gate_half_width
    route[-1, 4] = config.lane_width / 2
    legs = np.abs(np.diff(points, axis=0)).sum(axis=1)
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
    """L1 distance [m] from (x, y) to the current reference point plus the rest of the route;
    0 once the objective is reached (``index == len(route)``), so that a planner does not slow
    down to stop on the objective reference point instead of driving through it."""
    if index >= route.shape[0]:
        return 0.0
    return abs(route[index, 0] - x) + abs(route[index, 1] - y) + route[index, 5]

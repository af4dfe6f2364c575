"""The ego-centric observation vector of a car, and its Box space.

With N ≤ 2 cars (``RoundaboutConfig.n_cars``) the observation is these 25 values; "the other car"
is the other car of the paper's game (for N = 1 it is never present, its values stay 0):

======  ===================================================================  ==============
index   meaning                                                              range
======  ===================================================================  ==============
0, 1    own position x, y (world frame) [m]                                  ±P
2, 3    own heading as cos θ, sin θ                                          [-1, 1]
4       own speed v [m/s]                                                    [0, v_max]
5, 6    other car's position x, y [m] (0 when it has left)                   ±P
7, 8    other car's heading cos, sin (0 when it has left)                    [-1, 1]
9       other car's speed [m/s] (0 when it has left)                         [0, v_max]
10      1 if the other car is still on the road, else 0                      [0, 1]
11, 12  other car's position relative to own, in own frame: ahead, left [m]   ±2P
13, 14  own current route reference point x_r, y_r [m]                       ±P
15, 16  other car's current route reference point [m] (0 when it has left)   ±P
17..20  own exit arm, one-hot (east, north, west, south)                     [0, 1]
21..24  other car's exit arm, one-hot (0 when it has left)                   [0, 1]
======  ===================================================================  ==============

With N > 2 cars there is one *slot* per other car, nearest first: the cars still on the road
ordered by the distance between their centre and the ego's (ties by car index), then the slots of
the cars that have left, all zeros. Slot 1 (the nearest other car) is "the other car" of the
table above, at the same indices, so the first 25 values keep their meaning; slots 2 .. N − 1
follow, 14 values each, slot s at base b = 25 + 14·(s − 2):

=========  ==============================================================  ==============
index      meaning (of the slot's car; all 0 when the slot is empty)        range
=========  ==============================================================  ==============
b, b+1     position x, y [m]                                               ±P
b+2, b+3   heading cos θ, sin θ                                            [-1, 1]
b+4        speed [m/s]                                                     [0, v_max]
b+5        1 if the slot holds a car still on the road (presence), else 0  [0, 1]
b+6, b+7   position relative to own, in own frame: ahead, left [m]         ±2P
b+8, b+9   its current route reference point [m]                           ±P
b+10..13   its exit arm, one-hot (east, north, west, south)                [0, 1]
=========  ==============================================================  ==============

so the vector has :func:`observation_size` = 25 + 14·(N − 2) values (25 for N ≤ 2, 39 for N = 3,
109 for N = 8). P = arm_end + v_max·Δt: a car's centre never gets further out than that, since a
car whose c-zone leaves the map is off road and stops.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces
from numba import njit

from .config import RoundaboutConfig

#: The size of the two-car (N ≤ 2) observation; every N starts with these values.
OBS_SIZE = 25
#: Values per appended slot (N > 2).
SLOT_SIZE = 14
_FIRST_SLOT_POSE, _FIRST_SLOT_REFERENCE, _FIRST_SLOT_EXIT = 5, 15, 21


def observation_size(n_cars: int) -> int:
    """The length of a car's observation with ``n_cars`` cars: 25 + 14·max(0, n_cars − 2)."""
    return OBS_SIZE + SLOT_SIZE * max(0, n_cars - 2)


def position_bound(config: RoundaboutConfig) -> float:
    """P [m] of the tables: arm_end + v_max·Δt, the furthest out a car's centre can get."""
    return config.outer_radius + config.arm_length + config.v_max * config.dt


def observation_space(config: RoundaboutConfig) -> spaces.Box:
    """The float32 Box of :func:`observe` for ``config.n_cars``, bounds as in the tables."""
    p = position_bound(config)
    high = [p, p, 1, 1, config.v_max, p, p, 1, 1, config.v_max, 1, 2 * p, 2 * p, p, p, p, p] + [1] * 8
    low = [-value for value in high]
    for index in (4, 9, 10, *range(17, 25)):
        low[index] = 0.0
    slot_high = [p, p, 1, 1, config.v_max, 1, 2 * p, 2 * p, p, p, 1, 1, 1, 1]
    slot_low = [-p, -p, -1, -1, 0, 0, -2 * p, -2 * p, -p, -p, 0, 0, 0, 0]
    extra = max(0, config.n_cars - 2)
    return spaces.Box(
        low=np.array(low + slot_low * extra, dtype=np.float32),
        high=np.array(high + slot_high * extra, dtype=np.float32),
        dtype=np.float32,
    )


def observe(traffic) -> np.ndarray:
    """Every car's observation of the traffic state (:class:`roundabout_env.core.Traffic`), a
    fresh float32 (N, :func:`observation_size` (N)) array; row k is car_k's."""
    out = np.empty((len(traffic.poses), observation_size(len(traffic.poses))), dtype=np.float32)
    build_observations(
        traffic.poses,
        traffic.active,
        traffic.routes,
        traffic.route_index,
        traffic.route_length,
        traffic.exit_arm,
        out,
    )
    return out


@njit(cache=True)
def build_observations(poses, active, routes, route_index, route_length, exit_arms, out):
    """Write every car's observation into ``out`` float32 (N, :func:`observation_size` (N)), row
    k car_k's, laid out as in the module tables.

    poses float64 (N, 4) of (x [m], y [m], θ [rad], v [m/s]); active bool (N,); routes float64
    (N, K, 6), route_index and route_length int64 (N,) as in :class:`roundabout_env.core.Traffic`
    (a car's current reference point is ``routes[k, min(route_index[k], route_length[k] − 1)]``);
    exit_arms int64 (N,)."""
    n = poses.shape[0]
    out[:] = 0.0
    references = np.empty((n, 2))
    for k in range(n):
        current = min(route_index[k], route_length[k] - 1)
        references[k, 0] = routes[k, current, 0]
        references[k, 1] = routes[k, current, 1]
    order = np.empty(n, dtype=np.int64)
    gaps = np.empty(n)
    for i in range(n):
        x, y, heading, speed = poses[i, 0], poses[i, 1], poses[i, 2], poses[i, 3]
        c, s = math.cos(heading), math.sin(heading)
        out[i, 0] = x
        out[i, 1] = y
        out[i, 2] = c
        out[i, 3] = s
        out[i, 4] = speed
        out[i, 13] = references[i, 0]
        out[i, 14] = references[i, 1]
        out[i, 17 + exit_arms[i]] = 1.0
        # the other cars on the road, nearest first (insertion sort; ties keep the car order)
        count = 0
        for j in range(n):
            if j == i or not active[j]:
                continue
            gap = math.sqrt((poses[j, 0] - x) ** 2 + (poses[j, 1] - y) ** 2)
            slot = count
            while slot > 0 and gaps[slot - 1] > gap:
                gaps[slot] = gaps[slot - 1]
                order[slot] = order[slot - 1]
                slot -= 1
            gaps[slot] = gap
            order[slot] = j
            count += 1
        for rank in range(count):
            j = order[rank]
            if rank == 0:
                pose_at, reference_at, exit_at = _FIRST_SLOT_POSE, _FIRST_SLOT_REFERENCE, _FIRST_SLOT_EXIT
            else:
                pose_at = OBS_SIZE + SLOT_SIZE * (rank - 1)
                reference_at, exit_at = pose_at + 8, pose_at + 10
            ox, oy, oheading = poses[j, 0], poses[j, 1], poses[j, 2]
            out[i, pose_at] = ox
            out[i, pose_at + 1] = oy
            out[i, pose_at + 2] = math.cos(oheading)
            out[i, pose_at + 3] = math.sin(oheading)
            out[i, pose_at + 4] = poses[j, 3]
            out[i, pose_at + 5] = 1.0
            dx, dy = ox - x, oy - y
            out[i, pose_at + 6] = dx * c + dy * s
            out[i, pose_at + 7] = -dx * s + dy * c
            out[i, reference_at] = references[j, 0]
            out[i, reference_at + 1] = references[j, 1]
            out[i, exit_at + exit_arms[j]] = 1.0

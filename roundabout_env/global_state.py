"""The global state of the traffic for centralised critics: PettingZoo's ``state()`` and
``state_space``.

A flat float32 vector of N slots (N = ``config.n_cars``), slot k of car_k at base b = 13·k, in
the world frame (unlike the ego-centric observations), so every agent's critic sees the same
vector:

=========  ==============================================================  ==============
index      meaning (of car_k; all 0 once it has left the road)             range
=========  ==============================================================  ==============
b, b+1     position x, y [m]                                               ±P
b+2, b+3   heading cos θ, sin θ                                            [-1, 1]
b+4        speed v [m/s]                                                   [0, v_max]
b+5        route progress: route index / route length (1 at its objective) [0, 1]
b+6, b+7   current route reference point x_r, y_r [m]                      ±P
b+8..11    objective exit arm, one-hot (east, north, west, south)          [0, 1]
b+12       1 while the car is on the road (presence), else 0               [0, 1]
=========  ==============================================================  ==============

so the vector has :func:`state_size` = 13·N values (26 for the paper's two cars). P is the
observations' position bound (:mod:`roundabout_env.observations`). The raw (x, y, θ, v) of every
car, float64 (N, 4), is ``env.state_array`` and ``info["state"]``.

Continuous traffic (:class:`roundabout_env.traffic_env.TrafficParallelEnv`) has one slot of this
layout per vehicle a run can have (its ``possible_agents``), slot v of car_v, instead of one per
row of the traffic arrays.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from .config import RoundaboutConfig
from .observations import position_bound

#: Values per car in the global state.
STATE_SLOT_SIZE = 13


def state_size(n_cars: int) -> int:
    """The length of the global state with ``n_cars`` cars: 13·n_cars."""
    return STATE_SLOT_SIZE * n_cars


def state_space(config: RoundaboutConfig, slots: int | None = None) -> spaces.Box:
    """The float32 Box of ``slots`` slots of the table (default: ``config.n_cars``, the Box of
    :func:`global_state`), bounds as in the table."""
    slots = config.n_cars if slots is None else slots
    p = position_bound(config)
    slot_high = [p, p, 1, 1, config.v_max, 1, p, p, 1, 1, 1, 1, 1]
    slot_low = [-p, -p, -1, -1, 0, 0, -p, -p, 0, 0, 0, 0, 0]
    return spaces.Box(
        low=np.array(slot_low * slots, dtype=np.float32),
        high=np.array(slot_high * slots, dtype=np.float32),
        dtype=np.float32,
    )


def global_state(traffic) -> np.ndarray:
    """The global state of the traffic state (:class:`roundabout_env.core.Traffic`), a fresh
    float32 (13·N,) array laid out as in the module table."""
    n = len(traffic.poses)
    cars = np.arange(n)
    poses = traffic.poses
    slots = np.zeros((n, STATE_SLOT_SIZE), dtype=np.float32)
    slots[:, 0:2] = poses[:, :2]
    slots[:, 2] = np.cos(poses[:, 2])
    slots[:, 3] = np.sin(poses[:, 2])
    slots[:, 4] = poses[:, 3]
    slots[:, 5] = np.minimum(traffic.route_index, traffic.route_length) / traffic.route_length
    slots[:, 6:8] = traffic.routes[cars, np.minimum(traffic.route_index, traffic.route_length - 1), :2]
    slots[cars, 8 + traffic.exit_arm] = 1.0
    slots[:, 12] = 1.0
    slots[~traffic.active] = 0.0
    return slots.reshape(-1)

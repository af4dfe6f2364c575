"""The ego-centric observation vector of a car, and its Box space.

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

P = arm_end + v_max·Δt: a car's centre never gets further out than that, since a car whose c-zone
leaves the map is off road and stops.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from .config import RoundaboutConfig

OBS_SIZE = 25


def observation_space(config: RoundaboutConfig) -> spaces.Box:
    """The float32 Box of :func:`build_observation`, bounds as in the module table."""
    p = config.outer_radius + config.arm_length + config.v_max * config.dt
    high = np.array(
        [p, p, 1, 1, config.v_max, p, p, 1, 1, config.v_max, 1, 2 * p, 2 * p, p, p, p, p] + [1] * 8,
        dtype=np.float32,
    )
    low = -high.copy()
    low[[4, 9, 10]] = 0.0
    low[17:] = 0.0
    return spaces.Box(low=low, high=high, dtype=np.float32)


def build_observation(
    own_pose: np.ndarray,
    own_reference: np.ndarray,
    own_exit: int,
    other_pose: np.ndarray,
    other_reference: np.ndarray,
    other_exit: int,
    other_present: bool,
) -> np.ndarray:
    """A fresh float32 (OBS_SIZE,) observation; poses are (x, y, θ, v), references (x, y)."""
    obs = np.zeros(OBS_SIZE, dtype=np.float32)
    x, y, heading, speed = own_pose
    c, s = math.cos(heading), math.sin(heading)
    obs[0:5] = (x, y, c, s, speed)
    obs[13:15] = own_reference
    obs[17 + own_exit] = 1.0
    if other_present:
        ox, oy, oheading, ospeed = other_pose
        obs[5:10] = (ox, oy, math.cos(oheading), math.sin(oheading), ospeed)
        obs[10] = 1.0
        dx, dy = ox - x, oy - y
        obs[11:13] = (dx * c + dy * s, -dx * s + dy * c)
        obs[15:17] = other_reference
        obs[21 + other_exit] = 1.0
    return obs

"""Vehicle kinematics, eq. (1) of the paper, with speed saturation.

    x+ = x + v cos(θ) Δt,   y+ = y + v sin(θ) Δt,   v+ = clip(v + a Δt, 0, v_max),   θ+ = θ + ω Δt

The position update uses the old speed and heading. Headings are wrapped to [-π, π). The traffic
core (:mod:`roundabout_env.core`) applies it to every car, with the route progress.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def wrap_angle(angle: float) -> float:
    """The same angle in [-π, π) [rad]."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def step_pose(x, y, heading, speed, accel, yaw_rate, dt, v_max):
    """One step of eq. (1). Units: m, rad, m/s, m/s², rad/s, s. Returns (x, y, heading, speed)."""
    new_x = x + speed * math.cos(heading) * dt
    new_y = y + speed * math.sin(heading) * dt
    new_speed = min(max(speed + accel * dt, 0.0), v_max)
    return new_x, new_y, wrap_angle(heading + yaw_rate * dt), new_speed

"""The traffic core: the state of N cars as arrays, and the one compiled transition.

Everything that moves cars calls this module: the ParallelEnv (and through it the Gymnasium view
and the renderer, which read its state), and the single-car rollout step :func:`advance_car` that
planners build their look-aheads from. docs/traffic_core.md has the why.

The traffic state (:class:`Traffic`, N = ``RoundaboutConfig.n_cars`` cars, car k is ``car_k``):

==============  ==================  =====================================================================
field           dtype, shape        meaning
==============  ==================  =====================================================================
poses           float64 (N, 4)      (x [m], y [m], θ [rad] in [−π, π), v [m/s]) of every car
route_index     int64 (N,)          index of the car's current route reference point; = route_length
                                    once its objective is reached (:mod:`roundabout_env.routes`)
active          bool (N,)           which cars are on the road (a car that has ended has left)
entry_arm       int64 (N,)          the arm each car enters from, 0..3 (east, north, west, south)
exit_arm        int64 (N,)          the arm each car must leave by, its objective
routes          float64 (N, K, 6)   every car's route (K_k, 6) padded to K = max K_k (rows past
                                    route_length[k] are zeros, never read); read-only
route_length    int64 (N,)          K_k, the number of reference points of car k's route
==============  ==================  =====================================================================

The transition (:func:`transition`, compiled): given the actions of the active cars, eq. (1) for
each of them, their route progress, then Φ (N, 6) of every active car against all the others:
φ2, φ3, φ5, φ6 from the car alone, φ1 = −1 if its c-zone overlaps the c-zone of *any* other active
car (φ4 likewise for the s-zones), and the car's end event: ``COLLISION`` (φ1 < 0), else
``OFF_ROAD`` (φ2 < 0), else ``OBJECTIVE`` (its last gate passed), else ``NONE``. Cars that are not
active do not move, get Φ = 0 and the event ``NONE``. Episode-level rules (deadlock, step limit,
which cars leave, the outcome) are the env's (:class:`roundabout_env.env.RoundaboutParallelEnv`).

With N = 2 this is the paper's game exactly: the two-car env of before this module replays bit for
bit (tests/test_n2_fixture.py).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .dynamics import step_pose
from .features import N_FEATURES, Feature, own_features, pair_features, stage_reward
from .routes import advance_route

#: End events of :func:`transition`, per car; EVENT_NAMES[event] is the car's result in the env.
EVENT_NONE, EVENT_COLLISION, EVENT_OFF_ROAD, EVENT_OBJECTIVE = 0, 1, 2, 3
EVENT_NAMES = ("none", "collision", "off_road", "objective")
#: The action id of a car that does not act (it is not active) in the actions array.
NO_ACTION = -1


class Traffic(NamedTuple):
    """The traffic state of N cars (table in the module docstring). Immutable: :func:`step`
    returns a new one; the arrays are not to be written to."""

    poses: np.ndarray
    route_index: np.ndarray
    active: np.ndarray
    entry_arm: np.ndarray
    exit_arm: np.ndarray
    routes: np.ndarray
    route_length: np.ndarray

    def route(self, car: int) -> np.ndarray:
        """Car ``car``'s route (K_k, 6), a read-only view."""
        return self.routes[car, : self.route_length[car]]


def start_traffic(model, poses, arms) -> Traffic:
    """The traffic state of cars starting at ``poses`` (N, 4) on routes ``arms`` ((entry, exit), ...)
    of the RoundaboutModel ``model``, all active, each route index at its start
    (:func:`start_route_index`): the routes cut from ``model.route_table()`` and the indices
    found in one compiled call (:func:`_start_routes`)."""
    poses = np.array(poses, dtype=np.float64)
    for entry, exit_arm in arms:
        model.route(entry, exit_arm)  # validates the arms (cached: a dict look-up)
    entry_arm, exit_arm = np.array(arms, dtype=np.int64).reshape(-1, 2).T.copy()
    routes, length, index = _start_routes(poses, entry_arm, exit_arm, *model.route_table())
    routes.setflags(write=False)
    return Traffic(
        poses=poses,
        route_index=index,
        active=np.ones(len(poses), dtype=bool),
        entry_arm=entry_arm,
        exit_arm=exit_arm,
        routes=routes,
        route_length=length,
    )


@njit(cache=True)
def _start_routes(poses, entry_arm, exit_arm, table, lengths):
    """(routes float64 (N, K, 6), route_length int64 (N,), route_index int64 (N,)) of
    :func:`start_traffic`: car k's route ``table[entry_arm[k], exit_arm[k]]`` (the model's
    route table), padded with zeros to K, the longest of the N, and its
    :func:`start_route_index` from ``poses[k]``."""
    n = poses.shape[0]
    length = np.empty(n, dtype=np.int64)
    for car in range(n):
        length[car] = lengths[entry_arm[car], exit_arm[car]]
    routes = np.zeros((n, length.max(), 6))
    index = np.empty(n, dtype=np.int64)
    for car in range(n):
        route = routes[car, : length[car]]
        route[:] = table[entry_arm[car], exit_arm[car], : length[car]]
        index[car] = _start_route_index(poses[car, 0], poses[car, 1], route)
    return routes, length, index


def start_route_index(pose: np.ndarray, route: np.ndarray) -> int:
    """The route index of a car starting at ``pose``: every gate up to the route point nearest to
    it counts as passed, so that a car placed by hand on the ring or its exit lane aims ahead
    instead of back at the far end of its entry lane (for a car on its entry lane this is the
    same as passing the gates from the route's start)."""
    return int(_start_route_index(float(pose[0]), float(pose[1]), route))


@njit(cache=True)
def _start_route_index(x, y, route):
    """:func:`start_route_index` of a car at (x, y) [m], compiled: the first route point nearest
    to it, then the gates passed from there."""
    nearest, least = 0, np.inf
    for k in range(route.shape[0]):
        distance = math.hypot(route[k, 0] - x, route[k, 1] - y)
        if distance < least:
            nearest, least = k, distance
    return advance_route(x, y, route, nearest)


def step(traffic: Traffic, actions: np.ndarray, model) -> tuple[Traffic, np.ndarray, np.ndarray]:
    """(traffic', Φ float64 (N, 6), events int64 (N,)) after one Δt: ``actions`` int64 (N,) holds
    each active car's action id (0..5) and NO_ACTION for the others; ``model`` the
    RoundaboutModel (controls, road table, zones). Cars that end here stay active in traffic':
    which cars leave the road is the env's rule (they all do, with the truncated ones)."""
    n = len(traffic.poses)
    poses, route_index = np.empty((n, 4)), np.empty(n, dtype=np.int64)
    phi, events = np.empty((n, N_FEATURES)), np.empty(n, dtype=np.int64)
    transition(
        traffic.poses,
        traffic.route_index,
        traffic.active,
        actions,
        traffic.routes,
        traffic.route_length,
        traffic.exit_arm,
        model.controls,
        model.config.dt,
        model.config.v_max,
        model.table,
        model.zones,
        poses,
        route_index,
        phi,
        events,
    )
    next_traffic = Traffic(
        poses,
        route_index,
        traffic.active,
        traffic.entry_arm,
        traffic.exit_arm,
        traffic.routes,
        traffic.route_length,
    )
    return next_traffic, phi, events


@njit(cache=True)
def advance_car(x, y, heading, speed, accel, yaw_rate, route, route_index, dt, v_max):
    """The single-car rollout step: eq. (1) with controls (a [m/s²], ω [rad/s]) over dt [s], then
    the route progress (:func:`~roundabout_env.routes.advance_route`) on ``route`` (K, 6) from
    ``route_index``. Returns (x [m], y [m], heading [rad], speed [m/s], route_index)."""
    x, y, heading, speed = step_pose(x, y, heading, speed, accel, yaw_rate, dt, v_max)
    return x, y, heading, speed, advance_route(x, y, route, route_index)


@njit(cache=True)
def transition(
    poses,
    route_index,
    active,
    actions,
    routes,
    route_length,
    exit_arm,
    controls,
    dt,
    v_max,
    table,
    zones,
    new_poses,
    new_index,
    phi,
    events,
):
    """The compiled transition of the traffic core (module docstring; :func:`step` is its
    functional form).

    In: poses float64 (N, 4), route_index int64 (N,), active bool (N,), actions int64 (N,)
    (action ids, ignored for inactive cars), routes float64 (N, K, 6), route_length int64 (N,),
    exit_arm int64 (N,), controls (A, 2) of (a, ω), dt [s], v_max [m/s], table the road table,
    zones (4,) the c-zone and s-zone half sizes [m]; these are not changed.
    Out (written, every element): new_poses float64 (N, 4), new_index int64 (N,), phi float64
    (N, 6), events int64 (N,). (The outputs are the caller's so that no array is made in
    compiled code: handing new arrays back to Python costs more than the step itself.)"""
    n = poses.shape[0]
    new_poses[:] = poses
    new_index[:] = route_index
    phi[:] = 0.0
    events[:] = EVENT_NONE
    for i in range(n):
        if active[i]:
            a = actions[i]
            (new_poses[i, 0], new_poses[i, 1], new_poses[i, 2], new_poses[i, 3], new_index[i]) = advance_car(
                poses[i, 0],
                poses[i, 1],
                poses[i, 2],
                poses[i, 3],
                controls[a, 0],
                controls[a, 1],
                routes[i, : route_length[i]],
                route_index[i],
                dt,
                v_max,
            )
    for i in range(n):
        if not active[i]:
            continue
        x, y, heading, speed = new_poses[i, 0], new_poses[i, 1], new_poses[i, 2], new_poses[i, 3]
        (
            phi[i, Feature.OFF_ROAD],
            phi[i, Feature.DISTANCE],
            phi[i, Feature.MARKING],
            phi[i, Feature.SPEED],
        ) = own_features(
            x, y, heading, speed, routes[i, : route_length[i]], new_index[i], exit_arm[i], table, zones
        )
        for j in range(n):
            if j == i or not active[j]:
                continue
            collision, safety = pair_features(
                x, y, heading, new_poses[j, 0], new_poses[j, 1], new_poses[j, 2], zones
            )
            if collision < 0.0:
                phi[i, Feature.COLLISION] = -1.0
            if safety < 0.0:
                phi[i, Feature.SAFETY] = -1.0
        if phi[i, Feature.COLLISION] < 0.0:
            events[i] = EVENT_COLLISION
        elif phi[i, Feature.OFF_ROAD] < 0.0:
            events[i] = EVENT_OFF_ROAD
        elif new_index[i] >= route_length[i]:
            events[i] = EVENT_OBJECTIVE


@njit(cache=True)
def stage_rewards(phi, weights):
    """R = wᵀΦ per car, float64 (N,), for Φ (N, 6) (:func:`~roundabout_env.features.stage_reward`)."""
    out = np.empty(phi.shape[0])
    for i in range(phi.shape[0]):
        out[i] = stage_reward(phi[i], weights)
    return out

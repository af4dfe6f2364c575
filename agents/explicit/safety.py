"""A safety check on a network's action: a short kinematic look-ahead refuses what would end the
encounter (an addition to the paper's scheme, not in it; docs/design.md section 1).

The nets are right about 93 % of the time, and a wrong action near a kerb or another car ends the
encounter where the exact search would have seen it coming. The check runs no tree search of
rewards, only a feasibility search of eq. (1): an action ``a`` passes when, after it, some
sequence of :data:`ESCAPE_STEPS` more actions keeps the car's c-zone on the road (φ2), off the
markings (φ5) and clear of the other car's c-zone (φ1) at every step, the other car keeping its
speed and heading. The sequences are searched depth first and the search stops at the first safe
one (braking, tried first, usually is). The check takes the net's actions best first and returns
the first that passes; when none does, the one that puts the failure off longest (the next
decisions may still find a way out: the other car may not keep its speed).

Why "then some sequence": a car that can still stop, keep going or turn away after ``a`` has not
committed to leaving the road; one whose every continuation leaves it has. Holding one action
after ``a`` is not enough: it refused a turn at speed that needs the opposite turn next, and the
car it slowed parked in an exit (encounter 3 against the mixed opponent). :data:`ESCAPE_STEPS` =
4 steps (1 s) is the hard stop from v_max = 5 m/s at -5 m/s².
"""

from __future__ import annotations

import numpy as np
from numba import njit

from roundabout_env.core import advance_car
from roundabout_env.dynamics import step_pose
from roundabout_env.features import own_features, pair_features

#: Steps after the checked action over which some action sequence must keep the car safe [steps of dt].
ESCAPE_STEPS = 4
#: The order the continuations' actions are tried in: hard brake, maintain, decelerate, left, right,
#: accelerate (a car is usually safe braking, so most checks end on the first path tried).
ESCAPE_ORDER = np.array((3, 0, 2, 4, 5, 1), dtype=np.int64)


@njit(cache=True)
def _safe_at(x, y, heading, speed, k, t, car, other_path, other_present, zones_table):
    """Whether a pose (route index k) t steps ahead is off φ1, φ2 and φ5."""
    route, exit_arm = car[1], car[3]
    table, zones = zones_table
    off_road, _, marking, _ = own_features(x, y, heading, speed, route, k, exit_arm, table, zones)
    if off_road != 0.0 or marking != 0.0:
        return False
    if other_present:
        collision, _ = pair_features(
            x, y, heading, other_path[t, 0], other_path[t, 1], other_path[t, 2], zones
        )
        return collision == 0.0
    return True


@njit(cache=True)
def _safe_depth(first, car, other_path, other_present, search):
    """How many steps, from 1 (``first``'s) to ESCAPE_STEPS + 1, the car's best continuation of
    ``first`` stays safe (0: ``first`` itself is not): a depth-first search over the sequences
    of ESCAPE_STEPS actions that stops at the first one safe at every step."""
    controls, dt, v_max, table, zones = search
    pose, route = car[0], car[1]
    depth_limit = ESCAPE_STEPS + 1
    poses = np.empty((depth_limit + 1, 4))
    index = np.empty(depth_limit + 1, dtype=np.int64)
    child = np.zeros(depth_limit + 1, dtype=np.int64)
    x, y, h, v, k = advance_car(
        pose[0], pose[1], pose[2], pose[3], controls[first, 0], controls[first, 1], route, car[2], dt, v_max
    )
    if not _safe_at(x, y, h, v, k, 1, car, other_path, other_present, (table, zones)):
        return 0
    poses[1, 0], poses[1, 1], poses[1, 2], poses[1, 3], index[1] = x, y, h, v, k
    depth, deepest = 1, 1
    while depth >= 1:
        deepest = max(deepest, depth)
        if depth == depth_limit:
            return depth
        if child[depth] == ESCAPE_ORDER.shape[0]:
            depth -= 1
            continue
        act = ESCAPE_ORDER[child[depth]]
        child[depth] += 1
        p = poses[depth]
        x, y, h, v, k = advance_car(
            p[0], p[1], p[2], p[3], controls[act, 0], controls[act, 1], route, index[depth], dt, v_max
        )
        if _safe_at(x, y, h, v, k, depth + 1, car, other_path, other_present, (table, zones)):
            depth += 1
            poses[depth, 0], poses[depth, 1], poses[depth, 2], poses[depth, 3], index[depth] = x, y, h, v, k
            child[depth] = 0
    return deepest


@njit(cache=True)
def first_safe_action(order, car, other, other_present, search):
    """The first action of ``order`` (int64 (6,), the net's actions best first) that passes the
    check; when none does, the first of those whose continuation stays safe longest.

    car: (pose (4,) = (x [m], y [m], θ [rad], v [m/s]), route (K, 6), route index, exit arm);
    other: the other car's pose (4,), read when ``other_present``; search: (controls (6, 2),
    dt [s], v_max [m/s], the road table, zones (4,)) of :class:`roundabout_env.model.SearchModel`.
    """
    dt, v_max = search[1], search[2]
    other_path = np.empty((ESCAPE_STEPS + 2, 4))
    other_path[0] = other
    for t in range(1, ESCAPE_STEPS + 2):  # the other car keeps its speed and heading
        q = other_path[t - 1]
        other_path[t, 0], other_path[t, 1], other_path[t, 2], other_path[t, 3] = step_pose(
            q[0], q[1], q[2], q[3], 0.0, 0.0, dt, v_max
        )
    best, best_depth = order[0], -1
    for i in range(order.shape[0]):
        depth = _safe_depth(order[i], car, other_path, other_present, search)
        if depth == ESCAPE_STEPS + 1:
            return order[i]
        if depth > best_depth:
            best, best_depth = order[i], depth
    return best


@njit(cache=True)
def traffic_safe_actions(orders, copies, cars, traffic, search, out):
    """``out[i]`` = :func:`first_safe_action` of ``orders[i]`` (int64 (M, 6)) for car ``cars[i]``
    of copy ``copies[i]`` (int64 (M,)) of a two-car :class:`roundabout_env.vector_env.VectorTraffic`."""
    for i in range(copies.shape[0]):
        b, car = copies[i], cars[i]
        route = traffic.routes[b, car, : traffic.route_length[b, car]]
        state = (traffic.poses[b, car], route, traffic.route_index[b, car], traffic.exit_arm[b, car])
        other = 1 - car
        out[i] = first_safe_action(
            orders[i], state, traffic.poses[b, other], traffic.active[b, other], search
        )


class SafetyCheck:
    """The check for the (copy, car)s of a two-car :class:`roundabout_env.vector_env.VectorTraffic`,
    with the arrays of one shared model."""

    def __init__(self, model):
        config = model.config
        self.search = (model.controls, float(config.dt), float(config.v_max), model.table, model.zones)

    def actions(self, logits: np.ndarray, traffic, copies: np.ndarray, cars: np.ndarray) -> np.ndarray:
        """int64 (M,): per row of ``logits`` (M, 6), the net's best action for car ``cars[i]`` of
        copy ``copies[i]`` that passes the check, else the one that fails latest."""
        orders = np.argsort(-logits, axis=1, kind="stable").astype(np.int64)
        out = np.empty(len(copies), dtype=np.int64)
        traffic_safe_actions(
            orders,
            np.asarray(copies, dtype=np.int64),
            np.asarray(cars, dtype=np.int64),
            traffic,
            self.search,
            out,
        )
        return out

    def action(self, logits: np.ndarray, traffic, b: int, car: int) -> int:
        """:meth:`actions` of one (copy, car), logits (6,)."""
        return int(self.actions(logits[None], traffic, np.array([b]), np.array([car]))[0])

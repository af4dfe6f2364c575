"""Upper bounds of the reward below a search node: what makes the branch and bound exact.

The reasoning is in :mod:`agents.drivers.branch_and_bound`'s docstring: the next position does not
depend on the action, later positions lie in discs of the distance that can still be driven, the
route index can only pass gates those discs meet, and the distance to go never rises as the index
advances. :func:`remaining_reward_bound` sums that over the steps left in the horizon; with a
terminal term (``RoundaboutConfig.terminal_value``, :mod:`agents.drivers.cost_to_go`) the leaves'
positions lie in the disc of :func:`leaf_disc_radius`, and the terminal value, interpolated from
the table's grid nodes (a convex combination), is at most the largest node value of the cells that
disc touches (:func:`agents.drivers.cost_to_go.region_maximum`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit

from roundabout_env.features import Feature

_SQRT2 = math.sqrt(2.0)


@njit(cache=True)
def disc_l1_distance(dx: float, dy: float, radius: float) -> float:
    """Smallest L1 norm of (dx, dy) − u over all u with |u|₂ ≤ radius: the exact L1 distance [m]
    from a disc of that radius to a point at offset (dx, dy) from its centre."""
    a, b = abs(dx), abs(dy)
    if radius <= 0.0:
        return a + b
    low, high = min(a, b), max(a, b)
    if low * _SQRT2 >= radius:  # move diagonally: both coordinates shrink by radius/√2
        return a + b - radius * _SQRT2
    # zero the small coordinate, spend the rest of the radius on the large one
    return max(high - math.sqrt(radius * radius - low * low), 0.0)


@njit(cache=True)
def passable_gate(x: float, y: float, radius: float, route, gate: int) -> int:
    """The first gate from ``gate`` on whose half-strip (the region
    :func:`roundabout_env.routes.advance_route` tests) a disc of ``radius`` [m] around (x, y) does
    not meet: a car staying in the disc cannot advance its route index beyond it. ``len(route)``
    if every gate up to the objective's can be passed."""
    count = route.shape[0]
    reach = radius + 1e-9  # a gate touched by the disc's rim counts as passable
    while gate < count:
        dx = x - route[gate, 0]
        dy = y - route[gate, 1]
        along = dx * route[gate, 2] + dy * route[gate, 3]
        outside = max(abs(-dx * route[gate, 3] + dy * route[gate, 2]) - route[gate, 4], 0.0)
        behind = min(along, 0.0)
        if outside * outside + behind * behind > reach * reach:
            break
        gate += 1
    return gate


@njit(cache=True)
def distance_to_go_bound(x: float, y: float, radius: float, route, gate: int) -> tuple[float, int]:
    """(A lower bound [m] of :func:`roundabout_env.routes.distance_to_go` anywhere within
    ``radius`` of (x, y), with the route index ``gate`` advanced by any gates passed on the way;
    the first gate the disc cannot pass). The distance to go never rises as the index advances,
    so the bound is the exact L1 distance from the disc to that gate's point plus its ``rest``."""
    gate = passable_gate(x, y, radius, route, gate)
    if gate >= route.shape[0]:
        return 0.0, gate
    return disc_l1_distance(route[gate, 0] - x, route[gate, 1] - y, radius) + route[gate, 5], gate


class RestBoundModel(NamedTuple):
    """The numbers :func:`remaining_reward_bound` needs (no arrays, so a per-child call costs no
    reference counting): dt [s], v_max [m/s], a_max [m/s²] (as in
    :class:`~agents.drivers.tree_search.SearchModel`), horizon n, the weights w3 (distance
    to go) and w6 (speed)."""

    dt: float
    v_max: float
    a_max: float
    horizon: int
    w_distance: float
    w_speed: float


@njit(cache=True)
def rest_bound_model(model):
    """The :class:`RestBoundModel` of a :class:`~agents.drivers.tree_search.SearchModel`."""
    weights = model.weights
    return RestBoundModel(
        model.dt,
        model.v_max,
        model.a_max,
        model.horizon,
        weights[Feature.DISTANCE],
        weights[Feature.SPEED],
    )


@njit(cache=True)
def remaining_reward_bound(next_x, next_y, speed, gate, depth, route, powers, limits):
    """Upper bound of Σ_{j=depth}^{n−1} λ^j R(X(t+j+1)) below a node at ``depth`` with speed
    ``speed`` [m/s] and route index ``gate`` on ``route`` (K, 6), whose next position
    X(t+depth+1) is (next_x, next_y) [m] (the same for every action: eq. (1) moves with the old
    speed and heading); powers float64 (n,) the λ^j, limits a :class:`RestBoundModel`. The discs
    grow with j around that position, so the furthest passable gate is searched on from where
    the last one stopped."""
    dt, v_max, a_max = limits.dt, limits.v_max, limits.a_max
    radius = 0.0
    speed_bound = speed
    total = 0.0
    for j in range(depth, limits.horizon):
        if a_max > 0.0:
            speed_bound = min(speed_bound + a_max * dt, v_max)
        distance, gate = distance_to_go_bound(next_x, next_y, radius, route, gate)
        total += powers[j] * (-limits.w_distance * distance + limits.w_speed * speed_bound)
        radius += speed_bound * dt
    return total


@njit(cache=True)
def leaf_disc_radius(speed, depth, limits):
    """The radius [m] of the disc around the next position X(t+depth+1) that holds every leaf
    position X(t+n) below the node (the disc :func:`remaining_reward_bound` uses at j = n − 1)."""
    dt, v_max, a_max = limits.dt, limits.v_max, limits.a_max
    radius = 0.0
    speed_bound = speed
    for _ in range(depth, limits.horizon - 1):
        if a_max > 0.0:
            speed_bound = min(speed_bound + a_max * dt, v_max)
        radius += speed_bound * dt
    return radius

"""Exact branch-and-bound search over the same tree as :mod:`agents.drivers.tree_search`, compiled with numba.

It returns exactly what the exhaustive search returns: the same best leaf, the bit-identical
cumulative reward Σ_{j=0}^{n−1} λ^j R(X(t+j+1)), and the same tie-break (among equal values the
smallest base-6 leaf index, i.e. the lexicographically smallest action sequence). It gets there by
not visiting subtrees that provably cannot beat the best leaf found so far.

How, and why it is exact:

* **Same arithmetic.** A node's pose, route index and own reward are computed by the very function
  :func:`agents.drivers.tree_search.expand_tree` uses
  (:func:`agents.drivers.tree_search.expand_children`), and a path's value is accumulated as
  ``parent + λ^d · (own + pair)`` from the root down, as
  :func:`agents.drivers.tree_search.path_values_against` does, so every visited leaf carries the
  exhaustive search's value to the last bit.
* **Admissible bounds.** Below a node of depth d the remaining reward Σ_{j=d}^{n−1} λ^j R(X(t+j+1))
  is bounded from above (:func:`remaining_reward_bound`) using three facts of the model:
  the penalty features φ1, φ2, φ4, φ5 are ≤ 0 and their weights ≥ 0; the speed after j more steps
  is at most min(v + a_max·j·Δt, v_max), which bounds φ6 and the reach; and the distance to go φ3.
  For φ3 the naive "the distance falls by at most the distance driven" is **not** admissible:
  passing a route gate drops the distance to go by the gap between reference points with almost
  no motion, and to 0 at the objective. The bound used instead: the next position X(t+d+1) does not
  depend on the action (eq. (1) moves with the old speed and heading), and later positions lie in
  a disc around it whose radius is the largest distance that can be driven. The route index can
  only pass a gate whose half-strip (the region :func:`roundabout_env.routes.advance_route` tests)
  meets that disc, and the distance to go never rises as the index advances (triangle inequality:
  the L1 distance to point k+1 is at most that to point k plus the leg between them, which is what
  ``rest`` adds). So the distance to go is at least the exact L1 distance from the disc to the
  furthest passable gate's point plus that point's ``rest`` (0 if the objective gate is passable).
  A small margin (:data:`BOUND_MARGIN`) covers floating-point rounding of the bound itself.
* **Strict pruning.** A subtree is skipped only when its bound is strictly below the incumbent,
  so a leaf of equal value and smaller index can never be lost; leaves replace the incumbent when
  strictly better, or equal with a smaller index.
* **Good incumbents early.** The six constant sequences are evaluated first, and the children of
  every node are visited best bound first.

The searches of an adaptive decision share each car's node cache (:class:`NodeCache`): a node's
pose, own reward and bound of the reward below it are computed at most once per decision,
whichever search reaches it first. :func:`search_against` takes any number of other cars whose
trajectories are fixed; :func:`search` is its two-car form (one other car), with the same
arguments and results as before the N-car drivers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from agents.drivers.tree_search import expand_children, heading_twins, pair_reward_against, single_other

#: Absolute slack [reward units] added to every bound, far above the rounding error of the bound's
#: few dozen floating-point operations on values of magnitude < 1e6, far below any reward step.
BOUND_MARGIN = 1e-6

_SQRT2 = math.sqrt(2.0)


class NodeCache:
    """One car's search tree at one traffic state, filled lazily, in the depth-major layout of
    :func:`agents.drivers.tree_search.expand_tree` (node ``offsets[d−1] + i`` is sequence ``i`` of depth d).

    A node is computed when ``stamp[node] == generation``; :meth:`reset` starts a new traffic
    state by advancing the generation, so a policy reuses one cache per car from decision to
    decision without clearing (or re-allocating) arrays of Σ 6^d rows (335,922 at n = 7).

    Attributes (N = Σ_{d=1..n} A^d nodes):
        poses: float64 (N, 4), the pose (x, y, θ, v) reached; valid where computed.
        route_index: int64 (N,), the route index at that pose.
        own: float64 (N,), the own part of the stage reward there (φ2, φ3, φ5, φ6).
        stamp: int64 (N,), the generation in which each node was computed.
        rest_bound: float64 (N,), the bound of the reward below a node (:func:`remaining_reward_bound`,
            without the margin), valid where ``rest_stamp == generation``.
        rest_stamp: int64 (N,), the generation in which each node's bound was computed.
        generation: int, the current traffic state's generation.
    """

    def __init__(self, n_actions: int, horizon: int):
        total = sum(n_actions**d for d in range(1, horizon + 1))
        self.n_actions, self.horizon = n_actions, horizon
        self.poses = np.empty((total, 4))
        self.route_index = np.empty(total, dtype=np.int64)
        self.own = np.empty(total)
        self.stamp = np.zeros(total, dtype=np.int64)
        self.rest_bound = np.empty(total)
        self.rest_stamp = np.zeros(total, dtype=np.int64)
        self.generation = 1

    def reset(self) -> None:
        """Forget every node: the next search is of a new traffic state."""
        self.generation += 1

    @property
    def arrays(self) -> tuple:
        """(poses, route_index, own, stamp, generation), the arguments the compiled search takes."""
        return self.poses, self.route_index, self.own, self.stamp, self.generation

    @property
    def bound_arrays(self) -> tuple:
        """(rest_bound, rest_stamp): each node's bound of the reward below it, valid where
        ``rest_stamp == generation`` (:func:`search_against` reads and fills them)."""
        return self.rest_bound, self.rest_stamp

    @property
    def computed(self) -> int:
        """How many nodes of the current traffic state have been evaluated."""
        return int((self.stamp == self.generation).sum())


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


@njit(cache=True)
def remaining_reward_bound(
    x, y, cos_h, sin_h, speed, route_index, depth, horizon, route, dt, v_max, a_max, weights, powers
):
    """Upper bound of Σ_{j=depth}^{n−1} λ^j R(X(t+j+1)) below a node of ``depth`` at pose
    (x, y), heading (cos_h, sin_h), speed [m/s], with ``route_index``; ``powers`` (n,) holds λ^j,
    a_max the largest acceleration of the action set [m/s²]. The discs grow with j around the
    same centre, so the furthest passable gate is searched on from where the last one stopped."""
    next_x = x + speed * cos_h * dt
    next_y = y + speed * sin_h * dt
    radius = 0.0
    speed_bound = speed
    gate = route_index
    total = 0.0
    for j in range(depth, horizon):
        if a_max > 0.0:
            speed_bound = min(speed_bound + a_max * dt, v_max)
        distance, gate = distance_to_go_bound(next_x, next_y, radius, route, gate)
        total += powers[j] * (-weights[2] * distance + weights[5] * speed_bound)
        radius += speed_bound * dt
    return total


@njit(cache=True)
def _add_step(depth, parent_value, own_reward_value, pair_value, other_present, powers):
    """Cumulative reward of a node: the parent's plus λ^depth·R, summed as path_values does."""
    reward = own_reward_value
    if other_present:
        reward += pair_value
    if depth == 0:
        return powers[0] * reward
    return parent_value + powers[depth] * reward


@njit(cache=True)
def search(
    pose,
    route,
    route_index,
    exit_arm,
    controls,
    dt,
    v_max,
    horizon,
    table,
    zones,
    weights,
    discount,
    other_trajectory,
    other_present,
    per_first_action,
    poses,
    node_route_index,
    own,
    stamp,
    generation,
):
    """Exact best leaf by branch and bound against one other car: :func:`search_against` with
    other_trajectory (n, ≥3) of its predicted (x, y, θ) after steps 1..n as the only row
    (ignored when ``other_present`` is False), as in :func:`agents.drivers.tree_search.path_values`.
    Same arguments otherwise, same results."""
    others, present = single_other(other_trajectory, other_present, horizon)
    return search_against(
        pose,
        route,
        route_index,
        exit_arm,
        controls,
        dt,
        v_max,
        horizon,
        table,
        zones,
        weights,
        discount,
        others,
        present,
        per_first_action,
        poses,
        node_route_index,
        own,
        stamp,
        generation,
        np.empty(0),
        np.zeros(0, dtype=np.int64),
    )


@njit(cache=True)
def search_against(
    pose,
    route,
    route_index,
    exit_arm,
    controls,
    dt,
    v_max,
    horizon,
    table,
    zones,
    weights,
    discount,
    others,
    others_present,
    per_first_action,
    poses,
    node_route_index,
    own,
    stamp,
    generation,
    rest_bound,
    rest_stamp,
):
    """Exact best leaf by branch and bound, against several other cars whose trajectories are fixed.

    pose (4,), route (K, 6), route_index, exit_arm, controls (A, 2), horizon n and the road arrays
    as in :func:`agents.drivers.tree_search.expand_tree`; others float64 (M, n, ≥3), each other
    car's predicted (x, y, θ) after steps 1..n, and others_present bool (M,), which rows count
    (φ1, φ4 against any of them: :func:`agents.drivers.tree_search.pair_reward_against`);
    poses/node_route_index/own/stamp/generation the arrays of a :class:`NodeCache`
    (``NodeCache.arrays``; read and filled); rest_bound float64 (N,) / rest_stamp int64 (N,) its
    ``bound_arrays`` (read and filled: the bound of the reward below a node depends on the node
    alone, so the searches of one car at one state share them), or two empty arrays to compute
    every bound afresh (what :func:`search` does).

    Returns (leaves int64 (A,), values float64 (A,)). With ``per_first_action`` False, entry 0
    holds the best leaf over the whole tree and its value (what
    :func:`agents.drivers.tree_search.best_leaf` of
    :func:`agents.drivers.tree_search.path_values_against` returns); with it True, entry a holds
    the best leaf and value among the sequences starting with action a (every first action
    searched exactly).
    """
    n_actions = controls.shape[0]
    share_bounds = rest_bound.shape[0] > 0
    other_present = False
    for m in range(others.shape[0]):
        other_present = other_present or others_present[m]
    twins = heading_twins(controls)
    scratch = np.empty((n_actions, 3))
    a_max = controls[0, 0]
    for action in range(n_actions):
        a_max = max(a_max, controls[action, 0])
    powers = np.empty(horizon)
    weight = 1.0
    for depth in range(horizon):
        powers[depth] = weight
        weight *= discount
    offsets = np.zeros(horizon + 1, dtype=np.int64)  # offsets[d]: first node of depth d + 1
    width = 1
    for depth in range(horizon):
        width *= n_actions
        offsets[depth + 1] = offsets[depth] + width
    best_leaf = np.full(n_actions, -1, dtype=np.int64)
    best_value = np.full(n_actions, -np.inf)

    # Incumbents: the constant sequences (a, a, ..., a).
    for action in range(n_actions):
        value = 0.0
        local = 0
        px, py, ph, pv, pk = pose[0], pose[1], pose[2], pose[3], route_index
        for depth in range(horizon):
            expand_children(
                offsets[depth] + local * n_actions,
                px,
                py,
                ph,
                pv,
                pk,
                route,
                exit_arm,
                controls,
                twins,
                dt,
                v_max,
                table,
                zones,
                weights,
                poses,
                node_route_index,
                own,
                stamp,
                generation,
                scratch,
            )
            local = local * n_actions + action
            node = offsets[depth] + local
            pair = (
                pair_reward_against(
                    poses[node, 0],
                    poses[node, 1],
                    poses[node, 2],
                    others,
                    others_present,
                    depth,
                    zones,
                    weights,
                )
                if other_present
                else 0.0
            )
            value = _add_step(depth, value, own[node], pair, other_present, powers)
            px, py, ph, pv, pk = (
                poses[node, 0],
                poses[node, 1],
                poses[node, 2],
                poses[node, 3],
                node_route_index[node],
            )
        group = action if per_first_action else 0
        if value > best_value[group] or (value == best_value[group] and local < best_leaf[group]):
            best_value[group] = value
            best_leaf[group] = local

    # Depth-first, best bound first. Level d of the stack holds the children (depth d + 1) of the
    # node on the current path at depth d (the root for d = 0), sorted by bound, descending.
    child_local = np.empty((horizon, n_actions), dtype=np.int64)
    child_value = np.empty((horizon, n_actions))
    child_bound = np.empty((horizon, n_actions))
    pair = np.zeros(n_actions)
    heading_cos = np.empty(n_actions)
    heading_sin = np.empty(n_actions)
    cursor = np.zeros(horizon, dtype=np.int64)
    path_local = np.zeros(horizon + 1, dtype=np.int64)
    path_value = np.zeros(horizon + 1)
    level = 0
    expand = True
    while level >= 0:
        if expand:  # fill stack level `level` with the children of the path's node at that depth
            if level == 0:
                px, py, ph, pv, pk = pose[0], pose[1], pose[2], pose[3], route_index
            else:
                parent = offsets[level - 1] + path_local[level]
                px, py, ph, pv, pk = (
                    poses[parent, 0],
                    poses[parent, 1],
                    poses[parent, 2],
                    poses[parent, 3],
                    node_route_index[parent],
                )
            first_child = offsets[level] + path_local[level] * n_actions
            expand_children(
                first_child,
                px,
                py,
                ph,
                pv,
                pk,
                route,
                exit_arm,
                controls,
                twins,
                dt,
                v_max,
                table,
                zones,
                weights,
                poses,
                node_route_index,
                own,
                stamp,
                generation,
                scratch,
            )
            for action in range(n_actions):
                local = path_local[level] * n_actions + action
                node = first_child + action
                twin = twins[action]
                if twin == action:
                    if other_present:
                        pair[action] = pair_reward_against(
                            poses[node, 0],
                            poses[node, 1],
                            poses[node, 2],
                            others,
                            others_present,
                            level,
                            zones,
                            weights,
                        )
                    heading_cos[action] = math.cos(poses[node, 2])
                    heading_sin[action] = math.sin(poses[node, 2])
                else:
                    pair[action] = pair[twin]
                    heading_cos[action] = heading_cos[twin]
                    heading_sin[action] = heading_sin[twin]
                value = _add_step(level, path_value[level], own[node], pair[action], other_present, powers)
                bound = value
                if level + 1 < horizon:
                    if share_bounds and rest_stamp[node] == generation:
                        rest = rest_bound[node]
                    else:
                        rest = remaining_reward_bound(
                            poses[node, 0],
                            poses[node, 1],
                            heading_cos[action],
                            heading_sin[action],
                            poses[node, 3],
                            node_route_index[node],
                            level + 1,
                            horizon,
                            route,
                            dt,
                            v_max,
                            a_max,
                            weights,
                            powers,
                        )
                        if share_bounds:
                            rest_bound[node] = rest
                            rest_stamp[node] = generation
                    bound += rest + BOUND_MARGIN * (1.0 + abs(value))
                # insertion sort, descending bound, stable (smaller action first on equal bounds)
                slot = action
                while slot > 0 and child_bound[level, slot - 1] < bound:
                    child_local[level, slot] = child_local[level, slot - 1]
                    child_value[level, slot] = child_value[level, slot - 1]
                    child_bound[level, slot] = child_bound[level, slot - 1]
                    slot -= 1
                child_local[level, slot] = local
                child_value[level, slot] = value
                child_bound[level, slot] = bound
            cursor[level] = 0
            expand = False
        if cursor[level] >= n_actions:
            level -= 1
            continue
        slot = cursor[level]
        cursor[level] += 1
        local = child_local[level, slot]
        group = local // (n_actions**level) if per_first_action else 0
        if child_bound[level, slot] < best_value[group]:
            if not per_first_action:
                cursor[level] = n_actions  # sorted: no later sibling can do better
            continue
        if level + 1 == horizon:  # a leaf: its bound is its value
            value = child_value[level, slot]
            if value > best_value[group] or (value == best_value[group] and local < best_leaf[group]):
                best_value[group] = value
                best_leaf[group] = local
            continue
        level += 1
        path_local[level] = local
        path_value[level] = child_value[level - 1, slot]
        expand = True
    return best_leaf, best_value


@njit(cache=True)
def path_poses(
    leaf,
    pose,
    route,
    route_index,
    exit_arm,
    controls,
    dt,
    v_max,
    horizon,
    table,
    zones,
    weights,
    poses,
    node_route_index,
    own,
    stamp,
    generation,
):
    """Poses (n, 4) after steps 1..n along a leaf's sequence, from (and into) the node cache."""
    n_actions = controls.shape[0]
    twins = heading_twins(controls)
    scratch = np.empty((n_actions, 3))
    out = np.empty((horizon, 4))
    px, py, ph, pv, pk = pose[0], pose[1], pose[2], pose[3], route_index
    offset = 0
    width = 1
    parent_local = 0
    for depth in range(horizon):
        width *= n_actions
        local = leaf // (n_actions ** (horizon - 1 - depth))
        expand_children(
            offset + parent_local * n_actions,
            px,
            py,
            ph,
            pv,
            pk,
            route,
            exit_arm,
            controls,
            twins,
            dt,
            v_max,
            table,
            zones,
            weights,
            poses,
            node_route_index,
            own,
            stamp,
            generation,
            scratch,
        )
        node = offset + local
        out[depth] = poses[node]
        px, py, ph, pv, pk = (
            poses[node, 0],
            poses[node, 1],
            poses[node, 2],
            poses[node, 3],
            node_route_index[node],
        )
        parent_local = local
        offset += width
    return out

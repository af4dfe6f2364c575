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
* **A terminal term** (``RoundaboutConfig.terminal_value``) is bounded by
  :func:`terminal_bound`, whose cost is far above the stage terms', so a child's own bound of it
  is computed only when the child comes first among the siblings left (:func:`_tighten`); until
  then its parent's bound of it stands in (it holds every leaf below the child as well).

The searches of an adaptive decision share each car's node cache (:class:`NodeCache`): a node's
pose, own reward and bound of the reward below it are computed at most once per decision,
whichever search reaches it first. :func:`search_against` takes any number of other cars whose
trajectories are fixed; :func:`search` is its two-car form (one other car), with the same
arguments and results as before the N-car drivers.

The per-node kernels (:func:`_fill_level`, :func:`_add_step` and the tree search's
:func:`~agents.drivers.tree_search.expand_children`) are inlined into the search loop: a call
that is handed the tuples counts references to each of their arrays, at every expanded node
(docs/cost_to_go.md, "What it costs the paper's form": the inlined search is 1.1x as fast).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from agents.drivers.bounds import leaf_disc_radius, remaining_reward_bound, rest_bound_model
from agents.drivers.cost_to_go import ENUMERATED_ACTIONS, LeafRegion, enumerated_maximum, region_maximum
from agents.drivers.tree_search import (
    expand_children,
    node_arrays,
    pair_reward_against,
    single_other,
)

#: Absolute slack [reward units] added to every bound, far above the rounding error of the bound's
#: few dozen floating-point operations on values of magnitude < 1e6, far below any reward step.
BOUND_MARGIN = 1e-6


class NodeCache:
    """One car's search tree at one traffic state, filled lazily: the
    :class:`agents.drivers.tree_search.NodeArrays` ``nodes`` the compiled searches read and fill.

    A node is computed when its stamp equals the generation; :meth:`reset` starts a new traffic
    state by advancing the generation, so a policy reuses one cache per car from decision to
    decision without clearing (or re-allocating) arrays of Σ 6^d rows (335,922 at n = 7).
    """

    def __init__(self, n_actions: int, horizon: int):
        self.n_actions, self.horizon = n_actions, horizon
        self.nodes = node_arrays(n_actions, horizon)

    def reset(self) -> None:
        """Forget every node: the next search is of a new traffic state."""
        self.nodes.generation[0] += 1

    @property
    def generation(self) -> int:
        """The current traffic state's generation."""
        return int(self.nodes.generation[0])

    @property
    def rest_stamp(self) -> np.ndarray:
        """int64 (M,): the generation in which each node's bound of the reward below it was computed
        (minus it where, with a terminal term, the bound holds the stage terms only so far)."""
        return self.nodes.rest_stamp

    @property
    def computed(self) -> int:
        """How many nodes of the current traffic state have been evaluated."""
        return int((self.nodes.stamp == self.generation).sum())


@njit(cache=True, inline="always")
def _add_step(depth, parent_value, own_reward_value, pair_value, other_present, powers):
    """Cumulative reward of a node: the parent's plus λ^depth·R, summed as path_values does."""
    reward = own_reward_value
    if other_present:
        reward += pair_value
    if depth == 0:
        return powers[0] * reward
    return parent_value + powers[depth] * reward


class _Stack(NamedTuple):
    """The depth-first search's state. Level d holds the children (depth d + 1) of the node on the
    current path at depth d (the root for d = 0), sorted by bound, descending: their local
    indices, values and bounds (n, A); cursor (n,), the next child to visit per level; path_local
    and path_value (n + 1,), the path's nodes and their values; heading (A, 3), the pair reward,
    cos θ and sin θ of each child of the level being filled; scratch (A, 3) for the node builder.
    With a terminal term: child_terminal (n, A), the bound of the terminal term below each child
    where it was computed (:func:`_tighten`; NaN where the child's bound still holds its
    parent's, +inf where it was computed by an earlier search of the node cache), and
    path_terminal (n + 1,), that of the path's nodes (+inf at the root: no bound yet)."""

    child_local: np.ndarray
    child_value: np.ndarray
    child_bound: np.ndarray
    cursor: np.ndarray
    path_local: np.ndarray
    path_value: np.ndarray
    heading: np.ndarray
    scratch: np.ndarray
    child_terminal: np.ndarray
    path_terminal: np.ndarray


@njit(cache=True)
def _new_stack(n_actions, horizon):
    return _Stack(
        np.empty((horizon, n_actions), dtype=np.int64),
        np.empty((horizon, n_actions)),
        np.empty((horizon, n_actions)),
        np.zeros(horizon, dtype=np.int64),
        np.zeros(horizon + 1, dtype=np.int64),
        np.zeros(horizon + 1),
        np.zeros((n_actions, 3)),
        np.empty((n_actions, 3)),
        np.zeros((horizon, n_actions)),
        np.full(horizon + 1, np.inf),
    )


@njit(cache=True)
def _any(flags):
    found = False
    for flag in flags:
        found = found or flag
    return found


@njit(cache=True)
def _constant_sequence(action, model, car, nodes, others, present, scratch):
    """(leaf, value) of the sequence (a, a, ..., a): the incumbents the search starts from."""
    n_actions, horizon, offsets = model.controls.shape[0], model.horizon, model.offsets
    zones, weights, powers = model.zones, model.weights, model.powers
    poses, own = nodes.poses, nodes.own
    other_present = _any(present)
    value = 0.0
    local = 0
    parent = -1
    for depth in range(horizon):
        expand_children(offsets[depth] + local * n_actions, parent, car, model, nodes, scratch)
        local = local * n_actions + action
        node = offsets[depth] + local
        pair = 0.0
        if other_present:
            pair = pair_reward_against(
                poses[node, 0], poses[node, 1], poses[node, 2], others, present, depth, zones, weights
            )
        value = _add_step(depth, value, own[node], pair, other_present, powers)
        parent = node
    return local, value


@njit(cache=True, inline="always")
def _fill_level(level, model, car, nodes, others, present, stack):
    """Stack level ``level``: the children of the path's node at that depth (built by the
    caller), with their values and bounds, sorted by bound, descending (stable: the smaller
    action first on equal bounds). A child's bound is its value plus the bound of the reward
    below it (kept in ``nodes``' rest_bound, valid where rest_stamp is this generation) and the
    margin; a leaf's is its value. With a terminal term a child's own bound of it is computed
    only when the child comes first (:func:`_tighten`); until then rest_bound holds the stage
    terms' bound (rest_stamp minus the generation) and the terminal term's is its parent's,
    which bounds every leaf below the child too. Every array is read out of the tuples before
    the first branch (module docstring of :mod:`agents.drivers.tree_search`)."""
    twins, offsets, zones, weights, powers = (
        model.twins,
        model.offsets,
        model.zones,
        model.weights,
        model.powers,
    )
    leaves, dt, limits = level + 1 >= model.horizon, model.dt, rest_bound_model(model)
    poses, own, route_index, route = nodes.poses, nodes.own, nodes.route_index, car.route
    rest_bound, rest_stamp, generation = nodes.rest_bound, nodes.rest_stamp, nodes.generation[0]
    staged = -generation if model.has_terminal else generation  # the stamp of a stage-only bound
    child_local, child_value, child_bound = stack.child_local, stack.child_value, stack.child_bound
    heading, path_local, parent_value = stack.heading, stack.path_local[level], stack.path_value[level]
    child_terminal, parent_terminal = stack.child_terminal, stack.path_terminal[level]
    stack.cursor[level] = 0
    n_actions = twins.shape[0]
    other_present = _any(present)
    first_child = offsets[level] + path_local * n_actions
    for action in range(n_actions):
        node = first_child + action
        twin = twins[action]
        if twin == action:
            if other_present:
                heading[action, 0] = pair_reward_against(
                    poses[node, 0], poses[node, 1], poses[node, 2], others, present, level, zones, weights
                )
            heading[action, 1] = math.cos(poses[node, 2])
            heading[action, 2] = math.sin(poses[node, 2])
        else:
            heading[action, 0] = heading[twin, 0]
            heading[action, 1] = heading[twin, 1]
            heading[action, 2] = heading[twin, 2]
        value = _add_step(level, parent_value, own[node], heading[action, 0], other_present, powers)
        rest, terminal = 0.0, np.inf  # +inf: a bound of an earlier search, its terminal part not kept
        if not leaves:
            if rest_stamp[node] != generation and rest_stamp[node] != -generation:
                speed = poses[node, 3]
                next_x = poses[node, 0] + speed * heading[action, 1] * dt
                next_y = poses[node, 1] + speed * heading[action, 2] * dt
                rest_bound[node] = remaining_reward_bound(
                    next_x, next_y, speed, route_index[node], level + 1, route, powers, limits
                )
                rest_stamp[node] = staged
            rest = rest_bound[node]
            if rest_stamp[node] != generation:
                rest, terminal = rest + parent_terminal, np.nan
        bound = value if leaves else value + (rest + BOUND_MARGIN * (1.0 + abs(value)))
        slot = action
        while slot > 0 and child_bound[level, slot - 1] < bound:
            child_local[level, slot] = child_local[level, slot - 1]
            child_value[level, slot] = child_value[level, slot - 1]
            child_bound[level, slot] = child_bound[level, slot - 1]
            child_terminal[level, slot] = child_terminal[level, slot - 1]
            slot -= 1
        child_local[level, slot] = path_local * n_actions + action
        child_value[level, slot] = value
        child_bound[level, slot] = bound
        child_terminal[level, slot] = terminal


@njit(cache=True)
def _tighten(level, slot, model, car, nodes, stack):
    """The child in ``slot`` of stack level ``level``, whose bound still holds its parent's bound
    of the terminal term: its own (:func:`terminal_bound`, or the parent's where that is lower)
    added to its stage terms' bound in ``nodes``, and the child moved down the level past the
    siblings whose bounds are now higher (the level stays sorted, descending)."""
    poses, rest_bound, rest_stamp = nodes.poses, nodes.rest_bound, nodes.rest_stamp
    child_local, child_value, child_bound = stack.child_local, stack.child_value, stack.child_bound
    child_terminal, n_actions, dt = stack.child_terminal, model.controls.shape[0], model.dt
    local, value = child_local[level, slot], child_value[level, slot]
    node = model.offsets[level] + local
    speed = poses[node, 3]
    next_x = poses[node, 0] + speed * math.cos(poses[node, 2]) * dt
    next_y = poses[node, 1] + speed * math.sin(poses[node, 2]) * dt
    terminal = min(
        terminal_bound(model, car, next_x, next_y, poses[node, 2], speed, level), stack.path_terminal[level]
    )
    rest_bound[node] += terminal
    rest_stamp[node] = nodes.generation[0]
    bound = value + (rest_bound[node] + BOUND_MARGIN * (1.0 + abs(value)))
    while slot + 1 < n_actions and child_bound[level, slot + 1] > bound:
        child_local[level, slot] = child_local[level, slot + 1]
        child_value[level, slot] = child_value[level, slot + 1]
        child_bound[level, slot] = child_bound[level, slot + 1]
        child_terminal[level, slot] = child_terminal[level, slot + 1]
        slot += 1
    child_local[level, slot], child_value[level, slot] = local, value
    child_bound[level, slot], child_terminal[level, slot] = bound, terminal


@njit(cache=True)
def _path_terminal(level, slot, model, car, nodes, stack):
    """The bound of the terminal term below the child in ``slot`` of stack level ``level``, which
    the search descends into: as :func:`_tighten` made it, or, for a bound an earlier search of
    the node cache made, that bound less the stage terms' (recomputed; the difference's rounding
    is far inside :data:`BOUND_MARGIN`)."""
    terminal = stack.child_terminal[level, slot]
    if terminal != np.inf:
        return terminal
    poses, route_index = nodes.poses, nodes.route_index
    node = model.offsets[level] + stack.child_local[level, slot]
    speed, dt = poses[node, 3], model.dt
    next_x = poses[node, 0] + speed * math.cos(poses[node, 2]) * dt
    next_y = poses[node, 1] + speed * math.sin(poses[node, 2]) * dt
    stage = remaining_reward_bound(
        next_x, next_y, speed, route_index[node], level + 1, car.route, model.powers, rest_bound_model(model)
    )
    return nodes.rest_bound[node] - stage


@njit(cache=True)
def terminal_bound(model, car, next_x, next_y, heading, speed, level):
    """λ^n times the largest terminal value a leaf below a node at ``level`` can have: the node's
    next position (next_x, next_y) [m], heading [rad] and speed [m/s]; its leaves lie n − 1 −
    level actions further (:class:`agents.drivers.cost_to_go.LeafRegion`): each evaluated when
    they are few, else in the disc of :func:`~agents.drivers.bounds.leaf_disc_radius` and the
    cone of the turns the steps between them can make."""
    terminal = model.terminal
    actions = model.horizon - 1 - level
    region = LeafRegion(
        next_x,
        next_y,
        leaf_disc_radius(speed, level + 1, rest_bound_model(model)),
        (actions - 1) * terminal.turn_step,
        heading,
        actions,
        speed,
    )
    if actions <= ENUMERATED_ACTIONS:
        reach = enumerated_maximum(
            terminal, model.controls, car.entry_arm, car.exit_arm, region, model.dt, model.v_max
        )
    else:
        reach = region_maximum(terminal, car.entry_arm, car.exit_arm, region)
    return model.powers[model.horizon - 1] * model.discount * reach


@njit(cache=True)
def _better(local, value, incumbent_leaf, incumbent_value):
    """Whether leaf (local, value) replaces the incumbent: strictly better, or equal with a
    smaller index (numbers only, so the search loop holds no extra array reference)."""
    return value > incumbent_value or (value == incumbent_value and local < incumbent_leaf)


@njit(cache=True)
def search_against(model, car, nodes, others, present, per_first_action):
    """Exact best leaf by branch and bound, against several other cars whose trajectories are fixed.

    model a :class:`~agents.drivers.tree_search.SearchModel`, car a
    :class:`~agents.drivers.tree_search.CarProblem`, nodes the car's
    :class:`~agents.drivers.tree_search.NodeArrays` at this traffic state (read and filled: nodes
    and the bounds below them depend on the node alone, so every search of one car at one state
    shares them); others float64 (M, n, ≥3), each other car's predicted (x, y, θ) after steps
    1..n, and present bool (M,), which rows count (φ1, φ4 against any of them:
    :func:`agents.drivers.tree_search.pair_reward_against`).

    Returns (leaves int64 (A,), values float64 (A,)). With ``per_first_action`` False, entry 0
    holds the best leaf over the whole tree and its value (what
    :func:`agents.drivers.tree_search.best_leaf` of
    :func:`agents.drivers.tree_search.path_values_against` returns); with it True, entry a holds
    the best leaf and value among the sequences starting with action a (every first action
    searched exactly).
    """
    n_actions = model.controls.shape[0]
    horizon = model.horizon
    best_leaf = np.full(n_actions, -1, dtype=np.int64)
    best_value = np.full(n_actions, -np.inf)
    stack = _new_stack(n_actions, horizon)
    for action in range(n_actions):
        local, value = _constant_sequence(action, model, car, nodes, others, present, stack.scratch)
        group = action if per_first_action else 0
        if _better(local, value, best_leaf[group], best_value[group]):
            best_leaf[group], best_value[group] = local, value
    cursor, child_local, child_value, child_bound = (
        stack.cursor,
        stack.child_local,
        stack.child_value,
        stack.child_bound,
    )
    path_local, path_value, offsets = stack.path_local, stack.path_value, model.offsets
    level = 0
    expand = True
    while level >= 0:
        if expand:  # the children of the path's node, here where the tuples are held anyway
            parent = offsets[level - 1] + path_local[level] if level > 0 else -1
            first_child = offsets[level] + path_local[level] * n_actions
            expand_children(first_child, parent, car, model, nodes, stack.scratch)
            _fill_level(level, model, car, nodes, others, present, stack)
            expand = False
        if cursor[level] >= n_actions:
            level -= 1
            continue
        slot = cursor[level]
        local = child_local[level, slot]
        group = local // (n_actions**level) if per_first_action else 0
        if child_bound[level, slot] < best_value[group]:
            # sorted: no later sibling can do better (with per_first_action, of another group)
            cursor[level] = slot + 1 if per_first_action else n_actions
            continue
        if np.isnan(stack.child_terminal[level, slot]):  # its own terminal bound, then pick again
            _tighten(level, slot, model, car, nodes, stack)
            continue
        cursor[level] += 1
        if level + 1 == horizon:  # a leaf: its bound is its value
            if _better(local, child_value[level, slot], best_leaf[group], best_value[group]):
                best_leaf[group], best_value[group] = local, child_value[level, slot]
            continue
        if model.has_terminal:
            stack.path_terminal[level + 1] = _path_terminal(level, slot, model, car, nodes, stack)
        level += 1
        path_local[level] = local
        path_value[level] = child_value[level - 1, slot]
        expand = True
    return best_leaf, best_value


@njit(cache=True)
def search(model, car, nodes, other_trajectory, other_present, per_first_action):
    """Exact best leaf by branch and bound against one other car: :func:`search_against` with
    other_trajectory (n, ≥3) of its predicted (x, y, θ) after steps 1..n as the only row
    (ignored when ``other_present`` is False), as in :func:`agents.drivers.tree_search.path_values`.
    Same arguments otherwise, same results."""
    others, present = single_other(other_trajectory, other_present, model.horizon)
    return search_against(model, car, nodes, others, present, per_first_action)


@njit(cache=True)
def path_poses(leaf, model, car, nodes):
    """Poses (n, 4) after steps 1..n along a leaf's sequence, from (and into) the node cache."""
    n_actions = model.controls.shape[0]
    horizon = model.horizon
    scratch = np.empty((n_actions, 3))
    out = np.empty((horizon, 4))
    parent = -1
    parent_local = 0
    for depth in range(horizon):
        local = leaf // (n_actions ** (horizon - 1 - depth))
        expand_children(model.offsets[depth] + parent_local * n_actions, parent, car, model, nodes, scratch)
        node = model.offsets[depth] + local
        out[depth] = nodes.poses[node]
        parent = node
        parent_local = local
    return out

"""Exact receding-horizon tree search over all 6^n action sequences, compiled with numba.

The search tree of one car holds every node once: depth d has 6^d nodes, node ``i`` of depth d is
reached by the action sequence whose base-6 digits are ``i`` (first action most significant), its
parent is node ``i // 6`` of depth d−1. At n = 4 that is 6 + 36 + 216 + 1296 = 1554 nodes.

The work splits in two, following the features (:mod:`roundabout_env.features`):

* :func:`expand_tree` applies the dynamics once per node (:func:`expand_children`, the node
  builder the branch and bound of :mod:`agents.drivers.branch_and_bound` shares) and evaluates the
  features that depend on the car alone (φ2 off road, φ3 distance to go, φ5 marking, φ6 speed). This does not
  depend on
  what the other car does, so a decision that needs several searches for the same car (a level-k
  or adaptive decision) expands each car's tree once.
* :func:`path_values_against` adds the pair features (φ1 collision, φ4 safety) against the
  predicted trajectories of the other cars (fixed; φ1 = −1 if the c-zone overlaps any of theirs,
  φ4 likewise, :func:`pair_reward_against`), accumulates Σ_{j=0}^{n−1} λ^j R(X(t+j+1)) from the
  root down, and :func:`best_leaf` returns the best leaf. :func:`path_values`,
  :func:`best_response` and :func:`first_action_values` are the two-car forms (one other car).

Every compiled search takes one problem, not a list of positional arrays: the
:class:`SearchModel` of the config (the dynamics, the road table, the zones, the weights, the
discount and horizon, built once per model by :func:`search_model`), the car's
:class:`CarProblem` (pose, route, route index, exit arm) and the car's :class:`NodeArrays` (its
node tree). They are NamedTuples of arrays and numbers, which numba passes to compiled functions
as plain records (no boxing per call); a structref or jitclass would add a type to register and
keep in step for nothing the searches need (they only read the fields).

The functions that run once per node read the arrays they need out of these tuples at their top,
before any branch or loop, and index 2-D arrays element by element (``poses[node, 0]``, never the
view ``poses[node]``); a call made once per child gets numbers and the one or two arrays it reads
(:func:`agents.drivers.bounds.remaining_reward_bound`), not the tuples. numba counts
references to every array a function holds (an atomic ``NRT_incref``/``NRT_decref`` call each,
for every array of a NamedTuple argument) and removes those counts only where it can pair them in
straight-line code, so an array read out of a tuple inside a loop, a view, or a tuple of arrays
handed to a per-child call costs a pair of calls per array each time (docs/design.md section 5
has the measured cost).

Ties are broken deterministically: among sequences of equal cumulative reward, the one with the
smallest base-6 index wins, i.e. the lexicographically smallest sequence of action ids (paper
order: maintain, accelerate, decelerate, hard brake, turn left, turn right), first action first.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from agents.drivers.cost_to_go import CostToGo, cost_to_go, no_cost_to_go, terminal_value
from roundabout_env.core import advance_car
from roundabout_env.features import own_features, own_reward, pair_features, pair_reward
from roundabout_env.model import RoundaboutModel


class SearchModel(NamedTuple):
    """What every search of one config shares, built once per config by :func:`search_model`.

    controls float64 (A, 2) of (a [m/s²], ω [rad/s]); twins int64 (A,) (:func:`heading_twins`);
    dt [s]; v_max [m/s]; a_max and a_min [m/s²], the largest and smallest acceleration of the
    action set; horizon n;
    table, the road table of :class:`roundabout_env.geometry.RoadGeometry`; zones float64 (4,),
    the c-zone and s-zone half sizes [m]; weights float64 (6,), w indexed by
    :class:`roundabout_env.features.Feature`; discount λ; powers float64 (n,), λ^j for j = 0..n−1
    (multiplied up from 1 as the searches always did); offsets int64 (n + 1,), the first node of
    each depth 1..n in the flat node arrays and their total (:func:`layer_offsets`);
    has_terminal, whether the leaves get a terminal term (``RoundaboutConfig.terminal_value``);
    terminal, the lone car's cost-to-go (:class:`agents.drivers.cost_to_go.CostToGo`; arrays of
    zeros without a terminal term).
    """

    controls: np.ndarray
    twins: np.ndarray
    dt: float
    v_max: float
    a_max: float
    a_min: float
    horizon: int
    table: np.ndarray
    zones: np.ndarray
    weights: np.ndarray
    discount: float
    powers: np.ndarray
    offsets: np.ndarray
    has_terminal: bool
    terminal: CostToGo


class CarProblem(NamedTuple):
    """One car's part of a search: pose float64 (4,) = (x [m], y [m], θ [rad], v [m/s]) at the
    root; route float64 (K, 6), route_index, exit_arm and entry_arm 0..3 as in
    :mod:`roundabout_env.routes`."""

    pose: np.ndarray
    route: np.ndarray
    route_index: int
    exit_arm: int
    entry_arm: int


class NodeArrays(NamedTuple):
    """One car's search tree, filled lazily, in the depth-major layout (node ``offsets[d−1] + i``
    is sequence ``i`` of depth d), M = Σ_{d=1..n} A^d rows.

    poses float64 (M, 4), the pose reached; route_index int64 (M,), the route index there; own
    float64 (M,), the own part of the stage reward (φ2, φ3, φ5, φ6); stamp int64 (M,), the
    generation in which a node was computed; rest_bound float64 (M,), the bound of the reward
    below a node (:func:`agents.drivers.bounds.remaining_reward_bound`), valid where
    rest_stamp int64 (M,) equals the generation (minus the generation: the stage terms' bound
    only, the terminal term's not yet added, :func:`agents.drivers.branch_and_bound._tighten`);
    generation int64 (1,), the current traffic state's generation (a node is valid where its
    stamp equals it)."""

    poses: np.ndarray
    route_index: np.ndarray
    own: np.ndarray
    stamp: np.ndarray
    rest_bound: np.ndarray
    rest_stamp: np.ndarray
    generation: np.ndarray


def node_count(n_actions: int, horizon: int) -> int:
    """M = Σ_{d=1..n} A^d, the nodes of one car's search tree."""
    return sum(n_actions**d for d in range(1, horizon + 1))


def node_arrays(n_actions: int, horizon: int, leading: tuple[int, ...] = ()) -> NodeArrays:
    """Fresh :class:`NodeArrays` with ``leading`` dimensions in front of every array (e.g. (T, N)
    for one tree per thread slot and car; index them down to one tree before a search), generation
    1 and nothing computed. The arrays are allocated untouched: memory is used only by the nodes a
    search visits."""
    total = node_count(n_actions, horizon)
    return NodeArrays(
        np.empty((*leading, total, 4)),
        np.empty((*leading, total), dtype=np.int64),
        np.empty((*leading, total)),
        np.zeros((*leading, total), dtype=np.int64),
        np.empty((*leading, total)),
        np.zeros((*leading, total), dtype=np.int64),
        np.ones((*leading, 1), dtype=np.int64),
    )


def layer_offsets(n_actions: int, horizon: int) -> np.ndarray:
    """Start index of each depth 1..n in the flat node arrays, and the total: int64 (horizon + 1,)."""
    sizes = [n_actions**d for d in range(1, horizon + 1)]
    return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)


_SEARCH_MODELS: dict[int, tuple[RoundaboutModel, SearchModel]] = {}


def search_model(model: RoundaboutModel) -> SearchModel:
    """The :class:`SearchModel` of a model's config (built once per model object, read-only)."""
    known = _SEARCH_MODELS.get(id(model))
    if known is not None and known[0] is model:
        return known[1]
    cfg = model.config
    controls = model.controls
    terminal = cost_to_go(model) if cfg.terminal_value == "lone_car" else no_cost_to_go()
    powers = np.empty(cfg.horizon)
    weight = 1.0
    for depth in range(cfg.horizon):
        powers[depth] = weight
        weight *= cfg.discount
    built = SearchModel(
        controls,
        heading_twins(controls),
        float(cfg.dt),
        float(cfg.v_max),
        float(controls[:, 0].max()),
        float(controls[:, 0].min()),
        int(cfg.horizon),
        model.table,
        model.zones,
        model.weights,
        float(cfg.discount),
        powers,
        layer_offsets(cfg.n_actions, cfg.horizon),
        cfg.terminal_value != "none",
        terminal,
    )
    _SEARCH_MODELS[id(model)] = (model, built)
    return built


@njit(cache=True)
def heading_twins(controls) -> np.ndarray:
    """int64 (A,): for each action, the first action with the same yaw rate. Children of one node
    by such actions share their heading, and all children share their position (eq. (1) moves
    with the old speed and heading), so they differ only in speed."""
    n_actions = controls.shape[0]
    twins = np.empty(n_actions, dtype=np.int64)
    for action in range(n_actions):
        twins[action] = action
        for earlier in range(action):
            if controls[earlier, 1] == controls[action, 1]:
                twins[action] = earlier
                break
    return twins


@njit(cache=True, inline="always")
def expand_children(first_child, parent, car, model, nodes, scratch):
    """Compute the A children ``first_child .. first_child + A − 1`` of node ``parent`` (−1: the
    root, the car's pose) into ``nodes`` (:class:`NodeArrays`), unless their stamp says they are
    there already in this generation; mark them with it. eq. (1) and the route progress by the
    traffic core's single-car step (:func:`roundabout_env.core.advance_car`), the own features
    (φ2, φ3, φ5, φ6), the position-and-heading features evaluated once per distinct heading
    (``model.twins``). car a :class:`CarProblem`, model a :class:`SearchModel`, ``scratch``
    float64 (A, 3). Both the exhaustive search and the branch and bound
    (:mod:`agents.drivers.branch_and_bound`) build their nodes here."""
    generation, stamp = nodes.generation[0], nodes.stamp
    poses, route_index, own = nodes.poses, nodes.route_index, nodes.own
    route, exit_arm, entry_arm = car.route, car.exit_arm, car.entry_arm
    controls, twins, table = model.controls, model.twins, model.table
    terminal = model.terminal
    leaves = model.has_terminal and first_child >= model.offsets[model.horizon - 1]
    dt, v_max, zones, weights = model.dt, model.v_max, model.zones, model.weights
    root = (car.pose[0], car.pose[1], car.pose[2], car.pose[3], car.route_index)
    if parent >= 0:
        root = (poses[parent, 0], poses[parent, 1], poses[parent, 2], poses[parent, 3], route_index[parent])
    px, py, ph, pv, pk = root  # the parent's (x, y, θ, v, route index)
    done = stamp[first_child] == generation
    for action in range(0 if done else controls.shape[0]):
        node = first_child + action
        x, y, h, v, k = advance_car(
            px, py, ph, pv, controls[action, 0], controls[action, 1], route, pk, dt, v_max
        )
        poses[node, 0] = x
        poses[node, 1] = y
        poses[node, 2] = h
        poses[node, 3] = v
        route_index[node] = k
        twin = twins[action]
        if twin == action:
            scratch[action, 0], scratch[action, 1], scratch[action, 2], _ = own_features(
                x, y, h, v, route, k, exit_arm, table, zones
            )
        else:
            scratch[action, 0] = scratch[twin, 0]
            scratch[action, 1] = scratch[twin, 1]
            scratch[action, 2] = scratch[twin, 2]
        own[node] = own_reward(scratch[action, 0], scratch[action, 1], scratch[action, 2], v, weights)
        if leaves:  # λ^(n−1)·(R + λ·V) is the leaf's stage reward plus its terminal term λ^n·V
            own[node] += model.discount * terminal_value(terminal, entry_arm, exit_arm, x, y, h, v)
        stamp[node] = generation


def expand_tree(model: SearchModel, car: CarProblem) -> tuple[np.ndarray, np.ndarray]:
    """Every node of one car's search tree (model a :class:`SearchModel`, car a :class:`CarProblem`).

    Returns ``poses`` float64 (M, 4) and ``own`` float64 (M,): the pose reached and the own part
    of its stage reward, for the M = Σ_{d=1..n} A^d nodes in depth-major order.
    """
    nodes = node_arrays(model.controls.shape[0], model.horizon)
    expand_all(model, car, nodes)
    return nodes.poses, nodes.own


@njit(cache=True)
def expand_all(model, car, nodes):
    """Compute every node of the car's tree into ``nodes``, depth by depth (:func:`expand_tree`)."""
    n_actions = model.controls.shape[0]
    scratch = np.empty((n_actions, 3))
    offsets = model.offsets
    for depth in range(model.horizon):
        for parent in range(offsets[depth] - offsets[depth - 1] if depth else 1):
            parent_node = offsets[depth - 1] + parent if depth else -1
            expand_children(offsets[depth] + parent * n_actions, parent_node, car, model, nodes, scratch)


@njit(cache=True)
def pair_reward_against(x, y, heading, others, others_present, depth, zones, weights):
    """w1·φ1 + w4·φ4 of a car at (x, y, heading) after step depth + 1 against several other cars
    at once, as the traffic core scores it (:func:`roundabout_env.core.transition`): φ1 = −1 if
    its c-zone overlaps that of *any* present other car, φ4 likewise for the s-zones.

    others float64 (M, n, ≥3): each other car's predicted (x, y, θ) after steps 1..n;
    others_present bool (M,): which rows count. With one present row this is
    ``pair_reward(*pair_features(...))`` to the last bit (the features are exactly 0 or −1).
    A car whose centre is further than twice the larger zone's half-diagonal (with a 1e-6
    relative margin) from this one's cannot overlap either zone, so its boxes are not tested."""
    collision = 0.0
    safety = 0.0
    diagonal = max(zones[0] * zones[0] + zones[1] * zones[1], zones[2] * zones[2] + zones[3] * zones[3])
    reach = 4.0 * diagonal * (1.0 + 1e-6)
    for m in range(others.shape[0]):
        if others_present[m]:
            dx = others[m, depth, 0] - x
            dy = others[m, depth, 1] - y
            if dx * dx + dy * dy > reach:
                continue
            c, s = pair_features(
                x, y, heading, others[m, depth, 0], others[m, depth, 1], others[m, depth, 2], zones
            )
            collision = min(collision, c)
            safety = min(safety, s)
    return pair_reward(collision, safety, weights)


@njit(cache=True)
def single_other(other_trajectory, other_present, horizon):
    """The one other car of the two-car signatures as the several-car arrays: (others float64
    (1, n, 3), others_present bool (1,)) for other_trajectory (n, ≥3)."""
    others = np.zeros((1, horizon, 3))
    present = np.zeros(1, dtype=np.bool_)
    present[0] = other_present
    if other_present:
        for depth in range(horizon):
            for c in range(3):
                others[0, depth, c] = other_trajectory[depth, c]
    return others, present


@njit(cache=True)
def path_values_against(model, poses, own, others, others_present):
    """Cumulative reward Σ_{j<d} λ^j R(X(t+j+1)) of the path to every node of a tree from
    :func:`expand_tree`, with the pair features against several other cars whose trajectories
    are fixed (:func:`pair_reward_against`: others (M, n, ≥3), others_present (M,)). float64
    (N,), depth-major like the tree."""
    n_actions = model.controls.shape[0]
    powers, zones, weights = model.powers, model.zones, model.weights
    path_value = np.empty(poses.shape[0])
    any_present = False
    for m in range(others.shape[0]):
        any_present = any_present or others_present[m]
    start = 0
    width = 1
    for depth in range(model.horizon):
        weight = powers[depth]
        for node in range(start, start + width * n_actions):
            reward = own[node]
            if any_present:
                reward += pair_reward_against(
                    poses[node, 0],
                    poses[node, 1],
                    poses[node, 2],
                    others,
                    others_present,
                    depth,
                    zones,
                    weights,
                )
            if depth == 0:
                path_value[node] = weight * reward
            else:
                parent = start - width + (node - start) // n_actions
                path_value[node] = path_value[parent] + weight * reward
        start += width * n_actions
        width *= n_actions
    return path_value


@njit(cache=True)
def path_values(model, poses, own, other_trajectory, other_present):
    """:func:`path_values_against` with one other car: its trajectory other_trajectory (n, ≥3) of
    predicted (x, y, θ) after steps 1..n (ignored when ``other_present`` is False)."""
    others, present = single_other(other_trajectory, other_present, model.horizon)
    return path_values_against(model, poses, own, others, present)


@njit(cache=True)
def best_leaf(path_value, n_actions, horizon):
    """(leaf index in 0..A^n−1, its cumulative reward): the best leaf of path values from
    :func:`path_values_against`, the smallest index on ties."""
    width = n_actions**horizon
    leaf_start = path_value.shape[0] - width
    best = 0
    best_value = path_value[leaf_start]
    for leaf in range(1, width):
        if path_value[leaf_start + leaf] > best_value:
            best_value = path_value[leaf_start + leaf]
            best = leaf
    return best, best_value


@njit(cache=True)
def best_per_first_action(path_value, n_actions, horizon):
    """The best cumulative reward below each first action, float64 (n_actions,), of path values
    from :func:`path_values_against`, so that its argmax (first on ties) is :func:`best_leaf`'s
    first action."""
    width = n_actions**horizon
    leaf_start = path_value.shape[0] - width
    per_first = width // n_actions
    values = np.empty(n_actions)
    for first in range(n_actions):
        best = path_value[leaf_start + first * per_first]
        for leaf in range(first * per_first + 1, (first + 1) * per_first):
            best = max(best, path_value[leaf_start + leaf])
        values[first] = best
    return values


@njit(cache=True)
def best_response(model, poses, own, other_trajectory, other_present):
    """The best leaf of a tree from :func:`expand_tree` against the other car's trajectory
    (see :func:`path_values`). Returns (leaf index in 0..A^n−1, its cumulative reward)."""
    path_value = path_values(model, poses, own, other_trajectory, other_present)
    return best_leaf(path_value, model.controls.shape[0], model.horizon)


@njit(cache=True)
def first_action_values(model, poses, own, other_trajectory, other_present):
    """The best cumulative reward below each first action, (n_actions,), from
    :func:`path_values`, so that its argmax (first on ties) is :func:`best_response`'s first action."""
    path_value = path_values(model, poses, own, other_trajectory, other_present)
    return best_per_first_action(path_value, model.controls.shape[0], model.horizon)


def leaf_sequence(leaf: int, n_actions: int, horizon: int) -> tuple[int, ...]:
    """The action sequence (first action first) of a leaf index."""
    digits = []
    for _ in range(horizon):
        leaf, action = divmod(leaf, n_actions)
        digits.append(action)
    return tuple(reversed(digits))


def sequence_trajectory(
    poses: np.ndarray, offsets: np.ndarray, leaf: int, n_actions: int, horizon: int
) -> np.ndarray:
    """Poses (n, 4) along a leaf's path in a tree: the car's predicted states after steps 1..n."""
    nodes = [offsets[d] + leaf // n_actions ** (horizon - 1 - d) for d in range(horizon)]
    return poses[nodes]

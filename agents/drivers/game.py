"""The level-k game of one encounter among N cars, compiled: the decisions of the level-k, mixed
and adaptive drivers, written once for one copy and looped in parallel over B copies.

Definitions as in :mod:`agents.drivers.level_k` (level-0 holds every other car still; level-k
best-responds to the level-(k−1) sequences of all other cars on the road, computed with the roles
switched) and :mod:`agents.drivers.adaptive` (one belief P2 per (car, other car), updated from the
other car's applied action at its critical states). The traffic of a copy is read from the arrays
of :class:`roundabout_env.vector_env.VectorTraffic` (poses, routes, route indices, exit arms,
active flags, last actions), the searches are :func:`agents.drivers.branch_and_bound.search_against`
and :func:`~agents.drivers.branch_and_bound.path_poses` on the node trees of the thread slot.

Within one decision of one copy every (car, level) sequence is computed at most once and shared by
every car of that copy deciding at that step (:class:`Memo`): a level-k decision among N cars costs
at most k·N + 1 searches, an adaptive one 3N.
"""

from __future__ import annotations

import itertools
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numba
import numpy as np
from numba import njit

from agents.drivers.branch_and_bound import path_poses, search_against
from agents.drivers.tree_search import (
    CarProblem,
    NodeArrays,
    best_leaf,
    best_per_first_action,
    expand_all,
    node_arrays,
    path_values_against,
    search_model,
)
from agents.policy import check_bind
from roundabout_env import RoundaboutConfig
from roundabout_env.model import shared_model
from roundabout_env.vector_env import VectorTraffic

#: The kinds of :func:`decide_copy`: the level-k action, the adaptive action, the level-k
#: driver's best value below each first action (for the quantal driver; no action), the
#: cautious level-k action (:func:`cautious_action`; continuous traffic's variant, not the paper's).
LEVEL_K, ADAPTIVE, LEVEL_K_VALUES, LEVEL_K_CAUTIOUS = 0, 1, 2, 3
#: The deepest level the adaptive controller needs (type-2 = level-2 of the others).
ADAPTIVE_LEVELS = 2


class Memo(NamedTuple):
    """One copy's decision memo, in a thread slot: leaves int64 (N, L) (−1: not computed) and
    paths float64 (N, L, n, 4) (valid where ``paths_done``) of each (car, level) sequence;
    others float64 (N, n, 4) and present bool (N,), the rows a search is given; need bool (L, N),
    which (level, car) a level-k leaf needs; centres float64 (N, n, 2) and radii float64 (N, n),
    the discs every position of each car after steps 1..n lies in (:func:`reach_discs`)."""

    leaves: np.ndarray
    paths: np.ndarray
    paths_done: np.ndarray
    others: np.ndarray
    present: np.ndarray
    need: np.ndarray
    centres: np.ndarray
    radii: np.ndarray


class Copy(NamedTuple):
    """One copy's decision: the search model, the copies' traffic, the copy index, the slot's node
    trees (:class:`~agents.drivers.tree_search.NodeArrays` with a leading car axis) and its memo."""

    model: object
    traffic: object
    b: int
    trees: NodeArrays
    memo: Memo
    exhaustive: bool
    prune: bool


class AdaptiveState(NamedTuple):
    """The adaptive drivers' state of B copies of N cars: beliefs float64 (B, N, N), P2 of each
    (car, other car) after the car's last decision; decided bool (B, N), whether the car decided
    since its copy's reset; pending int64 (B, N, N, 2), the (type-1, type-2) first actions of the
    other car at the car's last decision if they differed (a critical state), else −1; critical
    bool (B, N, N), whether the state of the car's last decision was critical for each other car;
    beta, prior (the belief step size and P2(0))."""

    beliefs: np.ndarray
    decided: np.ndarray
    pending: np.ndarray
    critical: np.ndarray
    beta: float
    prior: float


def new_memo(n_cars: int, levels: int, horizon: int, slots: int) -> Memo:
    """The memos of ``slots`` thread slots (a leading slot axis on every array) for decisions of
    up to level ``levels − 1`` among ``n_cars`` cars."""
    return Memo(
        np.full((slots, n_cars, levels), -1, dtype=np.int64),
        np.empty((slots, n_cars, levels, horizon, 4)),
        np.zeros((slots, n_cars, levels), dtype=np.bool_),
        np.zeros((slots, n_cars, horizon, 4)),
        np.zeros((slots, n_cars), dtype=np.bool_),
        np.zeros((slots, levels, n_cars), dtype=np.bool_),
        np.zeros((slots, n_cars, horizon, 2)),
        np.zeros((slots, n_cars, horizon)),
    )


def new_adaptive_state(num_envs: int, n_cars: int, beta: float, prior: float) -> AdaptiveState:
    """The adaptive state of ``num_envs`` copies before any decision."""
    return AdaptiveState(
        np.full((num_envs, n_cars, n_cars), prior),
        np.zeros((num_envs, n_cars), dtype=np.bool_),
        np.full((num_envs, n_cars, n_cars, 2), -1, dtype=np.int64),
        np.zeros((num_envs, n_cars, n_cars), dtype=np.bool_),
        float(beta),
        float(prior),
    )


@njit(cache=True)
def start_copy(model, traffic, b, trees, memo, exhaustive, prune):
    """A :class:`Copy` for a new traffic state of copy b: every car's tree starts a new generation,
    the memo is cleared and the cars' reach discs computed; ``exhaustive`` searches every node
    (the reference search); ``prune`` leaves out of a search the cars that cannot interact
    (:func:`interacts`)."""
    for car in range(trees.generation.shape[0]):
        trees.generation[car, 0] += 1
    memo.leaves[:] = -1
    memo.paths_done[:] = False
    for car in range(traffic.poses.shape[1]):
        reach_discs(traffic.poses[b, car], model, memo.centres[car], memo.radii[car])
    return Copy(model, traffic, b, trees, memo, exhaustive, prune)


#: Slack [m] of :func:`interacts` beyond the zones' reach, far above the rounding of a few dozen
#: floating-point additions of positions below 100 m, far below any distance a step drives.
REACH_MARGIN = 1e-6


@njit(cache=True)
def reach_discs(pose, model, centres, radii):
    """Fill centres (n, 2) and radii (n,) [m]: after step d + 1 the car at ``pose`` (x, y, θ, v)
    is within radii[d] of centres[d], whatever its actions. eq. (1) moves with the old speed and
    heading, so X(t+1) is fixed; each later step adds at most the speed bound times dt, the speed
    after m steps being at most min(v + m·max(a_max, 0)·dt, v_max)."""
    x, y, heading, speed = pose[0], pose[1], pose[2], pose[3]
    dt = model.dt
    centre_x = x + speed * np.cos(heading) * dt
    centre_y = y + speed * np.sin(heading) * dt
    radius = 0.0
    for depth in range(model.horizon):
        centres[depth, 0] = centre_x
        centres[depth, 1] = centre_y
        radii[depth] = radius
        speed = min(speed + max(model.a_max, 0.0) * dt, model.v_max)
        radius += speed * dt


@njit(cache=True)
def interacts(copy, car, other, moving):
    """Whether ``other`` can change ``car``'s reward over the horizon (always True without
    ``copy.prune``). Cars couple only through φ1 and φ4, and
    :func:`agents.drivers.tree_search.pair_reward_against` scores no pair whose centres are
    further apart than twice the larger zone's half-diagonal; so when at every step car's reach
    disc and other's (``moving``: its reach disc, else its current position, as a car held still
    is predicted) are further apart than that, leaving other out of car's search changes no value
    and no leaf, to the last bit."""
    if not copy.prune:
        return True
    memo, zones = copy.memo, copy.model.zones
    diagonal = max(zones[0] * zones[0] + zones[1] * zones[1], zones[2] * zones[2] + zones[3] * zones[3])
    reach = 2.0 * np.sqrt(diagonal) * (1.0 + 1e-6) + REACH_MARGIN
    still = copy.traffic.poses[copy.b, other]
    for depth in range(copy.model.horizon):
        if moving:
            ox, oy, o_radius = (
                memo.centres[other, depth, 0],
                memo.centres[other, depth, 1],
                memo.radii[other, depth],
            )
        else:
            ox, oy, o_radius = still[0], still[1], 0.0
        gap = np.hypot(memo.centres[car, depth, 0] - ox, memo.centres[car, depth, 1] - oy)
        if gap - memo.radii[car, depth] - o_radius <= reach:
            return True
    return False


@njit(cache=True)
def car_problem(copy, car):
    """Car's :class:`~agents.drivers.tree_search.CarProblem` in the copy (its route up to its length)."""
    t = copy.traffic
    b = copy.b
    return CarProblem(
        t.poses[b, car],
        t.routes[b, car, : t.route_length[b, car]],
        t.route_index[b, car],
        t.exit_arm[b, car],
        t.entry_arm[b, car],
    )


@njit(cache=True)
def car_tree(copy, car):
    """Car's node tree in the copy's slot."""
    trees = copy.trees
    return NodeArrays(
        trees.poses[car],
        trees.route_index[car],
        trees.own[car],
        trees.stamp[car],
        trees.rest_bound[car],
        trees.rest_stamp[car],
        trees.generation[car],
    )


@njit(cache=True)
def best_response(copy, car, per_first_action):
    """(leaves (A,), values (A,)) of car's search against the rows in ``copy.memo.others`` that
    ``copy.memo.present`` marks: :func:`agents.drivers.branch_and_bound.search_against`, or with
    ``copy.exhaustive`` the whole tree (:func:`agents.drivers.tree_search.expand_all`,
    :func:`~agents.drivers.tree_search.path_values_against`; the same leaves and values; per first
    action only the values, the leaves −1)."""
    memo = copy.memo
    problem, tree = car_problem(copy, car), car_tree(copy, car)
    if not copy.exhaustive:
        return search_against(copy.model, problem, tree, memo.others, memo.present, per_first_action)
    expand_all(copy.model, problem, tree)
    values = path_values_against(copy.model, tree.poses, tree.own, memo.others, memo.present)
    n_actions, horizon = copy.model.controls.shape[0], copy.model.horizon
    leaves = np.full(n_actions, -1, dtype=np.int64)
    if per_first_action:
        return leaves, best_per_first_action(values, n_actions, horizon)
    best = np.full(n_actions, -np.inf)
    leaves[0], best[0] = best_leaf(values, n_actions, horizon)
    return leaves, best


@njit(cache=True)
def level_path(copy, car, level):
    """Poses (n, 4) of car's level-``level`` sequence (memoised; the leaf must be known)."""
    memo = copy.memo
    if not memo.paths_done[car, level]:
        memo.paths[car, level] = path_poses(
            memo.leaves[car, level], copy.model, car_problem(copy, car), car_tree(copy, car)
        )
        memo.paths_done[car, level] = True
    return memo.paths[car, level]


@njit(cache=True)
def set_predictions(copy, car, level):
    """Fill the memo's others/present with what car's level-``level`` driver best-responds to:
    every other car on the road held still (level 0) or on its level-(level−1) sequence."""
    memo = copy.memo
    active = copy.traffic.active[copy.b]
    for j in range(active.shape[0]):
        memo.present[j] = active[j] and j != car and interacts(copy, car, j, level > 0)
        if not memo.present[j]:
            continue
        if level == 0:
            for depth in range(copy.model.horizon):
                memo.others[j, depth] = copy.traffic.poses[copy.b, j]
        else:
            memo.others[j] = level_path(copy, j, level - 1)


@njit(cache=True)
def level_leaf(copy, car, k):
    """The leaf of car's level-k sequence (memoised with every (car, level) below it it needs),
    computed bottom-up: level j of a car needs level j − 1 of every other car on the road."""
    memo = copy.memo
    if memo.leaves[car, k] >= 0:
        return memo.leaves[car, k]
    active = copy.traffic.active[copy.b]
    n_cars = active.shape[0]
    need = memo.need
    need[:] = False
    need[k, car] = True
    for level in range(k, 0, -1):
        for i in range(n_cars):
            if need[level, i] and memo.leaves[i, level] < 0:
                for j in range(n_cars):
                    if active[j] and j != i and interacts(copy, i, j, True):
                        need[level - 1, j] = True
    for level in range(k + 1):
        for i in range(n_cars):
            if need[level, i] and memo.leaves[i, level] < 0:
                set_predictions(copy, i, level)
                memo.leaves[i, level] = best_response(copy, i, False)[0][0]
    return memo.leaves[car, k]


@njit(cache=True)
def level_values(copy, car, k):
    """float64 (A,): the best cumulative reward below each first action of car's level-k best
    response, against exactly the level-k driver's prediction (every other car on the road held
    still for k = 0, on its level-(k−1) sequence for k ≥ 1)."""
    if k > 0:
        active = copy.traffic.active[copy.b]
        for j in range(active.shape[0]):
            if active[j] and j != car and interacts(copy, car, j, True):
                level_leaf(copy, j, k - 1)
    set_predictions(copy, car, k)
    return best_response(copy, car, True)[1]


@njit(cache=True)
def cautious_action(copy, car, k):
    """The first action of a cautious level-k car (not the paper's driver): for each first action
    the worse of its best cumulative rewards against the two predictions of the other cars, on
    their level-(k−1) sequences (the level-k prediction) and on their level-k sequences (the
    others reasoning as deep as itself: two level-2 cars that each take the other for level-1
    both go), and the first action whose worse value is highest (the lowest on a tie)."""
    values = np.minimum(level_values(copy, car, k), level_values(copy, car, k + 1))
    return np.argmax(values)


@njit(cache=True)
def first_action(copy, leaf):
    """The first action of a leaf's sequence."""
    n_actions = copy.model.controls.shape[0]
    return leaf // n_actions ** (copy.model.horizon - 1)


@njit(cache=True)
def type_evidence(applied, type1_action, type2_action, controls):
    """1 or 2: the driver type whose predicted action is nearest to the applied one in (a, ω)
    [T-ITS: argmin (a − a_k)² + (ω − ω_k)²]; 0 on an exact tie. controls (A, 2) of (a, ω)."""
    d1 = (controls[applied, 0] - controls[type1_action, 0]) ** 2 + (
        controls[applied, 1] - controls[type1_action, 1]
    ) ** 2
    d2 = (controls[applied, 0] - controls[type2_action, 0]) ** 2 + (
        controls[applied, 1] - controls[type2_action, 1]
    ) ** 2
    if d1 == d2:
        return 0
    return 1 if d1 < d2 else 2


@njit(cache=True)
def updated_belief(p2, eta, beta):
    """The paper's belief update P2 ← (1 − β)·P2 + β·1{η = 2} for an observed type η (1 or 2)."""
    return (1.0 - beta) * p2 + beta * (1.0 if eta == 2 else 0.0)


@njit(cache=True)
def _observed_types(copy, car, state):
    """The belief update of car's adaptive driver: P2 of every other car from its applied action
    at car's last decision, if that state was critical for it (the prior before the first)."""
    b = copy.b
    for j in range(state.beliefs.shape[2]):
        if not state.decided[b, car]:
            state.beliefs[b, car, j] = state.prior
            continue
        applied = copy.traffic.last_action[b, j]
        if state.pending[b, car, j, 0] >= 0 and applied >= 0:
            eta = type_evidence(
                applied, state.pending[b, car, j, 0], state.pending[b, car, j, 1], copy.model.controls
            )
            if eta != 0:
                state.beliefs[b, car, j] = updated_belief(state.beliefs[b, car, j], eta, state.beta)
    state.decided[b, car] = True


@njit(cache=True)
def adaptive_action(copy, car, state):
    """One decision of car's adaptive driver (:class:`agents.drivers.adaptive.AdaptivePolicy`):
    the belief update, then the best response to every other car on the road following its
    type-2 sequence if P2 ≥ 0.5, else its type-1 sequence; records which other cars' states are
    critical and their pending first actions."""
    b = copy.b
    _observed_types(copy, car, state)
    active = copy.traffic.active[b]
    n_cars = active.shape[0]
    predicted = np.full(n_cars, -1, dtype=np.int64)
    for j in range(n_cars):
        state.pending[b, car, j] = -1
        state.critical[b, car, j] = False
        if j == car or not active[j]:
            continue
        type1_first = first_action(copy, level_leaf(copy, j, 1))
        type2_first = first_action(copy, level_leaf(copy, j, 2))
        if type1_first != type2_first:
            state.critical[b, car, j] = True
            state.pending[b, car, j, 0] = type1_first
            state.pending[b, car, j, 1] = type2_first
        predicted[j] = 2 if state.beliefs[b, car, j] >= 0.5 else 1
    memo = copy.memo
    for j in range(n_cars):
        memo.present[j] = predicted[j] > 0 and interacts(copy, car, j, True)
        if memo.present[j]:
            memo.others[j] = level_path(copy, j, predicted[j])
    return first_action(copy, best_response(copy, car, False)[0][0])


#: What the drivers of :func:`decide_copy` are: kind LEVEL_K (car k of copy b drives at level
#: ``levels[b, k]``, int64 (B, N)), LEVEL_K_CAUTIOUS (likewise, :func:`cautious_action`),
#: LEVEL_K_VALUES (the values of :func:`level_values` at that level into ``values[b, k]``,
#: float64 (B, N, A); no action) or ADAPTIVE (with the fields of an :class:`AdaptiveState`,
#: updated by every decision); ``threads`` slots of the pools take part (each Python thread of
#: :meth:`PlannerDriver.act` decides in its own slot); ``exhaustive`` searches every node;
#: ``prune`` leaves the cars that cannot interact out of each search (:func:`interacts`).
Plan = NamedTuple(
    "Plan",
    [
        ("kind", int),
        ("threads", int),
        ("exhaustive", bool),
        ("prune", bool),
        ("levels", np.ndarray),
        ("values", np.ndarray),
    ]
    + list(AdaptiveState.__annotations__.items()),
)


def make_plan(driver: PlannerDriver) -> Plan:
    """The :class:`Plan` of a planner driver: level-k drivers at ``driver._levels`` (their values
    into ``driver._values``) or adaptive ones with ``driver._adaptive``."""
    return Plan(
        driver.kind,
        driver.threads,
        driver.exhaustive,
        driver.prune,
        driver._levels,
        driver._values,
        *driver._adaptive,
    )


#: The work arrays of T thread slots, flat: the fields of the node trees
#: (:class:`~agents.drivers.tree_search.NodeArrays` with leading (T, N) axes), then those of the
#: decision memos (:class:`Memo` with a leading T axis).
Pools = NamedTuple("Pools", [(field, np.ndarray) for field in NodeArrays._fields + Memo._fields])


def make_pools(trees: NodeArrays, memos: Memo) -> Pools:
    """:class:`Pools` of the slots' trees and memos."""
    return Pools(*trees, *memos)


@njit(cache=True)
def _slot_work(pools, slot):
    """(trees, memo) of a thread slot: its cars' node trees and its decision memo."""
    trees = NodeArrays(
        pools.poses[slot],
        pools.route_index[slot],
        pools.own[slot],
        pools.stamp[slot],
        pools.rest_bound[slot],
        pools.rest_stamp[slot],
        pools.generation[slot],
    )
    memo = Memo(
        pools.leaves[slot],
        pools.paths[slot],
        pools.paths_done[slot],
        pools.others[slot],
        pools.present[slot],
        pools.need[slot],
        pools.centres[slot],
        pools.radii[slot],
    )
    return trees, memo


@njit(cache=True, nogil=True)
def decide_copy(b, slot, mask, plan, model, traffic, pools, out):
    """The decisions of copy b's cars with ``mask[b, k]`` (bool (B, N)) into ``out[b, k]`` (int64
    (B, N)), for the drivers of :class:`Plan` ``plan``, on thread slot ``slot``'s trees and memo
    (:class:`Pools`); model the :class:`~agents.drivers.tree_search.SearchModel`, traffic the
    :class:`roundabout_env.vector_env.VectorTraffic`. The decision starts a new generation of the
    slot's trees (a new traffic state), shared by the cars of the copy deciding now. Releases the
    GIL, so Python threads decide copies side by side (:meth:`PlannerDriver.act`)."""
    trees, memo = _slot_work(pools, slot)
    adaptive = AdaptiveState(plan.beliefs, plan.decided, plan.pending, plan.critical, plan.beta, plan.prior)
    copy = start_copy(model, traffic, b, trees, memo, plan.exhaustive, plan.prune)
    for car in range(mask.shape[1]):
        if not mask[b, car]:
            continue
        if plan.kind == LEVEL_K:
            out[b, car] = first_action(copy, level_leaf(copy, car, plan.levels[b, car]))
        elif plan.kind == LEVEL_K_VALUES:
            plan.values[b, car] = level_values(copy, car, plan.levels[b, car])
        elif plan.kind == LEVEL_K_CAUTIOUS:
            out[b, car] = cautious_action(copy, car, plan.levels[b, car])
        else:
            out[b, car] = adaptive_action(copy, car, adaptive)


@njit(cache=True, nogil=True)
def copy_level_labels(b, slot, value_mask, model, traffic, pools, actions, values):
    """For every car on the road of copy b and every level k < L: ``actions[b, car, k]``
    (int64 (B, N, L)) the first action of the car's level-k sequence (:func:`level_leaf`) and,
    where ``value_mask[b, car, k]`` (bool (B, N, L)), ``values[b, car, k]`` (float64 (B, N, L,
    A)) the best cumulative reward
    below each first action of that best response (:func:`level_values`), all from one decision
    memo of the copy (each (car, level) sequence searched once). The distillation labels
    (:mod:`agents.distill.labels`); releases the GIL (:func:`share_copies`)."""
    trees, memo = _slot_work(pools, slot)
    copy = start_copy(model, traffic, b, trees, memo, False, True)
    for car in range(traffic.active.shape[1]):
        if traffic.active[b, car]:
            for k in range(actions.shape[2]):
                actions[b, car, k] = first_action(copy, level_leaf(copy, car, k))
                if value_mask[b, car, k]:
                    values[b, car, k] = level_values(copy, car, k)


@njit(cache=True)
def decide_every_copy(mask, plan, model, traffic, pools, out):
    """:func:`decide_copy` for every copy with a masked car, one after another in slot 0 (one
    thread: no Python call per copy)."""
    for b in range(mask.shape[0]):
        if mask[b].any():
            decide_copy(b, 0, mask, plan, model, traffic, pools, out)


def check_threads(threads) -> int:
    """``threads`` as an int in 1 .. numba's thread count, or a ValueError naming the range."""
    limit = numba.config.NUMBA_NUM_THREADS
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or not 1 <= threads <= limit:
        raise ValueError(
            f"threads must be an integer from 1 to {limit} (numba's thread count, NUMBA_NUM_THREADS), "
            f"got {threads!r}"
        )
    return int(threads)


_POOLS: dict[tuple[int, int, int], Pools] = {}


def slot_pools(config: RoundaboutConfig, levels: int) -> Pools:
    """The process's work arrays for ``config`` (its actions, horizon and cars): one node tree per
    car (18.8 MB at n = 7, allocated untouched: only visited nodes use memory) and one memo of at
    least ``levels`` levels for each of numba's NUMBA_NUM_THREADS thread slots. Shared by every
    planner driver of the process (a decision starts a new generation of its slot's trees, so
    drivers deciding one after another never see each other's nodes); two Python threads must
    not decide at once."""
    key = (config.n_actions, config.horizon, config.n_cars)
    pools = _POOLS.get(key)
    if pools is None or pools.leaves.shape[2] < levels:
        slots = numba.config.NUMBA_NUM_THREADS
        trees = (
            node_arrays(config.n_actions, config.horizon, (slots, config.n_cars))
            if pools is None
            else NodeArrays(*pools[: len(NodeArrays._fields)])
        )
        pools = make_pools(trees, new_memo(config.n_cars, levels, config.horizon, slots))
        _POOLS[key] = pools
    return pools


class PlannerDriver:
    """What the level-k, mixed and adaptive drivers share (:class:`agents.policy.Driver`): the
    search model, the process's slot pools (:func:`slot_pools`) and the step's decisions: with
    one thread one compiled call, :func:`decide_every_copy`; with T > 1 threads, T Python threads
    (slots 0 .. T − 1) that each take the next undecided copy from a shared counter and decide it
    with :func:`decide_copy`, which releases the GIL. The scheduling is dynamic because a few
    copies in states where the bounds prune poorly take 20–65 ms against well under 1 ms for
    most: numba's ``prange`` split the copies into one fixed block per thread (also with
    ``parallel_chunksize(1)``, docs/design.md section 5), and a step waited for the slot that drew
    more of the slow ones. A copy's actions do not depend on the slot that decides it (each
    decision starts a new generation of the slot's trees and clears its memo).

    Subclasses set ``kind``, ``levels_needed`` (the deepest level + 1 a decision reads) and fill
    ``self._levels`` (int64 (B, N)) or ``self._adaptive`` (:class:`AdaptiveState`).
    """

    kind = LEVEL_K

    def __init__(self, exhaustive: bool = False, threads: int = 1):
        if not isinstance(exhaustive, bool):
            raise ValueError(f"{self.name}: exhaustive must be True or False, got {exhaustive!r}")
        self.exhaustive = exhaustive
        self.threads = check_threads(threads)
        #: leave the cars that cannot interact out of each search (exact; :func:`interacts`)
        self.prune = True
        self._executor: ThreadPoolExecutor | None = None  # the T > 1 threads, made at first use
        self._executor_threads = 0
        self.num_envs = 0

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        self.num_envs = check_bind(config, num_envs, self.name)
        self.config = config
        self._model = search_model(shared_model(config))
        self._levels = np.zeros((self.num_envs, config.n_cars), dtype=np.int64)
        #: the values of a LEVEL_K_VALUES driver (one row per (copy, car))
        self._values = np.zeros((self.num_envs, config.n_cars, config.n_actions))
        self._adaptive = new_adaptive_state(
            self.num_envs, config.n_cars, getattr(self, "beta", 0.0), getattr(self, "prior", 0.0)
        )
        self._pools = slot_pools(config, self.levels_needed())

    def set_threads(self, threads: int) -> None:
        """Decide the copies on ``threads`` threads (1 .. NUMBA_NUM_THREADS, the slots of the pools)."""
        self.threads = check_threads(threads)

    def set_pruning(self, prune: bool) -> None:
        """Leave the cars that cannot interact out of each search (True, the default) or search
        against every car on the road (False, the reference the pruning is tested against):
        the same actions and values either way."""
        if not isinstance(prune, bool):
            raise ValueError(f"{self.name}: prune must be True or False, got {prune!r}")
        self.prune = prune

    def reset_car(self, copy: int, car: int, seed) -> None:
        """A new car in row ``car`` of copy ``copy`` (continuous traffic, :mod:`roundabout_env.traffic`),
        with its policy seed: what :meth:`reset` sets for one car, the other cars' state kept. A
        level-k driver keeps no state of a car; subclasses that do override this."""
        self.check_bound()

    def levels_needed(self) -> int:
        """How many levels (0 .. L − 1) a decision reads."""
        return ADAPTIVE_LEVELS + 1

    def check_bound(self) -> None:
        if not self.num_envs:
            raise RuntimeError(f"{self.name}: used before bind(num_envs, config)")

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        self.check_bound()
        plan = make_plan(self)
        if self.threads == 1:
            decide_every_copy(mask, plan, self._model, traffic, self._pools, out)
            return
        if self._executor is None or self._executor_threads != self.threads:
            self._executor = ThreadPoolExecutor(self.threads, thread_name_prefix=self.name)
            self._executor_threads = self.threads
        share_copies(
            self._executor,
            self.threads,
            np.flatnonzero(mask.any(axis=1)).tolist(),
            lambda b, slot: decide_copy(b, slot, mask, plan, self._model, traffic, self._pools, out),
        )


def share_copies(executor: ThreadPoolExecutor, threads: int, copies: list[int], work) -> None:
    """``work(b, slot)`` for every copy b of ``copies`` on ``threads`` threads of ``executor``
    (slots 0 .. threads − 1), each thread taking the next copy not yet taken from a shared
    counter (dynamic scheduling, :class:`PlannerDriver`); ``work`` must release the GIL to run
    side by side. Returns when every copy is done; raises what a thread raised."""
    handed_out = itertools.count()  # next() on it is atomic under the GIL: a shared counter

    def run(slot: int) -> None:
        index = next(handed_out)
        while index < len(copies):
            work(copies[index], slot)
            index = next(handed_out)

    for future in [executor.submit(run, slot) for slot in range(threads)]:
        future.result()

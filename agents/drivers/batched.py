"""Opponents of the vector env that decide for all B copies in one call.

Each is a :class:`roundabout_env.vector_env.BatchedOpponent` giving exactly the actions of its
single policy (reset with the same seed, shown the same state), ties included
(tests/test_vector_env.py):

* :class:`BatchedLevelK` (``"level0"``, ``"level1"``, ``"level2"``, ``"level-k"``, and ``"mixed"``,
  whose k per copy is drawn from the copy's policy seed as :class:`~agents.drivers.level_k.MixedLevelKPolicy`
  draws it) and :class:`BatchedAdaptive` (``"adaptive"``: the belief P2 per copy, updated as
  :class:`~agents.drivers.adaptive.AdaptivePolicy` does): one compiled call,
  :func:`decide_copies`, a parallel loop (numba's threading layer, ``threads`` threads) over the
  copies, each running the level-k searches of :func:`agents.drivers.branch_and_bound.search`
  and :func:`~agents.drivers.branch_and_bound.path_poses` with node caches of its thread;
* :class:`BatchedRandom` (``"random"``): each copy's actions are the stream of
  ``numpy.random.default_rng(seed).integers(6)`` that :class:`~agents.policy.RandomPolicy` draws,
  drawn at reset (``integers(6, size=max_steps)`` is the same stream as ``max_steps`` single calls).

Two-car games only for the planners (as the single policies); the random one drives any N.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

from agents.drivers.adaptive import type_evidence, updated_belief
from agents.drivers.branch_and_bound import path_poses, search
from roundabout_env import RoundaboutConfig
from roundabout_env.vector_env import VectorTraffic

#: The kinds of :func:`decide_copies`.
LEVEL_K, ADAPTIVE = 0, 1
#: The deepest level the adaptive controller needs (type-2 = level-2 of the opponent).
_ADAPTIVE_LEVELS = 2


def check_threads(threads) -> int:
    """``threads`` as an int in 1 .. numba's thread count, or a ValueError naming the range."""
    limit = numba.config.NUMBA_NUM_THREADS
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or not 1 <= threads <= limit:
        raise ValueError(
            f"threads must be an integer from 1 to {limit} (numba's thread count, NUMBA_NUM_THREADS), "
            f"got {threads!r}"
        )
    return int(threads)


class _NodeCaches:
    """Two node caches (one per car) for each of ``threads`` slots, in the layout of
    :class:`agents.drivers.branch_and_bound.NodeCache`: poses float64 (T, 2, M, 4), route_index
    int64 (T, 2, M), own float64 (T, 2, M), stamp int64 (T, 2, M), generation int64 (T, 2),
    M = Σ_{d=1..n} A^d nodes (18.8 MB per cache at n = 7)."""

    def __init__(self, threads: int, n_actions: int, horizon: int):
        total = sum(n_actions**d for d in range(1, horizon + 1))
        self.poses = np.empty((threads, 2, total, 4))
        self.route_index = np.empty((threads, 2, total), dtype=np.int64)
        self.own = np.empty((threads, 2, total))
        self.stamp = np.zeros((threads, 2, total), dtype=np.int64)
        self.generation = np.ones((threads, 2), dtype=np.int64)


@njit(cache=True)
def _best_leaf(b, car, trajectory, present, traffic_arrays, model_arrays, cache, slot):
    """The leaf of car's best response in copy b against ``trajectory`` (n, 4) (ignored when not
    ``present``): :meth:`agents.drivers.level_k.GameSnapshot.best_response`."""
    poses, route_index, routes, route_length, exit_arm = traffic_arrays
    controls, dt, v_max, horizon, table, zones, weights, discount = model_arrays
    cache_poses, cache_index, cache_own, cache_stamp, generation = cache
    leaves, _ = search(
        poses[b, car],
        routes[b, car, : route_length[b, car]],
        route_index[b, car],
        exit_arm[b, car],
        controls,
        dt,
        v_max,
        horizon,
        table,
        zones,
        weights,
        discount,
        trajectory,
        present,
        False,
        cache_poses[slot, car],
        cache_index[slot, car],
        cache_own[slot, car],
        cache_stamp[slot, car],
        generation[slot, car],
    )
    return leaves[0]


@njit(cache=True)
def _trajectory(b, car, leaf, traffic_arrays, model_arrays, cache, slot):
    """Poses (n, 4) of car in copy b along a leaf's sequence (:meth:`GameSnapshot.trajectory`)."""
    poses, route_index, routes, route_length, exit_arm = traffic_arrays
    controls, dt, v_max, horizon, table, zones, weights, _ = model_arrays
    cache_poses, cache_index, cache_own, cache_stamp, generation = cache
    return path_poses(
        leaf,
        poses[b, car],
        routes[b, car, : route_length[b, car]],
        route_index[b, car],
        exit_arm[b, car],
        controls,
        dt,
        v_max,
        horizon,
        table,
        zones,
        weights,
        cache_poses[slot, car],
        cache_index[slot, car],
        cache_own[slot, car],
        cache_stamp[slot, car],
        generation[slot, car],
    )


@njit(cache=True)
def _level_leaf(b, car, k, memo, active, traffic_arrays, model_arrays, cache, slot):
    """The leaf of car's level-k sequence in copy b, memoised in ``memo`` int64 (2, levels)
    (−1: not computed): :meth:`GameSnapshot.level_leaf` without recursion (level j of one car
    needs level j − 1 of the other)."""
    other = 1 - car
    horizon = model_arrays[3]
    dummy = np.zeros((horizon, 4))
    if not active[b, other]:
        if memo[car, k] < 0:
            memo[car, k] = _best_leaf(b, car, dummy, False, traffic_arrays, model_arrays, cache, slot)
        return memo[car, k]
    for level in range(k + 1):
        player = car if (k - level) % 2 == 0 else other
        if memo[player, level] >= 0:
            continue
        opponent = 1 - player
        if level == 0:
            trajectory = np.empty((horizon, 4))
            for j in range(horizon):
                trajectory[j] = traffic_arrays[0][b, opponent]
        else:
            trajectory = _trajectory(
                b, opponent, memo[opponent, level - 1], traffic_arrays, model_arrays, cache, slot
            )
        memo[player, level] = _best_leaf(
            b, player, trajectory, True, traffic_arrays, model_arrays, cache, slot
        )
    return memo[car, k]


@njit(cache=True)
def _adaptive_action(
    b,
    car,
    memo,
    active,
    last_action,
    beliefs,
    pending,
    beta,
    prior,
    traffic_arrays,
    model_arrays,
    cache,
    slot,
):
    """One decision of :class:`agents.drivers.adaptive.AdaptivePolicy` for car in copy b: the
    belief update from the other car's last applied action, then the best response to the
    predicted type. beliefs float64 (B, 2) = (P2, decided before: 0/1); pending int64 (B, 2) =
    the (type-1, type-2) first actions at the last critical state, or (−1, −1)."""
    controls = model_arrays[0]
    horizon = model_arrays[3]
    n_actions = controls.shape[0]
    other = 1 - car
    if beliefs[b, 1] > 0.0:
        p2 = beliefs[b, 0]
        applied = last_action[b, other]
        if pending[b, 0] >= 0 and applied >= 0:
            eta = type_evidence(applied, pending[b, 0], pending[b, 1], controls)
            if eta != 0:
                p2 = updated_belief(p2, eta, beta)
    else:
        p2 = prior
    beliefs[b, 0] = p2
    beliefs[b, 1] = 1.0
    scale = n_actions ** (horizon - 1)
    if not active[b, other]:
        pending[b, 0] = -1
        pending[b, 1] = -1
        return _level_leaf(b, car, 0, memo, active, traffic_arrays, model_arrays, cache, slot) // scale
    type1 = _level_leaf(b, other, 1, memo, active, traffic_arrays, model_arrays, cache, slot)
    type2 = _level_leaf(b, other, 2, memo, active, traffic_arrays, model_arrays, cache, slot)
    if type1 // scale != type2 // scale:
        pending[b, 0] = type1 // scale
        pending[b, 1] = type2 // scale
    else:
        pending[b, 0] = -1
        pending[b, 1] = -1
    predicted = type2 if p2 >= 0.5 else type1
    trajectory = _trajectory(b, other, predicted, traffic_arrays, model_arrays, cache, slot)
    leaf = _best_leaf(b, car, trajectory, True, traffic_arrays, model_arrays, cache, slot)
    return leaf // scale


@njit(cache=True, parallel=True)
def decide_copies(
    kind,
    mask,
    levels,
    traffic_arrays,
    active,
    last_action,
    model_arrays,
    cache,
    beliefs,
    pending,
    beta,
    prior,
    out,
):
    """The action of car_1 of every copy b with ``mask[b, 1]`` into ``out[b, 1]``.

    kind: LEVEL_K (level ``levels[b]`` in copy b) or ADAPTIVE (with beliefs, pending, beta,
    prior as in :func:`_adaptive_action`); traffic_arrays = (poses (B, 2, 4), route_index (B, 2),
    routes (B, 2, K, 6), route_length (B, 2), exit_arm (B, 2)) of :class:`VectorTraffic`, active
    bool (B, 2), last_action int64 (B, 2); model_arrays = (controls (A, 2), dt [s], v_max [m/s],
    horizon n, road table, zones (4,), weights (6,), discount λ); cache the arrays of
    :class:`_NodeCaches` (T slots). The copies are split over the T slots (copy b in slot b mod T),
    run in parallel; each decision advances its slot's generations (a new traffic state).

    The split is static: a few copies in states where the bounds prune poorly take 20–65 ms
    against well under 1 ms for most, and a step waits for the slot that drew more of them, so two
    threads step about 1.2–1.4× as fast as one (two processes of one thread each: 2×). A
    ``prange`` over the copies with ``numba.parallel_chunksize(1)`` was tried for dynamic
    scheduling and balanced nothing on this machine (omp and workqueue layers: numba still split
    the range into one block per thread; docs/design.md section 5)."""
    threads = cache[4].shape[0]
    n_copies = mask.shape[0]
    car = 1
    for slot in prange(threads):
        memo = np.empty((2, _ADAPTIVE_LEVELS + 1 + levels.max()), dtype=np.int64)
        horizon = model_arrays[3]
        scale = model_arrays[0].shape[0] ** (horizon - 1)
        for b in range(slot, n_copies, threads):
            if not mask[b, car]:
                continue
            cache[4][slot, 0] += 1
            cache[4][slot, 1] += 1
            memo[:] = -1
            if kind == LEVEL_K:
                out[b, car] = (
                    _level_leaf(b, car, levels[b], memo, active, traffic_arrays, model_arrays, cache, slot)
                    // scale
                )
            else:
                out[b, car] = _adaptive_action(
                    b,
                    car,
                    memo,
                    active,
                    last_action,
                    beliefs,
                    pending,
                    beta,
                    prior,
                    traffic_arrays,
                    model_arrays,
                    cache,
                    slot,
                )


class _BatchedPlanner:
    """What the level-k and adaptive opponents share: the model arrays and the node caches."""

    kind = LEVEL_K

    def __init__(self, threads: int = 1):
        self.threads = check_threads(threads)
        self.num_envs = 0

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        if not isinstance(config, RoundaboutConfig):
            raise TypeError(
                f"{self.name}: bind needs the env's RoundaboutConfig, got {type(config).__name__}"
            )
        if config.n_cars != 2:
            raise ValueError(
                f"{self.name}: the batched level-k drivers play the two-car game, n_cars = {config.n_cars}"
            )
        from roundabout_env.model import shared_model

        model = shared_model(config)
        self.num_envs = int(num_envs)
        self._model_arrays = (
            model.controls,
            float(config.dt),
            float(config.v_max),
            int(config.horizon),
            model.table,
            model.zones,
            model.weights,
            float(config.discount),
        )
        self._caches = _NodeCaches(self.threads, config.n_actions, config.horizon)
        self._levels = np.zeros(self.num_envs, dtype=np.int64)
        self._beliefs = np.zeros((self.num_envs, 2))
        self._pending = np.full((self.num_envs, 2), -1, dtype=np.int64)

    def _check_bound(self) -> None:
        if not self.num_envs:
            raise RuntimeError(f"{self.name}: used before bind(num_envs, config)")

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        self._check_bound()
        c = self._caches
        numba.set_num_threads(self.threads)
        decide_copies(
            self.kind,
            mask,
            self._levels,
            (traffic.poses, traffic.route_index, traffic.routes, traffic.route_length, traffic.exit_arm),
            traffic.active,
            traffic.last_action,
            self._model_arrays,
            (c.poses, c.route_index, c.own, c.stamp, c.generation),
            self._beliefs,
            self._pending,
            getattr(self, "beta", 0.0),
            getattr(self, "prior", 0.0),
            out,
        )


class BatchedLevelK(_BatchedPlanner):
    """Level-k drivers of car_1 in B copies (:class:`agents.drivers.level_k.LevelKPolicy`), or
    with ``mixed=True`` the paper's test opponent (:class:`~agents.drivers.level_k.MixedLevelKPolicy`:
    k ∈ {1, 2} per copy from its policy seed).

    Args:
        k: the level (≥ 0); ignored with ``mixed``.
        mixed: draw k per copy as the mixed policy does.
        threads: numba threads of the parallel loop over the copies (1 .. NUMBA_NUM_THREADS).
    """

    def __init__(self, k: int = 1, mixed: bool = False, threads: int = 1):
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ValueError(f"batched level-k policy needs an integer k >= 0, got k={k!r}")
        if not isinstance(mixed, bool):
            raise ValueError(f"batched level-k policy: mixed must be True or False, got {mixed!r}")
        super().__init__(threads)
        self.k, self.mixed = int(k), mixed
        self.name = "mixed" if mixed else f"level{self.k}"

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        super().bind(num_envs, config)
        self._levels[:] = self.k

    def reset(self, copy: int, seeds: tuple[int, ...]) -> None:
        self._check_bound()
        if self.mixed:
            self._levels[copy] = int(np.random.default_rng(seeds[1]).integers(1, 3))

    @property
    def levels(self) -> np.ndarray:
        """The level of car_1 in each copy, int64 (B,) (a copy)."""
        return self._levels.copy()


class BatchedAdaptive(_BatchedPlanner):
    """The adaptive controller driving car_1 in B copies (:class:`agents.drivers.adaptive.AdaptivePolicy`
    with the same ``beta`` and ``prior``); ``threads`` as in :class:`BatchedLevelK`."""

    kind = ADAPTIVE
    name = "adaptive"

    def __init__(self, beta: float = 0.6, prior: float = 0.5, threads: int = 1):
        for label, value in (("beta", beta), ("prior", prior)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
                raise ValueError(
                    f"batched adaptive policy: {label} must be a number in [0, 1], got {value!r}"
                )
        super().__init__(threads)
        self.beta, self.prior = float(beta), float(prior)

    def reset(self, copy: int, seeds: tuple[int, ...]) -> None:
        self._check_bound()
        self._beliefs[copy] = 0.0
        self._pending[copy] = -1

    @property
    def beliefs(self) -> np.ndarray:
        """P2 of each copy after its last decision (the prior before the first), float64 (B,)."""
        return np.where(self._beliefs[:, 1] > 0, self._beliefs[:, 0], self.prior)


class BatchedRandom:
    """Uniformly random actions of cars 1 .. N − 1 in B copies, the streams of
    :class:`agents.policy.RandomPolicy` (one generator per car, seeded with its policy seed)."""

    name = "random"

    def __init__(self):
        self._stream: np.ndarray | None = None

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        if not isinstance(config, RoundaboutConfig):
            raise TypeError(f"random: bind needs the env's RoundaboutConfig, got {type(config).__name__}")
        self._n_actions = config.n_actions
        # a car acts at most once per step of the encounter, and an encounter has at most max_steps
        self._stream = np.zeros((num_envs, config.n_cars, config.max_steps), dtype=np.int64)

    def reset(self, copy: int, seeds: tuple[int, ...]) -> None:
        if self._stream is None:
            raise RuntimeError("random: used before bind(num_envs, config)")
        for car in range(1, len(seeds)):
            self._stream[copy, car] = np.random.default_rng(seeds[car]).integers(
                self._n_actions, size=self._stream.shape[2]
            )

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        """Car k of copy b takes the ``steps[b]``-th draw of its stream (it has acted at every
        step of the encounter so far)."""
        copies, cars = np.nonzero(mask)
        out[copies, cars] = self._stream[copies, cars, traffic.steps[copies]]


def make_batched_policy(name: str, threads: int = 1, **kwargs):
    """The batched opponent of a policy name: "random", "level0", "level1", "level2", "levelK",
    "level-k" (``k=``), "mixed", "adaptive" (``beta=``, ``prior=``); ``threads`` for the planners."""
    if name == "random":
        if kwargs:
            raise TypeError(f"batched policy 'random' takes no arguments, got {sorted(kwargs)}")
        return BatchedRandom()
    if name == "mixed":
        return BatchedLevelK(mixed=True, threads=threads, **kwargs)
    if name == "adaptive":
        return BatchedAdaptive(threads=threads, **kwargs)
    if name == "level-k":
        return BatchedLevelK(threads=threads, **kwargs)
    if name.startswith("level") and name[5:].isdigit():
        return BatchedLevelK(int(name[5:]), threads=threads, **kwargs)
    raise ValueError(
        f"no batched form of policy {name!r}; batched policies: random, level0, level1, level2, levelK, "
        "level-k, mixed, adaptive"
    )

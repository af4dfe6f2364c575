"""Opponents of the vector env that decide for all B copies in one call.

Each is a :class:`roundabout_env.vector_env.BatchedOpponent` giving exactly the actions of its
single policy (reset with the same seed, shown the same state), ties included
(tests/test_vector_env.py):

* :class:`BatchedLevelK` (``"level0"``, ``"level1"``, ``"level2"``, ``"level-k"``, and ``"mixed"``,
  whose k per copy is drawn from the copy's policy seed as :class:`~agents.drivers.level_k.MixedLevelKPolicy`
  draws it) and :class:`BatchedAdaptive` (``"adaptive"``: the belief P2 per copy, updated as
  :class:`~agents.drivers.adaptive.AdaptivePolicy` does): one compiled call,
  :func:`agents.drivers.game.decide_copies`, a parallel loop (numba's threading layer,
  ``threads`` threads) over the copies, each running the level-k game of
  :mod:`agents.drivers.game` with the node trees of its thread slot;
* :class:`BatchedRandom` (``"random"``): each copy's actions are the stream of
  ``numpy.random.default_rng(seed).integers(6)`` that :class:`~agents.policy.RandomPolicy` draws,
  drawn at reset (``integers(6, size=max_steps)`` is the same stream as ``max_steps`` single calls).

Two-car games only for the planners (as the single policies); the random one drives any N.
"""

from __future__ import annotations

import numba
import numpy as np

from agents.drivers.game import (
    ADAPTIVE,
    ADAPTIVE_LEVELS,
    LEVEL_K,
    decide_copies,
    make_plan,
    make_pools,
    new_adaptive_state,
    new_memo,
)
from agents.drivers.tree_search import node_arrays, search_model
from roundabout_env import RoundaboutConfig
from roundabout_env.vector_env import VectorTraffic


def check_threads(threads) -> int:
    """``threads`` as an int in 1 .. numba's thread count, or a ValueError naming the range."""
    limit = numba.config.NUMBA_NUM_THREADS
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or not 1 <= threads <= limit:
        raise ValueError(
            f"threads must be an integer from 1 to {limit} (numba's thread count, NUMBA_NUM_THREADS), "
            f"got {threads!r}"
        )
    return int(threads)


class _BatchedPlanner:
    """What the level-k and adaptive opponents share: the search model, the node trees of each
    thread slot (one per car, :func:`agents.drivers.tree_search.node_arrays`, 18.8 MB per tree at
    n = 7, allocated untouched) and the decision memos (:func:`agents.drivers.game.new_memo`)."""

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

        self.num_envs = int(num_envs)
        self._model = search_model(shared_model(config))
        self._levels = np.zeros((self.num_envs, config.n_cars), dtype=np.int64)
        self._adaptive = new_adaptive_state(
            self.num_envs, config.n_cars, getattr(self, "beta", 0.0), getattr(self, "prior", 0.0)
        )
        self._pools = make_pools(
            node_arrays(config.n_actions, config.horizon, (self.threads, config.n_cars)),
            new_memo(config.n_cars, self._max_level() + 1, config.horizon, self.threads),
        )

    def _max_level(self) -> int:
        """The deepest level a decision needs."""
        return ADAPTIVE_LEVELS

    def _check_bound(self) -> None:
        if not self.num_envs:
            raise RuntimeError(f"{self.name}: used before bind(num_envs, config)")

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        self._check_bound()
        numba.set_num_threads(self.threads)
        plan = make_plan(self.kind, self._levels, self._adaptive)
        decide_copies(mask, plan, self._model, traffic, self._pools, out)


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

    def _max_level(self) -> int:
        return 2 if self.mixed else self.k

    def reset(self, copy: int, seeds: tuple[int, ...]) -> None:
        self._check_bound()
        if self.mixed:
            for car, seed in enumerate(seeds):
                self._levels[copy, car] = int(np.random.default_rng(seed).integers(1, 3))

    @property
    def levels(self) -> np.ndarray:
        """The level of car_1 in each copy, int64 (B,) (a copy)."""
        return self._levels[:, 1].copy()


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
        self._adaptive.beliefs[copy] = self.prior
        self._adaptive.decided[copy] = False
        self._adaptive.pending[copy] = -1

    @property
    def beliefs(self) -> np.ndarray:
        """car_1's P2 of car_0 in each copy after its last decision (the prior before the first),
        float64 (B,)."""
        return self._adaptive.beliefs[:, 1, 0].copy()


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

"""Level-k reasoning over the exact tree search, and the level-k driver policies, for any number of cars.

Definitions (docs/design.md section 1, after the paper and its journal follow-up):

* level-0 maximises its own cumulative reward with every other car held stationary (its current
  position and heading kept over the horizon, v = 0, ω = 0);
* level-k (k ≥ 1) predicts every other car's action sequence as that car's level-(k−1) sequence,
  computed with the roles switched, and best-responds to all the trajectories they imply at once
  (their trajectories fixed during the search; φ1 = −1 if the car's c-zone overlaps that of any
  of them, φ4 likewise, as the env scores it);
* type-1 = level-1 (conservative), type-2 = level-2 (aggressive).

Cars that are not on the road (``info["active"]`` False) are left out of every prediction. With
two cars this is the paper's game, bit for bit as before the N-car drivers (tests/test_n2_fixture.py).

The drivers decide with the compiled game of :mod:`agents.drivers.game` (:class:`LevelKDriver`,
for B copies; :class:`LevelKPolicy` and :class:`MixedLevelKPolicy` are its one-copy views). A
:class:`GameSnapshot` is the same compiled game at one traffic state, for inspection and as the
reference (the distillation labels, the tests, the quantal values by hand): the state as seen in
a car's info dict, the game's memo of every (car, level) sequence, and searches against any
trajectories a caller gives on the same node trees.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agents.drivers.branch_and_bound import path_poses, search_against
from agents.drivers.game import (
    ADAPTIVE_LEVELS,
    LEVEL_K,
    LEVEL_K_CAUTIOUS,
    Copy,
    Memo,
    PlannerDriver,
    level_leaf,
    level_path,
    new_memo,
)
from agents.drivers.tree_search import (
    CarProblem,
    NodeArrays,
    best_leaf,
    best_per_first_action,
    expand_tree,
    leaf_sequence,
    node_arrays,
    path_values_against,
    search_model,
    sequence_trajectory,
)
from agents.policy import DriverPolicy, check_flag, check_info, empty_traffic, read_info
from roundabout_env import RoundaboutConfig, RoundaboutModel, agent_names


class GameSnapshot:
    """The N-car game at one traffic state, for inspection and as the reference: the compiled
    game of :mod:`agents.drivers.game` on one copy (its memo of every (car, level) sequence and
    its node trees, owned by this snapshot), plus searches against any trajectories a caller
    gives (:meth:`best_response`, :meth:`first_action_values`) on the same trees.

    Args:
        model: the shared RoundaboutModel.
        info: a car's info dict from the env (``state`` (N, 4), ``active``, ``entry_arm``, ``exit_arm``,
            ``route_index`` (N,)); N is the number of rows of ``state``.
        exhaustive: search every node (:mod:`agents.drivers.tree_search`, the reference) instead of the
            exact branch and bound (:mod:`agents.drivers.branch_and_bound`, the default). Both give the
            same leaves and bit-identical values.
    """

    def __init__(self, model: RoundaboutModel, info: dict, exhaustive: bool = False):
        cfg = model.config
        check_info(info, "GameSnapshot", cfg.n_cars)
        self.model = model
        self.exhaustive = exhaustive
        self.horizon = cfg.horizon
        self.n_actions = cfg.n_actions
        #: What every compiled search of this config takes (the dynamics, road, weights, horizon).
        self.search_model = search_model(model)
        self.offsets = self.search_model.offsets
        self.state = np.asarray(info["state"], dtype=np.float64)
        self.active = np.asarray(info["active"], dtype=bool)
        self.n_cars = len(self.state)
        self.agents = agent_names(self.n_cars)
        self._traffic = empty_traffic(cfg)
        read_info(info, self._traffic, cfg)
        #: one node tree per car (a leading car axis), shared by the game and the searches here
        self._trees = node_arrays(self.n_actions, self.horizon, (self.n_cars,))
        self._memo = self._new_memo(ADAPTIVE_LEVELS + 1)
        self._exhaustive_trees: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _new_memo(self, levels: int) -> Memo:
        return Memo(*(field[0] for field in new_memo(self.n_cars, levels, self.horizon, 1)))

    def car_problem(self, car: int) -> CarProblem:
        """Car's part of a search at this state: its pose, route, route index and exit arm."""
        t = self._traffic
        route = t.routes[0, car, : t.route_length[0, car]]
        return CarProblem(
            t.poses[0, car],
            route,
            int(t.route_index[0, car]),
            int(t.exit_arm[0, car]),
            int(t.entry_arm[0, car]),
        )

    def car_tree(self, car: int) -> NodeArrays:
        """Car's lazily filled search tree, shared by every search of this state."""
        return NodeArrays(*(field[car] for field in self._trees))

    def tree(self, car: int) -> tuple[np.ndarray, np.ndarray]:
        """(poses (N, 4), own rewards (N,)) of car's whole search tree, expanded once (exhaustive)."""
        if car not in self._exhaustive_trees:
            self._exhaustive_trees[car] = expand_tree(self.search_model, self.car_problem(car))
        return self._exhaustive_trees[car]

    def others(self, car: int) -> list[int]:
        """The other cars on the road, by index (the cars a prediction of ``car`` counts)."""
        return [j for j in range(self.n_cars) if j != car and self.active[j]]

    def other_present(self, car: int) -> bool:
        """Whether any other car is on the road."""
        return bool(self.others(car))

    def stationary_trajectory(self, car: int) -> np.ndarray:
        """Car held still over the horizon: its current pose repeated, (n, 4)."""
        return np.repeat(self.state[car][None, :], self.horizon, axis=0)

    def trajectory(self, car: int, leaf: int) -> np.ndarray:
        """Poses (n, 4) of car following the sequence of a leaf of its tree."""
        if self.exhaustive:
            return sequence_trajectory(self.tree(car)[0], self.offsets, leaf, self.n_actions, self.horizon)
        return path_poses(leaf, self.search_model, self.car_problem(car), self.car_tree(car))

    def _level(self, car: int, k: int) -> tuple[int, np.ndarray]:
        """(leaf, poses (n, 4)) of car's level-k sequence from the compiled game's memo."""
        k = check_level(k, "GameSnapshot level")
        if k >= self._memo.leaves.shape[1]:
            self._memo = self._new_memo(k + 1)  # the trees stay: only the memo is recomputed
        leaf, path = snapshot_level(
            self.search_model, self._traffic, self._trees, self._memo, self.exhaustive, car, k
        )
        return int(leaf), path

    def level_leaf(self, car: int, k: int) -> int:
        """The leaf of car's level-k sequence: its best response to :meth:`predictions` (car, k)
        (:func:`agents.drivers.game.level_leaf`, memoised)."""
        return self._level(car, k)[0]

    def level_trajectory(self, car: int, k: int) -> np.ndarray:
        """Poses (n, 4) of car's level-k sequence (memoised)."""
        return self._level(car, k)[1]

    def predictions(self, car: int, k: int) -> dict[int, np.ndarray]:
        """The other cars' trajectories that car's level-k driver best-responds to, {car index:
        (n, 4)}: every other car on the road held still for k = 0, following its level-(k−1)
        sequence for k ≥ 1; empty when car is alone."""
        if k == 0:
            return {j: self.stationary_trajectory(j) for j in self.others(car)}
        return {j: self.level_trajectory(j, k - 1) for j in self.others(car)}

    def _others_arrays(self, others) -> tuple[np.ndarray, np.ndarray]:
        """(float64 (M, n, ≥3), bool (M,)) of the other cars' trajectories, given as None (no
        other car: one absent row), one (n, ≥3) array (the one other car of a two-car game) or
        {car index: (n, ≥3) array} (each other car that counts; empty: one absent row)."""
        if others is None or (isinstance(others, dict) and not others):
            return np.zeros((1, self.horizon, 4)), np.zeros(1, dtype=bool)
        rows = list(others.values()) if isinstance(others, dict) else [others]
        stacked = np.ascontiguousarray(np.array(rows, dtype=np.float64))
        if stacked.ndim != 3 or stacked.shape[1] != self.horizon or stacked.shape[2] < 3:
            raise ValueError(
                f"other cars' trajectories must be (n = {self.horizon}, >= 3) arrays of (x, y, θ, ...), got "
                f"shape {stacked.shape[1:]}"
            )
        return stacked, np.ones(len(rows), dtype=bool)

    def first_action_values(self, car: int, others) -> np.ndarray:
        """The best cumulative reward of each first action of car's sequences against the other
        cars' fixed trajectories (``others``: None, one (n, 4) array or {car: (n, 4)}), float64 (A,)."""
        if self.exhaustive:
            return best_per_first_action(self._path_values(car, others), self.n_actions, self.horizon)
        return self._search(car, others, per_first_action=True)[1]

    def best_response(self, car: int, others) -> tuple[int, float]:
        """(leaf, value) of car's best sequence against the other cars' fixed trajectories
        (``others``: None for no other car, one (n, 4) array, or {car index: (n, 4)})."""
        if self.exhaustive:
            leaf, value = best_leaf(self._path_values(car, others), self.n_actions, self.horizon)
            return int(leaf), float(value)
        leaves, values = self._search(car, others, per_first_action=False)
        return int(leaves[0]), float(values[0])

    def _path_values(self, car: int, others) -> np.ndarray:
        poses, own = self.tree(car)
        trajectories, present = self._others_arrays(others)
        return path_values_against(self.search_model, poses, own, trajectories, present)

    def _search(self, car: int, others, per_first_action: bool) -> tuple[np.ndarray, np.ndarray]:
        trajectories, present = self._others_arrays(others)
        return search_against(
            self.search_model,
            self.car_problem(car),
            self.car_tree(car),
            trajectories,
            present,
            per_first_action,
        )

    def first_action(self, leaf: int) -> int:
        """The first action of a leaf's sequence."""
        return int(leaf // self.n_actions ** (self.horizon - 1))

    def level_sequence(self, car: int, k: int) -> tuple[int, ...]:
        """Car's level-k action sequence (first action first)."""
        return leaf_sequence(self.level_leaf(car, k), self.n_actions, self.horizon)


@njit(cache=True)
def snapshot_level(model, traffic, trees, memo, exhaustive, car, k):
    """(leaf, poses float64 (n, 4)) of car's level-k sequence in copy 0 of ``traffic``, from the
    compiled game (:func:`agents.drivers.game.level_leaf`, :func:`~agents.drivers.game.level_path`)
    on a snapshot's node trees and memo (kept between calls: a sequence is computed once),
    searching against every car on the road (no pruning: the snapshot is the reference)."""
    copy = Copy(model, traffic, 0, trees, memo, exhaustive, False)
    leaf = level_leaf(copy, car, k)
    return leaf, level_path(copy, car, k).copy()


def mixed_level(seed) -> int:
    """The level of a mixed (paper's test opponent) car with policy seed ``seed``: 1 or 2,
    probability 1/2 each, ``numpy.random.default_rng(seed).integers(1, 3)``."""
    return int(np.random.default_rng(seed).integers(1, 3))


class CarLevels:
    """What a level-k driver keeps of each car: its level, ``k`` for every car, or with ``mixed``
    drawn per car from its policy seed at each reset (:func:`mixed_level`). The driver sets
    ``mixed``, ``_levels`` (int64 (B, N)) at bind, ``level_label`` (a level's name is
    ``f"{level_label}{k}"``) and ``check_bound``."""

    level_label = "level"

    def reset(self, copy: int, seeds: tuple) -> None:
        self.check_bound()
        if self.mixed:
            for car, seed in enumerate(seeds):
                self._levels[copy, car] = mixed_level(seed)

    def reset_car(self, copy: int, car: int, seed) -> None:
        self.check_bound()
        if self.mixed:
            self._levels[copy, car] = mixed_level(seed)

    @property
    def levels(self) -> np.ndarray:
        """The level of every car in each copy, int64 (B, N) (a copy)."""
        return self._levels.copy()

    def view_attribute(self, name: str, copy: int, car: int):
        """``k``: the level of car in copy this encounter; ``label``: its level's name."""
        k = int(self._levels[copy, car])
        return k if name == "k" else f"{self.level_label}{k}"


def check_level(k, what: str = "level-k policy") -> int:
    """k as an int ≥ 0, or a ValueError."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
        raise ValueError(f"{what} needs an integer k >= 0, got k={k!r}")
    return int(k)


class LevelKDriver(CarLevels, PlannerDriver):
    """Level-k drivers (:class:`agents.policy.Driver`) of any car among N, in B copies: the
    compiled level-k game of :mod:`agents.drivers.game`; or with ``mixed=True`` the paper's test
    opponent, k ∈ {1, 2} per (copy, car) drawn from the car's policy seed (:func:`mixed_level`).

    Args:
        k: the level (≥ 0); ignored with ``mixed``.
        mixed: draw k per car at each reset as the paper's test opponent.
        exhaustive: search every node (the reference) instead of branch and bound; the same actions.
        threads: threads deciding the copies (1 .. NUMBA_NUM_THREADS;
            :class:`~agents.drivers.game.PlannerDriver`).
        cautious: not the paper's driver: take for each first action the worse of its values
            against the others on their level-(k−1) and on their level-k sequences
            (:func:`agents.drivers.game.cautious_action`; continuous traffic's variant, docs/traffic.md).
    """

    def __init__(
        self,
        k: int = 1,
        mixed: bool = False,
        exhaustive: bool = False,
        threads: int = 1,
        cautious: bool = False,
    ):
        self.k = check_level(k)
        check_flag("mixed", mixed, "level-k policy")
        self.mixed = mixed
        self.name = "mixed" if mixed else f"level{self.k}"
        check_flag("exhaustive", exhaustive, f"{self.name} policy")
        check_flag("cautious", cautious, f"{self.name} policy")
        self.cautious = cautious
        self.kind = LEVEL_K_CAUTIOUS if cautious else LEVEL_K
        super().__init__(exhaustive, threads)
        #: what a scalar view reads per car: a mixed driver's k and the name it checks input under
        self.view_attributes = ("k", "label") if mixed else ()

    def levels_needed(self) -> int:
        return (2 if self.mixed else self.k) + 1 + self.cautious

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        super().bind(num_envs, config)
        self._levels[:] = self.k


class LevelKPolicy(DriverPolicy):
    """A level-k driver (k ≥ 0) of one car: level-0, type-1 (k = 1), type-2 (k = 2), or deeper
    (the scalar view of :class:`LevelKDriver`).

    Deterministic: the same state gives the same action (ties as in :mod:`agents.drivers.tree_search`).

    Args:
        k: the level, an integer k >= 0 (1: type-1, 2: type-2).
        exhaustive: search every node (the reference) instead of branch and bound; the same
            actions, only slower.
        cautious: not the paper's driver: the worse of the values against the others' level-(k−1)
            and level-k sequences decides (:class:`LevelKDriver`).
    """

    def __init__(self, k: int, exhaustive: bool = False, threads: int = 1, cautious: bool = False):
        super().__init__(LevelKDriver(k, exhaustive=exhaustive, threads=threads, cautious=cautious))


class MixedLevelKPolicy(DriverPolicy):
    """The paper's test opponent: a level-k driver whose type (level-1 or level-2, probability
    1/2 each) is drawn from the reset seed. ``k`` tells the type of the current episode."""

    def __init__(self, exhaustive: bool = False, threads: int = 1):
        super().__init__(LevelKDriver(mixed=True, exhaustive=exhaustive, threads=threads))

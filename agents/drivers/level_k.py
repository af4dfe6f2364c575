"""Level-k reasoning over the exact tree search, and the level-k driver policies.

Definitions (docs/design.md section 1, after the paper and its journal follow-up):

* level-0 maximises its own cumulative reward with the other car held stationary (its current
  position and heading kept over the horizon, v = 0, ω = 0);
* level-k (k ≥ 1) predicts the other car's action sequence as the other car's level-(k−1)
  sequence, computed with the roles switched, and best-responds to the trajectory it implies;
* type-1 = level-1 (conservative), type-2 = level-2 (aggressive).

A :class:`GameSnapshot` holds one traffic state as seen in a car's info dict, expands each car's
search tree once, and memoises the level-k sequences of both cars, so the several searches of one
decision (the adaptive controller needs six) share their work.
"""

from __future__ import annotations

import numpy as np

from agents.drivers.branch_and_bound import NodeCache, path_poses, search
from agents.drivers.tree_search import (
    best_response,
    expand_tree,
    layer_offsets,
    leaf_sequence,
    sequence_trajectory,
)
from agents.drivers.tree_search import first_action_values as exhaustive_first_action_values
from agents.policy import check_config, check_flag, check_info, check_observation, check_reset
from roundabout_env import AGENTS, RoundaboutConfig, RoundaboutModel
from roundabout_env.model import shared_model


def node_caches(config: RoundaboutConfig) -> tuple[NodeCache, NodeCache]:
    """A fresh pair of node caches (car_0, car_1) for a policy to reuse across its decisions."""
    return NodeCache(config.n_actions, config.horizon), NodeCache(config.n_actions, config.horizon)


class GameSnapshot:
    """The two-car game at one traffic state, with memoised searches and level-k sequences.

    Args:
        model: the shared RoundaboutModel.
        info: a car's info dict from the env (``state``, ``active``, ``objective``).
        exhaustive: search every node (:mod:`agents.drivers.tree_search`, the reference) instead of the
            exact branch and bound (:mod:`agents.drivers.branch_and_bound`, the default). Both give the
            same leaves and bit-identical values.
        caches: a (car_0, car_1) pair of :class:`~agents.drivers.branch_and_bound.NodeCache` for this
            config to reuse (a policy keeps one pair across its decisions); they are reset here,
            so no other snapshot may use them while this one is in use. Default: fresh ones.
    """

    def __init__(
        self,
        model: RoundaboutModel,
        info: dict,
        exhaustive: bool = False,
        caches: tuple[NodeCache, NodeCache] | None = None,
    ):
        cfg = model.config
        self.model = model
        self.exhaustive = exhaustive
        self.horizon = cfg.horizon
        self.n_actions = cfg.n_actions
        self.offsets = layer_offsets(self.n_actions, self.horizon)
        self.state = np.asarray(info["state"], dtype=np.float64)
        self.active = np.asarray(info["active"], dtype=bool)
        self._objective = info["objective"]
        self._trees: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._caches: dict[int, NodeCache] = {}
        if caches is not None:
            for car, cache in enumerate(caches):
                if (cache.n_actions, cache.horizon) != (self.n_actions, self.horizon):
                    raise ValueError(
                        f"node cache for {cache.n_actions} actions and n = {cache.horizon}, "
                        f"but the config has {self.n_actions} actions and n = {self.horizon}"
                    )
                cache.reset()
                self._caches[car] = cache
        self._leaves: dict[tuple[int, int], int] = {}

    def _car_problem(self, car: int) -> tuple:
        """(pose, route, route_index, exit_arm) of car at this state."""
        objective = self._objective[AGENTS[car]]
        route = self.model.route(objective["entry_arm"], objective["exit_arm"])
        return self.state[car], route, int(objective["route_index"]), int(objective["exit_arm"])

    def tree(self, car: int) -> tuple[np.ndarray, np.ndarray]:
        """(poses (N, 4), own rewards (N,)) of car's whole search tree, expanded once (exhaustive)."""
        if car not in self._trees:
            cfg, model = self.model.config, self.model
            self._trees[car] = expand_tree(
                *self._car_problem(car),
                model.controls,
                cfg.dt,
                cfg.v_max,
                self.horizon,
                model.table,
                model.zones,
                model.weights,
            )
        return self._trees[car]

    def node_cache(self, car: int) -> NodeCache:
        """Car's lazily filled search tree, shared by every branch-and-bound search of this state."""
        if car not in self._caches:
            self._caches[car] = NodeCache(self.n_actions, self.horizon)
        return self._caches[car]

    def stationary_trajectory(self, car: int) -> np.ndarray:
        """Car held still over the horizon: its current pose repeated, (n, 4)."""
        return np.repeat(self.state[car][None, :], self.horizon, axis=0)

    def trajectory(self, car: int, leaf: int) -> np.ndarray:
        """Poses (n, 4) of car following the sequence of a leaf of its tree."""
        if self.exhaustive:
            return sequence_trajectory(self.tree(car)[0], self.offsets, leaf, self.n_actions, self.horizon)
        cfg, model, cache = self.model.config, self.model, self.node_cache(car)
        return path_poses(
            leaf,
            *self._car_problem(car),
            model.controls,
            cfg.dt,
            cfg.v_max,
            self.horizon,
            model.table,
            model.zones,
            model.weights,
            *cache.arrays,
        )

    def first_action_values(self, car: int, other_trajectory: np.ndarray | None) -> np.ndarray:
        """The best cumulative reward of each first action of car's sequences, float64 (A,)."""
        if self.exhaustive:
            poses, own = self.tree(car)
            present, trajectory = self._other(other_trajectory)
            cfg = self.model.config
            return exhaustive_first_action_values(
                poses,
                own,
                self.n_actions,
                self.horizon,
                trajectory,
                present,
                self.model.zones,
                self.model.weights,
                cfg.discount,
            )
        return self._search(car, other_trajectory, per_first_action=True)[1]

    def best_response(self, car: int, other_trajectory: np.ndarray | None) -> tuple[int, float]:
        """(leaf, value) of car's best sequence against the other car's trajectory (None: no other car)."""
        if self.exhaustive:
            poses, own = self.tree(car)
            present, trajectory = self._other(other_trajectory)
            cfg = self.model.config
            return best_response(
                poses,
                own,
                self.n_actions,
                self.horizon,
                trajectory,
                present,
                self.model.zones,
                self.model.weights,
                cfg.discount,
            )
        leaves, values = self._search(car, other_trajectory, per_first_action=False)
        return int(leaves[0]), float(values[0])

    def _other(self, other_trajectory: np.ndarray | None) -> tuple[bool, np.ndarray]:
        present = other_trajectory is not None
        return present, (other_trajectory if present else np.zeros((self.horizon, 4)))

    def _search(
        self, car: int, other_trajectory: np.ndarray | None, per_first_action: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        present, trajectory = self._other(other_trajectory)
        cfg, model, cache = self.model.config, self.model, self.node_cache(car)
        return search(
            *self._car_problem(car),
            model.controls,
            cfg.dt,
            cfg.v_max,
            self.horizon,
            model.table,
            model.zones,
            model.weights,
            cfg.discount,
            trajectory,
            present,
            per_first_action,
            *cache.arrays,
        )

    def other_present(self, car: int) -> bool:
        return bool(self.active[1 - car])

    def level_leaf(self, car: int, k: int) -> int:
        """The leaf of car's level-k sequence (memoised)."""
        key = (car, k)
        if key not in self._leaves:
            other = 1 - car
            if not self.other_present(car):
                leaf, _ = self.best_response(car, None)
            elif k == 0:
                leaf, _ = self.best_response(car, self.stationary_trajectory(other))
            else:
                leaf, _ = self.best_response(car, self.trajectory(other, self.level_leaf(other, k - 1)))
            self._leaves[key] = leaf
        return self._leaves[key]

    def first_action(self, leaf: int) -> int:
        """The first action of a leaf's sequence."""
        return int(leaf // self.n_actions ** (self.horizon - 1))

    def level_sequence(self, car: int, k: int) -> tuple[int, ...]:
        """Car's level-k action sequence (first action first)."""
        return leaf_sequence(self.level_leaf(car, k), self.n_actions, self.horizon)


def agent_index(agent: str) -> int:
    if agent not in AGENTS:
        raise ValueError(f"unknown agent {agent!r}; agents are {list(AGENTS)}")
    return AGENTS.index(agent)


class LevelKPolicy:
    """A level-k driver (k ≥ 0): level-0, type-1 (k = 1), type-2 (k = 2), or deeper.

    Deterministic: the same state gives the same action (ties as in :mod:`agents.drivers.tree_search`).
    ``exhaustive=True`` searches every node (the reference) instead of branch and bound; the
    actions are the same, only slower.
    """

    def __init__(self, k: int, exhaustive: bool = False):
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ValueError(f"level-k policy needs an integer k >= 0, got k={k!r}")
        check_flag("exhaustive", exhaustive, "level-k policy")
        self.k = int(k)
        self.exhaustive = exhaustive
        self.name = f"level{self.k}"
        self._car = 0
        self._model: RoundaboutModel | None = None

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        check_config(config, self.name)
        self._car = agent_index(agent)
        self._model = shared_model(config)
        self._caches = node_caches(config)

    def act(self, observation, info) -> int:
        check_reset(self._model is not None, self.name)
        check_observation(observation, self.name)
        check_info(info, self.name)
        game = GameSnapshot(self._model, info, exhaustive=self.exhaustive, caches=self._caches)
        return game.first_action(game.level_leaf(self._car, self.k))


class MixedLevelKPolicy:
    """The paper's test opponent: a level-k driver whose type (level-1 or level-2, probability
    1/2 each) is drawn from the reset seed. ``k`` tells the type of the current episode."""

    name = "mixed"

    def __init__(self, exhaustive: bool = False):
        check_flag("exhaustive", exhaustive, "mixed policy")
        self.exhaustive = exhaustive
        self._driver = LevelKPolicy(1, exhaustive)

    @property
    def k(self) -> int:
        return self._driver.k

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        check_config(config, self.name)
        k = int(np.random.default_rng(seed).integers(1, 3))
        self._driver = LevelKPolicy(k, self.exhaustive)
        self._driver.reset(agent, config, seed)

    def act(self, observation, info) -> int:
        return self._driver.act(observation, info)

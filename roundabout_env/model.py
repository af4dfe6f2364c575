"""The model every part shares: config, road geometry and the arrays the compiled code reads."""

from __future__ import annotations

import hashlib
from functools import lru_cache

import numpy as np

from .config import RoundaboutConfig, coerce_config
from .geometry import N_ARMS, RoadGeometry
from .routes import build_route

#: The twelve routes (entry_arm, exit_arm), exit_arm != entry_arm.
ROUTES = tuple(
    (entry, exit_arm) for entry in range(N_ARMS) for exit_arm in range(N_ARMS) if exit_arm != entry
)


class RoundaboutModel:
    """Built once from a config; read by the environment, the tree search and the renderer.

    Attributes:
        config: the validated RoundaboutConfig.
        road: the RoadGeometry (shapely polygons and the packed road ``table``).
        table: float64 (TABLE_ROWS, 6), the road table the compiled queries read.
        zones: float64 (4,) = c-zone half length, half width, s-zone half length, half width [m].
        weights: float64 (6,), w of the stage reward.
        controls: float64 (6, 2), the (a [m/s²], ω [rad/s]) of each action.
    """

    def __init__(self, config: RoundaboutConfig | dict | None = None):
        self.config = coerce_config(config)
        cfg = self.config
        self.road = RoadGeometry(cfg)
        self.table = self.road.table
        self.zones = np.array(
            [cfg.czone_length / 2, cfg.czone_width / 2, cfg.szone_length / 2, cfg.szone_width / 2]
        )
        self.weights = np.array(cfg.weights, dtype=np.float64)
        self.controls = np.array(cfg.actions, dtype=np.float64)
        self._routes: dict[tuple[int, int], np.ndarray] = {}
        self._route_table: tuple[np.ndarray, np.ndarray] | None = None

    def route(self, entry_arm: int, exit_arm: int) -> np.ndarray:
        """The (read-only, cached) route array (K, 6) from entry_arm to exit_arm."""
        key = (entry_arm, exit_arm)
        if key not in self._routes:
            route = build_route(self.config, entry_arm, exit_arm)  # validates the arms
            route.setflags(write=False)
            self._routes[key] = route
        return self._routes[key]

    def route_table(self) -> tuple[np.ndarray, np.ndarray]:
        """Every route at once, built on first use, for the compiled traffic start: (routes
        float64 (4, 4, K, 6), route ``[entry_arm, exit_arm]`` padded with zeros to K, the
        longest route's length; lengths int64 (4, 4), 0 where entry_arm == exit_arm). Read-only."""
        if self._route_table is None:
            lengths = np.zeros((N_ARMS, N_ARMS), dtype=np.int64)
            for entry, exit_arm in ROUTES:
                lengths[entry, exit_arm] = len(self.route(entry, exit_arm))
            routes = np.zeros((N_ARMS, N_ARMS, int(lengths.max()), 6))
            for entry, exit_arm in ROUTES:
                routes[entry, exit_arm, : lengths[entry, exit_arm]] = self.route(entry, exit_arm)
            for table in (routes, lengths):
                table.setflags(write=False)
            self._route_table = routes, lengths
        return self._route_table


@lru_cache(maxsize=8)
def shared_model(config: RoundaboutConfig) -> RoundaboutModel:
    """One RoundaboutModel per config, shared by everything in a process (policies, renderers)."""
    return RoundaboutModel(config)


def road_fingerprint(model: RoundaboutModel) -> str:
    """SHA-256 (16 hex) of the compiled road table and all twelve routes: what a planner sees of
    the geometry code, which the config hash does not cover (saved weights carry it)."""
    digest = hashlib.sha256(np.ascontiguousarray(model.table).tobytes())
    for entry, exit_arm in ROUTES:
        digest.update(np.ascontiguousarray(model.route(entry, exit_arm)).tobytes())
    return digest.hexdigest()[:16]

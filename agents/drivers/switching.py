"""The type-switching driver: type-2 (aggressive) until a switch, then type-1 (conservative), like
the second human operator of the paper's Fig. 6 (d), who first pushes to pass first and then,
too close to the ego car, backs off.

The switch happens at a stated time (``at=`` seconds: the first decision at or after it is the
new level's) or at an event (``when="close"``: the first decision at a state where the two cars'
8 m × 2.4 m s-zones overlap, i.e. where the safety feature φ4 fires). It happens once; after it
the driver stays at the new level. Deterministic (no randomness): the seed is not used.
"""

from __future__ import annotations

import math

import numpy as np

from agents.drivers.level_k import LevelKDriver
from agents.drivers.params import check_level, check_number
from agents.policy import DriverPolicy, check_cars, check_flag
from roundabout_env import RoundaboutConfig
from roundabout_env.geometry import boxes_overlap
from roundabout_env.model import shared_model
from roundabout_env.vector_env import VectorTraffic

#: The switching events ``when=`` knows.
EVENTS = ("close",)


def szones_overlap(state, zones) -> bool:
    """Whether the two cars' s-zones overlap at ``state`` (2, 4) (``zones`` as RoundaboutModel.zones)."""
    (x0, y0, h0, _), (x1, y1, h1, _) = state
    hl, hw = float(zones[2]), float(zones[3])
    return bool(
        boxes_overlap(
            float(x0), float(y0), math.cos(h0), math.sin(h0), hl, hw,
            float(x1), float(y1), math.cos(h1), math.sin(h1), hl, hw,
        )
    )  # fmt: skip


class SwitchingDriver(LevelKDriver):
    """Level ``first`` until the switch, level ``then`` from it on, for car 0 or 1 of two-car
    encounters in B copies (:class:`agents.policy.Driver`; the level-k driver at a level per
    (copy, car)).

    Args:
        first: the level before the switch (default 2, type-2).
        then: the level after it (default 1, type-1); must differ from ``first``.
        at: switch at this time [s] (>= 0) after the reset; give either ``at`` or ``when``.
        when: switch at this event: ``"close"``, the s-zones overlap (the default when ``at`` is
            not given).
        exhaustive: the reference search instead of branch and bound (the same actions).
        threads: numba threads of the level-k driver's loop over the copies.

    View attributes per car: ``switch_step``, the step of the first decision at the new level
    (None before the switch); ``levels``, the level of every decision; ``level``, the level now.
    """

    view_attributes = ("switch_step", "levels", "level")

    def __init__(
        self,
        first: int = 2,
        then: int = 1,
        at: float | None = None,
        when: str | None = None,
        exhaustive: bool = False,
        threads: int = 1,
    ):
        self.first = check_level("switching", "first", first)
        self.then = check_level("switching", "then", then)
        if self.first == self.then:
            raise ValueError(
                "switching policy: first and then must be different levels, "
                f"got first={first!r}, then={then!r}"
            )
        if at is not None and when is not None:
            raise ValueError(
                f"switching policy: give either at= (seconds) or when= ({', '.join(map(repr, EVENTS))}), "
                f"not both; got at={at!r}, when={when!r}"
            )
        if at is not None:
            at = check_number("switching", "at", at, 0.0, allowed="a time in seconds >= 0")
        elif when is None:
            when = "close"
        if when is not None and when not in EVENTS:
            raise ValueError(
                f"switching policy: when must be one of {', '.join(map(repr, EVENTS))} "
                f"(or give at= seconds), got when={when!r}"
            )
        check_flag("exhaustive", exhaustive, "switching policy")
        super().__init__(max(self.first, self.then), exhaustive=exhaustive, threads=threads)
        self.at, self.when = at, when
        self.name = f"switching{self.first}to{self.then}"
        self.params = {"first": self.first, "then": self.then, "at": self.at, "when": self.when}
        self.view_attributes = SwitchingDriver.view_attributes

    def levels_needed(self) -> int:
        return max(self.first, self.then) + 1

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        check_cars(config, self.name, why='its switch "when close" watches the one other car')
        super().bind(num_envs, config)
        self._zones = shared_model(config).zones
        self._dt = config.dt
        self._switch_step = [[None] * config.n_cars for _ in range(self.num_envs)]
        self._history = [[[] for _ in range(config.n_cars)] for _ in range(self.num_envs)]

    def reset(self, copy: int, seeds: tuple) -> None:
        self.check_bound()
        self._levels[copy] = self.first
        self._switch_step[copy] = [None] * len(seeds)
        self._history[copy] = [[] for _ in seeds]

    def reset_car(self, copy: int, car: int, seed) -> None:
        self.check_bound()
        self._levels[copy, car] = self.first
        self._switch_step[copy][car] = None
        self._history[copy][car] = []

    def _switches(self, traffic: VectorTraffic, b: int) -> bool:
        if self.at is not None:
            return int(traffic.steps[b]) * self._dt >= self.at - 1e-9
        active = traffic.active[b]
        return bool(active[0] and active[1]) and szones_overlap(traffic.poses[b], self._zones)

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        """Switch each masked car whose switch comes now; then the level-k decisions."""
        for b, car in zip(*np.nonzero(mask)):
            if self._switch_step[b][car] is None and self._switches(traffic, b):
                self._switch_step[b][car] = int(traffic.steps[b])
                self._levels[b, car] = self.then
            self._history[b][car].append(int(self._levels[b, car]))
        super().act(traffic, mask, out)

    def view_attribute(self, name: str, copy: int, car: int):
        """Car's ``switch_step``, ``levels`` (history) or ``level`` (now) in copy."""
        if name == "switch_step":
            return self._switch_step[copy][car]
        if name == "levels":
            return self._history[copy][car]
        return int(self._levels[copy, car])


class SwitchingPolicy(DriverPolicy):
    """The type-switching driver of one car (the scalar view of :class:`SwitchingDriver`;
    arguments as there)."""

    driver_class = SwitchingDriver

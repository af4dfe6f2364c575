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

from agents.drivers.level_k import GameSnapshot, agent_index, node_caches, shared_model
from agents.drivers.params import check_level, check_number
from agents.policy import check_cars, check_config, check_flag, check_info, check_observation, check_reset
from roundabout_env import RoundaboutConfig
from roundabout_env.geometry import boxes_overlap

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


class SwitchingPolicy:
    """Level ``first`` until the switch, level ``then`` from it on.

    Args:
        first: the level before the switch (default 2, type-2).
        then: the level after it (default 1, type-1); must differ from ``first``.
        at: switch at this time [s] (>= 0) after the reset; give either ``at`` or ``when``.
        when: switch at this event: ``"close"``, the s-zones overlap (the default when ``at`` is
            not given).
        exhaustive: the reference search instead of branch and bound (the same actions).

    ``switch_step`` is the step of the first decision at the new level (None before the switch),
    ``levels`` the level of every decision.
    """

    def __init__(
        self,
        first: int = 2,
        then: int = 1,
        at: float | None = None,
        when: str | None = None,
        exhaustive: bool = False,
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
        self.at, self.when, self.exhaustive = at, when, exhaustive
        self.name = f"switching{self.first}to{self.then}"
        self.params = {"first": self.first, "then": self.then, "at": self.at, "when": self.when}
        self._model = None
        self.switch_step: int | None = None
        self.levels: list[int] = []

    @property
    def level(self) -> int:
        """The level the driver drives at now."""
        return self.first if self.switch_step is None else self.then

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        check_config(config, self.name)
        check_cars(config, self.name, why='its switch "when close" watches the one other car')
        self._car = agent_index(agent)
        self._model = shared_model(config)
        self._caches = node_caches(config)
        self.switch_step = None
        self.levels = []

    def _switches(self, info: dict) -> bool:
        if self.at is not None:
            if "step" not in info:
                raise ValueError(f"{self.name}: info lacks ['step']; pass the info dict the env returned")
            return int(info["step"]) * self._model.config.dt >= self.at - 1e-9
        active = info["active"]
        return bool(active[0] and active[1]) and szones_overlap(info["state"], self._model.zones)

    def act(self, observation, info) -> int:
        check_reset(self._model is not None, self.name)
        check_observation(observation, self.name)
        check_info(info, self.name)
        if self.switch_step is None and self._switches(info):
            self.switch_step = int(info.get("step", len(self.levels)))
        self.levels.append(self.level)
        game = GameSnapshot(self._model, info, exhaustive=self.exhaustive, caches=self._caches)
        return game.first_action(game.level_leaf(self._car, self.level))

"""The one typed, validated configuration object of the roundabout.

Every number of the model (docs/design.md sections 1 and 2) lives in :class:`RoundaboutConfig`: the
kinematics, the six actions, the zone sizes, the reward weights, the planning horizon, the road
sizes, the scenario ranges and the episode limits. The object is frozen and checked once, at
construction: a bad value raises ``ValueError`` naming the field, the value and the allowed range.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np

from .names import DEFAULT_CARS, MAX_CARS, MIN_CARS

#: The paper's action set (Table I): (acceleration a [m/s^2], yaw rate omega [rad/s]), in the
#: order maintain, accelerate, decelerate, hard brake, turn left, turn right.
#: The forms of the cumulative reward's end (``RoundaboutConfig.terminal_value``): the paper's,
#: none, and the lone car's cost-to-go at the leaves (agents/drivers/cost_to_go.py).
TERMINAL_VALUES = ("none", "lone_car")

PAPER_ACTIONS: tuple[tuple[float, float], ...] = (
    (0.0, 0.0),
    (2.5, 0.0),
    (-2.5, 0.0),
    (-5.0, 0.0),
    (0.0, math.pi / 4),
    (0.0, -math.pi / 4),
)


def _as_python_number(value):
    """A numpy scalar (np.float32, np.int64, ...) as the Python float or int of the same value,
    also inside tuples; anything else as it is (to be checked as given). np.bool_ stays, so a
    flag is not taken for a number, as a bool is not."""
    if isinstance(value, tuple):
        return tuple(_as_python_number(item) for item in value)
    if isinstance(value, (np.integer, np.floating)):
        return value.item()
    return value


def _check_range(name: str, value: float, low: float, high: float, *, low_open: bool = False) -> None:
    """Raise ValueError unless ``low <(=) value <= high`` and value is a finite real number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"RoundaboutConfig.{name} must be a finite number, got {value!r}")
    too_low = value <= low if low_open else value < low
    if too_low or value > high:
        bracket = "(" if low_open else "["
        raise ValueError(
            f"RoundaboutConfig.{name} = {value!r} is out of range; allowed {bracket}{low}, {high}]"
        )


def _check_int(name: str, value: int, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"RoundaboutConfig.{name} must be an int, got {value!r}")
    if not low <= value <= high:
        raise ValueError(f"RoundaboutConfig.{name} = {value!r} is out of range; allowed [{low}, {high}]")


def _check_interval(name: str, value: tuple[float, float], low: float, high: float) -> None:
    if not isinstance(value, tuple) or len(value) != 2:
        raise ValueError(f"RoundaboutConfig.{name} must be a (min, max) tuple, got {value!r}")
    for bound in value:
        _check_range(name, bound, low, high)
    if value[0] > value[1]:
        raise ValueError(f"RoundaboutConfig.{name} = {value!r}: min must not exceed max")


@dataclass(frozen=True)
class RoundaboutConfig:
    """All parameters of the roundabout game. Units: metres, seconds, radians unless named.

    Kinematics and actions
        dt: time step Δt [s]. v_max: speed saturation [m/s]; speed is kept in [0, v_max].
        actions: the six (a [m/s^2], omega [rad/s]) pairs γ1..γ6, in the paper's order.
    Zones and reward
        czone_length, czone_width: collision-avoidance zone (c-zone) [m], centred on the car,
        aligned with its heading. szone_length, szone_width: safety zone (s-zone) [m], concentric.
        weights: w of the stage reward R = wᵀΦ, for φ1..φ6.
    Planning (used by the level-k drivers)
        horizon: n, the look-ahead in steps (default 7, chosen by measurement: the hard stop from
        v_max takes v_max / 5 m/s² = 1 s = 4 steps, and a car that brakes to yield must also see
        the turn back onto its route beyond the stop, 2–3 steps of π/4 rad/s; at n = 4 the stop
        fills the whole horizon. docs/horizon.md has the figures). discount: λ of the cumulative
        reward. terminal_value: "none" (the paper's form: the cumulative reward stops at the
        horizon) or "lone_car" (a terminal term λ^n·V(X(t+n)), V the lone car's cost-to-go on its
        route, so a planner sees a dead end beyond its horizon: agents/drivers/cost_to_go.py).
    Road (docs/design.md section 2; the default is a single-lane four-arm roundabout)
        island_radius: radius of the central island [m]. ring_width: width of the circulating
        lane [m], so the ring's outer radius is island_radius + ring_width; the default 4.5 m is
        one lane: two 2 m c-zones fit abreast only at the very edges, s-zones all but touching.
        lane_width: width of each arm lane [m]; an arm carries an entry and an exit lane.
        arm_length: length of an arm beyond the ring's outer radius [m]. flare_length: size of
        the straight flares (chamfers) that round the corners between an arm and the ring [m],
        measured along the arm edge and along the ring's outer circle.
    Routes and objectives
        turn_path_radius: radius of the arcs by which a route turns from the entry lane into the
        ring and from the ring into the exit lane [m]. route_spacing: distance between route
        reference points along the route [m].
        route_gate_half_width: half-width of the gate across the road at each route reference
        point [m]; a car passes a reference point when it crosses that gate.
        exit_reference_distance: distance of the objective reference point beyond the ring's
        outer radius, on the exit lane's centre line [m]; passing it is reaching the objective.
        wrong_way_angle_deg: a car on the ring or a lane whose heading is more than this angle
        away from the direction of travel there drives the wrong way (counts for φ5) [deg].
    Traffic
        n_cars: the number of cars, ``car_0`` .. ``car_{n_cars-1}`` (default 2, the paper's game;
        1 to 8 in an encounter; up to 32 on the road at once in continuous traffic,
        :mod:`roundabout_env.traffic`; docs/traffic_core.md).
    Scenarios
        start_distance_range: (min, max) distance of a car's centre before the ring's outer
        radius at the start [m]. start_speed_range: (min, max) initial speed [m/s].
    Episode
        max_steps: step limit (truncation). deadlock_steps: the episode is a deadlock when no
        unfinished car has moved faster than stop_speed for this many consecutive steps.
        stop_speed: speed below which a car counts as stopped [m/s].
    """

    dt: float = 0.25
    v_max: float = 5.0
    actions: tuple[tuple[float, float], ...] = PAPER_ACTIONS

    czone_length: float = 5.0
    czone_width: float = 2.0
    szone_length: float = 8.0
    szone_width: float = 2.4
    weights: tuple[float, float, float, float, float, float] = (1000.0, 500.0, 5.0, 100.0, 50.0, 1.0)

    horizon: int = 7
    discount: float = 0.8
    terminal_value: str = "none"

    island_radius: float = 10.0
    ring_width: float = 4.5
    lane_width: float = 4.0
    arm_length: float = 30.0
    flare_length: float = 6.0

    turn_path_radius: float = 10.0
    route_spacing: float = 3.0
    route_gate_half_width: float = 4.5
    exit_reference_distance: float = 10.0
    wrong_way_angle_deg: float = 120.0

    n_cars: int = DEFAULT_CARS

    start_distance_range: tuple[float, float] = (2.0, 25.0)
    start_speed_range: tuple[float, float] = (0.0, 5.0)
    meet_time_window: float | None = 2.0

    max_steps: int = 200
    deadlock_steps: int = 20
    stop_speed: float = 0.1

    def __post_init__(self) -> None:
        # Numbers from numpy (a sweep over np.linspace, a value read from an array) are accepted
        # as the Python numbers they equal, so the config, its to_dict() and its hash hold only those.
        for field in dataclasses.fields(self):
            object.__setattr__(self, field.name, _as_python_number(getattr(self, field.name)))
        _check_range("dt", self.dt, 0.0, 1.0, low_open=True)
        _check_range("v_max", self.v_max, 0.0, 50.0, low_open=True)
        if not isinstance(self.actions, tuple) or len(self.actions) != 6:
            raise ValueError(
                f"RoundaboutConfig.actions must be a tuple of six (a, omega) pairs, got {self.actions!r}"
            )
        for pair in self.actions:
            if not isinstance(pair, tuple) or len(pair) != 2:
                raise ValueError(
                    f"RoundaboutConfig.actions: each action must be an (a, omega) pair, got {pair!r}"
                )
            _check_range("actions (a)", pair[0], -20.0, 20.0)
            _check_range("actions (omega)", pair[1], -math.pi, math.pi)
        _check_range("czone_length", self.czone_length, 0.0, 20.0, low_open=True)
        _check_range("czone_width", self.czone_width, 0.0, 10.0, low_open=True)
        _check_range("szone_length", self.szone_length, self.czone_length, 40.0)
        _check_range("szone_width", self.szone_width, self.czone_width, 20.0)
        if not isinstance(self.weights, tuple) or len(self.weights) != 6:
            raise ValueError(f"RoundaboutConfig.weights must be a tuple of six numbers, got {self.weights!r}")
        for weight in self.weights:
            _check_range("weights", weight, 0.0, 1e6)
        _check_int("horizon", self.horizon, 1, 8)
        _check_range("discount", self.discount, 0.0, 1.0)
        if self.terminal_value not in TERMINAL_VALUES:
            raise ValueError(
                f"RoundaboutConfig.terminal_value must be one of {TERMINAL_VALUES}, "
                f"got {self.terminal_value!r}"
            )
        if self.terminal_value != "none" and self.discount >= 1.0:
            raise ValueError(
                f"RoundaboutConfig.terminal_value={self.terminal_value!r} needs discount < 1 (the value of "
                f"an endless sum), got discount = {self.discount}"
            )
        _check_range("island_radius", self.island_radius, 1.0, 200.0)
        _check_range("ring_width", self.ring_width, self.czone_width, 50.0)
        _check_range("lane_width", self.lane_width, self.czone_width, 20.0)
        # The arms must fit beside each other at the ring: the arm half-width stays inside the
        # outer circle, and the flares of neighbouring arms must not meet.
        outer = self.island_radius + self.ring_width
        _check_range("lane_width", self.lane_width, self.czone_width, outer / 2.0)
        _check_range("arm_length", self.arm_length, self.czone_length, 500.0)
        _check_range(
            "flare_length",
            self.flare_length,
            0.0,
            outer * (math.pi / 4.0 - math.asin(self.lane_width / outer)),
        )
        # The entry arc must meet the ring before the next arm's exit arc leaves it: the arc's
        # centre (x_c, w/2 + ρ), x_c = sqrt((r_c + ρ)² − (w/2 + ρ)²), lies below the diagonal,
        # i.e. r_c + ρ > √2 (w/2 + ρ).
        ring_centre = self.island_radius + self.ring_width / 2.0
        largest_turn = (ring_centre - self.lane_width / math.sqrt(2.0)) / (math.sqrt(2.0) - 1.0)
        _check_range("turn_path_radius", self.turn_path_radius, 0.5, max(0.5, largest_turn))
        _check_range("route_spacing", self.route_spacing, 0.5, 20.0)
        _check_range("route_gate_half_width", self.route_gate_half_width, self.lane_width / 2.0, 50.0)
        # The objective point must lie beyond the end of the exit turn arc (at x_c from the
        # centre, as above), or the route would double back to reach it.
        rho = self.turn_path_radius
        arc_end = math.sqrt((ring_centre + rho) ** 2 - (self.lane_width / 2.0 + rho) ** 2) - outer
        _check_range(
            "exit_reference_distance",
            self.exit_reference_distance,
            max(1.0, arc_end),
            self.arm_length - self.czone_length / 2.0,
            low_open=arc_end >= 1.0,
        )
        _check_range("wrong_way_angle_deg", self.wrong_way_angle_deg, 90.0, 180.0)
        _check_int("n_cars", self.n_cars, MIN_CARS, MAX_CARS)
        _check_interval(
            "start_distance_range", self.start_distance_range, 0.0, self.arm_length - self.czone_length
        )
        _check_interval("start_speed_range", self.start_speed_range, 0.0, self.v_max)
        if self.meet_time_window is not None:
            _check_range("meet_time_window", self.meet_time_window, 0.0, 60.0)
        _check_int("max_steps", self.max_steps, 1, 100_000)
        _check_int("deadlock_steps", self.deadlock_steps, 1, 100_000)
        _check_range("stop_speed", self.stop_speed, 0.0, self.v_max)

    @property
    def outer_radius(self) -> float:
        """Radius of the ring's outer edge [m]."""
        return self.island_radius + self.ring_width

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    def replace(self, **changes) -> RoundaboutConfig:
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            known = [f.name for f in dataclasses.fields(self)]
            raise ValueError(f"unknown RoundaboutConfig field(s) {sorted(unknown)}; known: {known}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def config_hash(self) -> str:
        """A short stable hash of every field, to tie saved models and data to a config.

        ``n_cars`` enters the hash only when it is not the default 2 (``terminal_value`` only
        when it is not "none"), so that the two-car configs keep the hashes they had before the
        field existed (saved models and data sets
        carry them); any other number of cars gives another hash."""
        fields = self.to_dict()
        if fields["n_cars"] == DEFAULT_CARS:
            del fields["n_cars"]
        if fields["terminal_value"] == "none":  # the paper's form keeps the hashes it had
            del fields["terminal_value"]
        text = json.dumps(fields, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def coerce_config(config: RoundaboutConfig | dict | None) -> RoundaboutConfig:
    """Accept None (the default), a RoundaboutConfig, or a dict of field overrides."""
    if config is None:
        return RoundaboutConfig()
    if isinstance(config, RoundaboutConfig):
        return config
    if isinstance(config, dict):
        # JSON and YAML give lists where the config holds tuples (ranges, weights, actions).
        def as_tuple(value):
            return tuple(as_tuple(item) for item in value) if isinstance(value, list) else value

        return RoundaboutConfig().replace(**{name: as_tuple(value) for name, value in config.items()})
    raise TypeError(
        f"config must be a RoundaboutConfig, a dict of overrides or None, got {type(config).__name__}"
    )

"""A stream of cars arriving at the roundabout: the typed, validated settings of continuous traffic
(:class:`ArrivalConfig`) and the seeded schedule of one run (:func:`arrival_schedule`).

Each arm sends cars at ``flow`` vehicles per hour, with exponential headways (``"poisson"``) or
fixed ones (``"fixed"``, the first at a random phase); each car is bound for a random other exit
(uniform, or by the weights of an origin-destination table) and gets a driver from the mix, drawn
from its own seed. The schedule of a run is fixed by its seed before the first step (times,
arms, exits, drivers, policy seeds), so the same seed gives the same arrivals; what the cars then
do is the traffic's (:mod:`roundabout_env.traffic`).

Seeds: arm a's headways and exits come from ``numpy.random.default_rng(SeedSequence(seed,
spawn_key=(0, a)))``; vehicle v (numbered by arrival time, ties by arm) has the two words
``SeedSequence(seed, spawn_key=(1, v)).generate_state(2)``: the first picks its driver from the mix
(u = word / 2³² against the mix's cumulative shares), the second is its policy's reset seed.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .config import RoundaboutConfig
from .names import MAX_CARS

HEADWAYS = ("poisson", "fixed")
#: The issue's example mix: level-1 40 %, level-2 30 %, adaptive 20 %, gap-acceptance 10 %.
DEFAULT_MIX = (("level1", 0.4), ("level2", 0.3), ("adaptive", 0.2), ("gap-acceptance", 0.1))
#: The mix entry whose cars are agents of the PettingZoo face (stepped by the caller, not a driver).
AGENT = "agent"
#: The longest run [s]: the road config's step limit (100,000 steps of 0.25 s) is above it.
MAX_DURATION = 6 * 3600.0
#: The largest flow of one arm [veh/h]: one car per second.
MAX_FLOW = 3600.0


def _fail(field: str, value, allowed: str) -> None:
    raise ValueError(f"ArrivalConfig.{field} = {value!r}; allowed {allowed}")


def _number(field: str, value, low: float, high: float, low_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        _fail(field, value, f"a finite number in {'(' if low_open else '['}{low}, {high}]")
    value = float(value)
    if (value <= low if low_open else value < low) or value > high:
        _fail(field, value, f"a number in {'(' if low_open else '['}{low}, {high}]")
    return value


@dataclass(frozen=True)
class ArrivalConfig:
    """The settings of continuous traffic. Units: seconds, metres, vehicles per hour.

    Arrivals
        flow: vehicles per hour arriving on each arm: one number for every arm, or four (east,
            north, west, south), each in [0, 3600]; at least one above 0.
        headway: ``"poisson"`` (exponential headways) or ``"fixed"`` (3600 / flow apart, the
            first at a random phase).
        destinations: None (each car bound for a uniformly random other exit) or a 4×4 table of
            weights, row = entry arm, column = exit arm, the diagonal 0 (a car leaves by another
            arm), every row of an arm with flow > 0 summing to more than 0.
        duration: how long a run lasts [s], in (0, 6 h].
        max_vehicles: the most vehicles of a run (the agent names of the PettingZoo face); None:
            the flows' expected count plus six standard deviations and six per arm, which a
            run exceeds with probability below 1e-8 (arrivals beyond it are dropped and counted).
    Drivers
        mix: ((policy name, share), ...): each car's driver is drawn from these shares (positive,
            normalised); ``"agent"`` marks cars that are agents of the PettingZoo face.
    Spawning
        capacity: the most cars on the road at once (1 to 32); an arrival waits in its arm's
            queue while the road is full or its spawn point is occupied.
        spawn_distance: where a car appears, its centre this far before the ring on its arm's
            entry lane [m] (at most the road config's arm_length − czone_length).
        spawn_speed: its speed then [m/s] (at most v_max).
        spawn_clearance: the spawn point is occupied while any car's centre is closer than this [m].
    Stuck cars
        stuck_timeout: a car that has not moved faster than the road config's stop_speed for this
            long [s] is removed (result "deadlock", counted), so that one stuck car does not end
            an hour of traffic.
    """

    flow: float | tuple[float, float, float, float] = 300.0
    headway: str = "poisson"
    destinations: tuple[tuple[float, ...], ...] | None = None
    duration: float = 600.0
    max_vehicles: int | None = None
    mix: tuple[tuple[str, float], ...] = DEFAULT_MIX
    capacity: int = 24
    spawn_distance: float = 25.0
    spawn_speed: float = 4.0
    spawn_clearance: float = 10.0
    stuck_timeout: float = 60.0

    def __post_init__(self) -> None:
        flow = self.flow
        if isinstance(flow, (list, tuple)):
            if len(flow) != 4:
                _fail("flow", flow, "one number or four (east, north, west, south) [veh/h]")
            flows = tuple(_number("flow", value, 0.0, MAX_FLOW) for value in flow)
        else:
            flows = (_number("flow", flow, 0.0, MAX_FLOW),) * 4
        if max(flows) <= 0.0:
            _fail("flow", flow, "at least one arm with a flow above 0 veh/h")
        object.__setattr__(self, "flow", flows)
        if self.headway not in HEADWAYS:
            _fail("headway", self.headway, f"one of {HEADWAYS}")
        if self.destinations is not None:
            table = self.destinations
            rows = [tuple(row) for row in table] if isinstance(table, (list, tuple)) else []
            if len(rows) != 4 or any(len(row) != 4 for row in rows):
                _fail("destinations", table, "None or a 4×4 table of weights (row: entry arm, column: exit)")
            rows = tuple(tuple(_number("destinations", w, 0.0, 1e9) for w in row) for row in rows)
            for arm, row in enumerate(rows):
                if row[arm] != 0.0:
                    _fail(
                        "destinations", table, f"0 on the diagonal (row {arm}: a car leaves by another arm)"
                    )
                if flows[arm] > 0.0 and sum(row) <= 0.0:
                    _fail("destinations", table, f"a positive weight in row {arm} (arm {arm} has flow)")
            object.__setattr__(self, "destinations", rows)
        object.__setattr__(self, "duration", _number("duration", self.duration, 0.0, MAX_DURATION, True))
        if self.max_vehicles is not None and (
            isinstance(self.max_vehicles, bool)
            or not isinstance(self.max_vehicles, numbers.Integral)
            or self.max_vehicles < 1
        ):
            _fail("max_vehicles", self.max_vehicles, "None or an int >= 1")
        mix = self.mix
        if not isinstance(mix, (list, tuple)) or not mix:
            _fail("mix", mix, "a non-empty sequence of (policy name, share) pairs")
        pairs = []
        for entry in mix:
            if not isinstance(entry, (list, tuple)) or len(entry) != 2 or not isinstance(entry[0], str):
                _fail("mix", mix, "(policy name, share) pairs, e.g. (('level1', 0.6), ('level2', 0.4))")
            pairs.append((entry[0], _number("mix share", entry[1], 0.0, 1e9, low_open=True)))
        names = [name for name, _ in pairs]
        if len(set(names)) != len(names):
            _fail("mix", mix, "each policy name once")
        object.__setattr__(self, "mix", tuple(pairs))
        if (
            isinstance(self.capacity, bool)
            or not isinstance(self.capacity, numbers.Integral)
            or not 1 <= self.capacity <= MAX_CARS
        ):
            _fail("capacity", self.capacity, f"an int in [1, {MAX_CARS}]")
        object.__setattr__(self, "spawn_distance", _number("spawn_distance", self.spawn_distance, 0.0, 500.0))
        object.__setattr__(self, "spawn_speed", _number("spawn_speed", self.spawn_speed, 0.0, 50.0))
        object.__setattr__(
            self, "spawn_clearance", _number("spawn_clearance", self.spawn_clearance, 0.0, 100.0)
        )
        object.__setattr__(
            self, "stuck_timeout", _number("stuck_timeout", self.stuck_timeout, 0.0, MAX_DURATION, True)
        )

    def check_road(self, road: RoundaboutConfig) -> None:
        """A ValueError unless the spawn settings fit the road config ``road``."""
        longest = road.arm_length - road.czone_length
        if self.spawn_distance > longest:
            _fail("spawn_distance", self.spawn_distance, f"at most arm_length − czone_length = {longest:g} m")
        if self.spawn_speed > road.v_max:
            _fail("spawn_speed", self.spawn_speed, f"at most the road's v_max = {road.v_max:g} m/s")

    @property
    def shares(self) -> np.ndarray:
        """The mix's shares, normalised, float64 (D,)."""
        weights = np.array([share for _, share in self.mix])
        return weights / weights.sum()

    @property
    def driver_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.mix)

    @property
    def vehicle_limit(self) -> int:
        """``max_vehicles``, or its default (see the class docstring)."""
        if self.max_vehicles is not None:
            return int(self.max_vehicles)
        total = 0
        for flow in self.flow:
            expected = flow * self.duration / 3600.0
            if flow > 0.0:
                total += math.ceil(expected + 6.0 * math.sqrt(expected) + 6.0)
        return total

    def replace(self, **changes) -> ArrivalConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def coerce_arrivals(arrivals: ArrivalConfig | dict | None) -> ArrivalConfig:
    """None (the defaults), an ArrivalConfig, or a dict of field overrides (lists as tuples)."""
    if arrivals is None:
        return ArrivalConfig()
    if isinstance(arrivals, ArrivalConfig):
        return arrivals
    if isinstance(arrivals, dict):
        known = {field.name for field in dataclasses.fields(ArrivalConfig)}
        unknown = sorted(set(arrivals) - known)
        if unknown:
            raise ValueError(f"unknown ArrivalConfig field(s) {unknown}; known: {sorted(known)}")

        def as_tuple(value):
            return tuple(as_tuple(item) for item in value) if isinstance(value, list) else value

        return ArrivalConfig(**{name: as_tuple(value) for name, value in arrivals.items()})
    raise TypeError(
        f"arrivals must be an ArrivalConfig, a dict of overrides or None, got {type(arrivals).__name__}"
    )


def parse_mix(text: str) -> tuple[tuple[str, float], ...]:
    """``"level1=0.4,level2=0.3,adaptive=0.2,gap-acceptance=0.1"`` as mix pairs (a share after the
    last ``=`` of each item; an item without one has share 1); a ValueError naming the bad item."""
    pairs = []
    for item in text.split(","):
        item = item.strip()
        name, equals, share = item.rpartition("=")
        try:
            pairs.append((name, float(share)) if equals else (item, 1.0))
        except ValueError:
            if "=" in name:  # a spec's own argument ("quantal:k=2"), no share
                pairs.append((item, 1.0))
                continue
            raise ValueError(f"mix item {item!r}: the share after '=' must be a number") from None
        if not pairs[-1][0]:
            raise ValueError(f"mix item {item!r}: give a policy name, e.g. level1=0.4")
    return tuple(pairs)


class Schedule(NamedTuple):
    """The arrivals of one run, V vehicles in order of arrival (ties by arm): time float64 (V,)
    [s from the start], entry_arm and exit_arm int64 (V,), driver int64 (V,) (index into the
    mix), policy_seed int64 (V,); dropped: arrivals beyond ``max_vehicles`` (not in the arrays)."""

    time: np.ndarray
    entry_arm: np.ndarray
    exit_arm: np.ndarray
    driver: np.ndarray
    policy_seed: np.ndarray
    dropped: int


def _arm_arrivals(arrivals: ArrivalConfig, seed: int, arm: int) -> tuple[np.ndarray, np.ndarray]:
    """(times (n,), exits (n,)) of arm ``arm``'s arrivals within the duration."""
    flow = arrivals.flow[arm]
    if flow <= 0.0:
        return np.zeros(0), np.zeros(0, dtype=np.int64)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0, arm)))
    mean = 3600.0 / flow
    if arrivals.headway == "fixed":
        times = rng.uniform(0.0, mean) + mean * np.arange(int(arrivals.duration / mean) + 1)
    else:
        count = int(arrivals.duration / mean + 10.0 * math.sqrt(arrivals.duration / mean) + 20)
        times = np.cumsum(rng.exponential(mean, size=count))
        while times[-1] < arrivals.duration:  # never in practice: the draw covers 10 σ
            times = np.concatenate([times, times[-1] + np.cumsum(rng.exponential(mean, size=count))])
    times = times[times < arrivals.duration]
    weights = (
        np.array(arrivals.destinations[arm])
        if arrivals.destinations is not None
        else np.array([0.0 if exit_arm == arm else 1.0 for exit_arm in range(4)])
    )
    exits = rng.choice(4, size=len(times), p=weights / weights.sum())
    return times, exits.astype(np.int64)


def arrival_schedule(arrivals: ArrivalConfig, seed: int) -> Schedule:
    """The seeded arrivals of a run (the rule in the module docstring)."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"a traffic seed must be a non-negative int, got {seed!r}")
    seed = int(seed)
    per_arm = [_arm_arrivals(arrivals, seed, arm) for arm in range(4)]
    times = np.concatenate([times for times, _ in per_arm])
    arms = np.concatenate(
        [np.full(len(times), arm, dtype=np.int64) for arm, (times, _) in enumerate(per_arm)]
    )
    exits = np.concatenate([exits for _, exits in per_arm])
    order = np.lexsort((arms, times))
    limit = arrivals.vehicle_limit
    dropped = max(0, len(order) - limit)
    order = order[:limit]
    cumulative = np.cumsum(arrivals.shares)
    drivers = np.empty(len(order), dtype=np.int64)
    policy_seeds = np.empty(len(order), dtype=np.int64)
    for v in range(len(order)):
        type_word, policy_word = np.random.SeedSequence(seed, spawn_key=(1, v)).generate_state(2)
        drivers[v] = min(
            int(np.searchsorted(cumulative, type_word / 2.0**32, side="right")), len(cumulative) - 1
        )
        policy_seeds[v] = int(policy_word)
    return Schedule(times[order], arms[order], exits[order], drivers, policy_seeds, dropped)

"""Continuous traffic: cars arrive on the arms (:mod:`roundabout_env.arrivals`), drive through the
roundabout on the traffic core's one transition (:func:`roundabout_env.core.step`) and leave.

:class:`TrafficSim` holds the road as C rows (``ArrivalConfig.capacity``, the most cars on the
road at once): a row holds one car after another, each car (a *vehicle*, numbered by arrival) in
one row for its whole drive. Every step of Δt:

1. **Arrivals and spawns.** Arrivals whose time has come join their arm's queue (off the road).
   Then, arm by arm (east, north, west, south), the head of each queue enters the road when a
   row is free and no car's centre is within ``spawn_clearance`` of its spawn point (on its
   arm's entry lane, ``spawn_distance`` before the ring, at ``spawn_speed``); it takes the
   lowest free row and its driver is reset for that row with the vehicle's policy seed
   (``driver.reset_car(0, row, seed)``).
2. **Actions.** Cars whose driver is ``"agent"`` take the caller's actions; every other car's
   driver decides (one call per driver of the mix, for all its cars: the batched drivers of
   :class:`agents.policy.Driver`, resolved by name through the ``roundabout_env.policy_makers``
   entry point as the vector env resolves its opponents, so this module imports no driver).
3. **The transition** (:func:`roundabout_env.core.step`): eq. (1), Φ of every car against all the
   others, each car's end event.
4. **Who leaves.** A car leaves the road at its objective, on a collision (every car in the
   overlap) or off road, as in an encounter; a car that has not moved faster than ``stop_speed``
   for ``stuck_timeout`` is removed (result "deadlock"; the one stopped longest, one per step),
   so that a stuck car does not end the run. A *deadlock event* is counted when no car on the
   road has moved for the road config's ``deadlock_steps`` (the encounter's deadlock rule),
   once per standstill.
5. At ``duration`` the cars still on the road end with "timeout".

Every vehicle's record (arrival, entry and end times, route, driver, result, whether it crossed a
marking) is kept in :attr:`TrafficSim.vehicles`; the queue lengths of every step in
:attr:`TrafficSim.queue_history`. Same seed, same traffic: the schedule is fixed by the seed, and
every driver decides from the traffic and its own seed.

Steps 3 and 4 over all rows are one compiled call (:func:`advance_rows`: the core's transition,
the rewards, the stopped counters, who leaves and why), and a spawn point's test one more
(:func:`spawn_row`); Python touches a vehicle's record only when it enters, leaves or crosses a
marking. docs/traffic.md ("Speed") has the measured steps per second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import core
from .arrivals import AGENT, ArrivalConfig, Schedule, arrival_schedule, coerce_arrivals
from .config import RoundaboutConfig, coerce_config
from .episode_rules import RESULT_DEADLOCK, RESULT_NAMES, RESULT_NONE, RESULT_TIMEOUT
from .features import N_FEATURES, Feature, stage_reward
from .model import RoundaboutModel
from .scenarios import entry_pose
from .vector_env import VectorTraffic, resolve_batched_opponent

#: The row of an empty slot's vehicle.
NO_VEHICLE = -1
#: What :func:`spawn_row` returns when no row is free, and when the spawn point is occupied.
ROAD_FULL, SPAWN_OCCUPIED = -1, -2


@dataclass
class Vehicle:
    """One vehicle of a run. Times in seconds from the start; ``entered`` and ``ended`` are None
    until it enters the road and until it leaves it; ``result`` a name of
    :data:`roundabout_env.episode_rules.RESULT_NAMES` (None while it waits or drives)."""

    index: int
    arrival: float
    entry_arm: int
    exit_arm: int
    driver: str
    policy_seed: int
    entered: float | None = None
    ended: float | None = None
    result: str | None = None
    marking: bool = False
    row: int = NO_VEHICLE
    end_pose: tuple[float, float, float, float] | None = None
    end_action: int | None = None


def road_config(road: RoundaboutConfig | dict | None, arrivals: ArrivalConfig) -> RoundaboutConfig:
    """The road config of a run: ``road`` with n_cars = the capacity (the rows) and max_steps =
    the duration's steps; a ValueError if ``road`` sets n_cars or the spawn settings do not fit."""
    if isinstance(road, dict) and "n_cars" in road:
        raise ValueError("continuous traffic sets n_cars itself (ArrivalConfig.capacity); do not pass it")
    road = coerce_config(road)
    arrivals.check_road(road)
    steps = int(round(arrivals.duration / road.dt))
    return road.replace(n_cars=arrivals.capacity, max_steps=max(1, min(steps, 100_000)))


class TrafficSim:
    """A run of continuous traffic (module docstring).

    Args:
        arrivals: an :class:`~roundabout_env.arrivals.ArrivalConfig`, a dict of overrides or None.
        config: the road (a RoundaboutConfig or a dict of overrides; n_cars and max_steps are set
            from ``arrivals``).

    ``reset(seed)`` starts run ``seed``; ``step(actions)`` advances Δt, ``actions`` {row: action id}
    for the rows of agent cars (:attr:`agent_rows`); ``done`` when the duration is over.
    """

    def __init__(self, arrivals=None, config=None):
        self.arrivals = coerce_arrivals(arrivals)
        self.config = road_config(config, self.arrivals)
        self.model = RoundaboutModel(self.config)
        self.capacity = self.arrivals.capacity
        #: the drivers' names, the mix's and "agent" (the ego of :meth:`reset` with ``ego_after``)
        self.driver_names = self.arrivals.driver_names + (
            (AGENT,) if AGENT not in self.arrivals.driver_names else ()
        )
        self.drivers = []
        for name in self.driver_names:
            if name == AGENT:
                self.drivers.append(None)
                continue
            driver = resolve_batched_opponent(name)
            if not callable(getattr(driver, "reset_car", None)):
                raise ValueError(
                    f"mix driver {name!r} cannot drive in continuous traffic: it has no reset_car(copy, car, "
                    "seed) (a new car in a row of the traffic arrays)"
                )
            driver.bind(1, self.config)
            self.drivers.append(driver)
        self.duration_steps = self.config.max_steps
        #: steps a car may stand still before it is removed (``ArrivalConfig.stuck_timeout``)
        self.stuck_steps = int(round(self.arrivals.stuck_timeout / self.config.dt))
        longest = max(len(self.model.route(a, b)) for a in range(4) for b in range(4) if a != b)
        c = self.capacity
        self.traffic = VectorTraffic(
            poses=np.zeros((1, c, 4)),
            route_index=np.zeros((1, c), dtype=np.int64),
            active=np.zeros((1, c), dtype=bool),
            entry_arm=np.zeros((1, c), dtype=np.int64),
            exit_arm=np.zeros((1, c), dtype=np.int64),
            routes=np.zeros((1, c, longest, 6)),
            route_length=np.ones((1, c), dtype=np.int64),
            last_action=np.full((1, c), core.NO_ACTION, dtype=np.int64),
            results=np.zeros((1, c), dtype=np.int8),
            steps=np.zeros(1, dtype=np.int64),
        )
        self._spawn_points = np.array(
            [
                entry_pose(self.config, arm, self.arrivals.spawn_distance, self.arrivals.spawn_speed)
                for arm in range(4)
            ]
        )
        #: (index, driver) of the mix's drivers that decide (not the agents')
        self._deciding = [(d, driver) for d, driver in enumerate(self.drivers) if driver is not None]
        self._moved_poses, self._moved_index = np.zeros((c, 4)), np.zeros(c, dtype=np.int64)
        self._events = np.zeros(c, dtype=np.int64)
        self._ended = np.zeros((c, 2), dtype=np.int64)
        self._marked = np.zeros(c, dtype=np.int64)
        self._has_reset = False

    # -- reset --------------------------------------------------------------------------------
    def reset(self, seed: int, ego_after: float | None = None, schedule: Schedule | None = None) -> None:
        """Start run ``seed``: its schedule (:func:`~roundabout_env.arrivals.arrival_schedule`), an
        empty road. With ``ego_after`` [s], the first vehicle arriving then or later is an agent
        car whatever its drawn driver (its index is :attr:`ego`; None if none arrives). A given
        ``schedule`` is played instead of the seed's (a lone car, for free-flow times)."""
        self.schedule = arrival_schedule(self.arrivals, seed) if schedule is None else schedule
        s = self.schedule
        names = self.arrivals.driver_names
        self.ego = None
        if ego_after is not None:
            later = np.flatnonzero(s.time >= ego_after)
            self.ego = int(later[0]) if len(later) else None
        self.vehicles = [
            Vehicle(
                v,
                float(s.time[v]),
                int(s.entry_arm[v]),
                int(s.exit_arm[v]),
                names[s.driver[v]],
                int(s.policy_seed[v]),
            )
            for v in range(len(s.time))
        ]
        if self.ego is not None:
            self.vehicles[self.ego].driver = AGENT
        t = self.traffic
        for array in (t.poses, t.route_index, t.routes, t.steps):
            array[...] = 0
        t.active[...] = False
        t.route_length[...] = 1
        t.last_action[...] = core.NO_ACTION
        t.results[...] = RESULT_NONE
        self.row_vehicle = np.full(self.capacity, NO_VEHICLE, dtype=np.int64)
        self.row_driver = np.full(self.capacity, -1, dtype=np.int64)
        self._row_agent = np.zeros(self.capacity, dtype=bool)
        self.stopped = np.zeros(self.capacity, dtype=np.int64)
        self.phi = np.zeros((self.capacity, 6))
        self.rewards = np.zeros(self.capacity)
        self.queues: list[list[int]] = [[] for _ in range(4)]
        self.queue_history: list[tuple[int, int, int, int]] = []
        self.next_arrival = 0
        self.deadlock_events = 0
        self._standstill = 0
        self.step_count = 0
        self._mask = np.zeros((1, self.capacity), dtype=bool)
        #: the action id of every row in the last step, int64 (1, C) (NO_ACTION for empty rows)
        self.row_actions = np.full((1, self.capacity), core.NO_ACTION, dtype=np.int64)
        self._has_reset = True
        self.admit()

    # -- step ---------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Seconds since the start."""
        return self.step_count * self.config.dt

    @property
    def done(self) -> bool:
        return self.step_count >= self.duration_steps

    @property
    def has_reset(self) -> bool:
        """Whether :meth:`reset` has started a run."""
        return self._has_reset

    def rows(self) -> core.Traffic:
        """The road's C rows as the core's traffic state (views of copy 0 of :attr:`traffic`)."""
        t = self.traffic
        return core.Traffic(
            t.poses[0],
            t.route_index[0],
            t.active[0],
            t.entry_arm[0],
            t.exit_arm[0],
            t.routes[0],
            t.route_length[0],
        )

    @property
    def agent_rows(self) -> list[int]:
        """The rows of the agent cars on the road, in order."""
        return np.flatnonzero(self.traffic.active[0] & self._row_agent).tolist()

    def vehicle_of(self, row: int) -> Vehicle:
        return self.vehicles[self.row_vehicle[row]]

    def step(self, actions: dict | None = None, admit: bool = True) -> list[int]:
        """Advance Δt with ``actions`` {row: action id} for the agent cars (every agent row needs
        one); returns the vehicles (indices) that left the road in this step, their records set.
        The new arrivals enter at the end of the step (:meth:`admit`), so that an agent that
        entered is observed before it acts; with ``admit=False`` the caller calls :meth:`admit`
        (after reading the rows of the cars that left, which a new car may take)."""
        if not self._has_reset:
            raise RuntimeError("TrafficSim.step() before reset(seed)")
        if self.done:
            raise RuntimeError("TrafficSim.step() after the run's duration; reset(seed) first")
        t = self.traffic
        ids = self.row_actions
        ids.fill(core.NO_ACTION)
        if self._row_agent.any():
            actions = actions or {}
            for row in self.agent_rows:
                if row not in actions:
                    raise ValueError(
                        f"no action for the agent car in row {row} (vehicle {self.row_vehicle[row]})"
                    )
                ids[0, row] = actions[row]
        t.steps[0] = self.step_count
        active = t.active[0]
        for d, driver in self._deciding:
            np.logical_and(active, self.row_driver == d, out=self._mask[0])
            if self._mask.any():
                driver.act(t, self._mask, ids)
        self.phi = np.empty((self.capacity, N_FEATURES))
        self.rewards = np.empty(self.capacity)
        self.step_count += 1
        model, cfg = self.model, self.config
        ended, standstill, marked = advance_rows(
            t.poses[0],
            t.route_index[0],
            active,
            ids[0],
            t.routes[0],
            t.route_length[0],
            t.exit_arm[0],
            t.last_action[0],
            t.results[0],
            model.controls,
            cfg.dt,
            cfg.v_max,
            model.table,
            model.zones,
            model.weights,
            cfg.stop_speed,
            self.stuck_steps,
            self.row_vehicle,
            self.done,
            self.stopped,
            self._moved_poses,
            self._moved_index,
            self.phi,
            self._events,
            self.rewards,
            self._ended,
            self._marked,
        )
        for row in self._marked[:marked].tolist():
            self.vehicles[self.row_vehicle[row]].marking = True
        if standstill:
            self._standstill += 1
            if self._standstill == cfg.deadlock_steps:
                self.deadlock_events += 1
        else:
            self._standstill = 0
        now = self.time
        left = []
        for row, code in self._ended[:ended].tolist():
            vehicle = self.vehicles[self.row_vehicle[row]]
            vehicle.ended, vehicle.result = now, RESULT_NAMES[code]
            vehicle.end_pose = tuple(t.poses[0, row].tolist())
            vehicle.end_action = int(ids[0, row])
            left.append(vehicle.index)
            self.row_vehicle[row] = NO_VEHICLE
        if admit:
            self.admit()
        return left

    # -- arrivals -----------------------------------------------------------------------------
    def admit(self) -> None:
        """Arrivals up to now into their queues, then each queue's head onto the road if it can
        (none once the run is over); the queue lengths recorded."""
        if self.done:
            return
        s, now = self.schedule, self.time
        while self.next_arrival < len(s.time) and s.time[self.next_arrival] <= now:
            self.queues[int(s.entry_arm[self.next_arrival])].append(self.next_arrival)
            self.next_arrival += 1
        poses, active = self.traffic.poses[0], self.traffic.active[0]
        for arm in range(4):
            queue = self.queues[arm]
            if not queue:
                continue
            spawn = self._spawn_points[arm]
            row = spawn_row(poses, active, spawn[0], spawn[1], self.arrivals.spawn_clearance)
            if row == ROAD_FULL:
                break
            if row != SPAWN_OCCUPIED:
                self._enter(queue.pop(0), row)
        self.queue_history.append(tuple(len(queue) for queue in self.queues))

    def _enter(self, v: int, row: int) -> None:
        vehicle = self.vehicles[v]
        t = self.traffic
        route = self.model.route(vehicle.entry_arm, vehicle.exit_arm)
        pose = self._spawn_points[vehicle.entry_arm]
        t.poses[0, row] = pose
        t.routes[0, row] = 0.0
        t.routes[0, row, : len(route)] = route
        t.route_length[0, row] = len(route)
        t.route_index[0, row] = core.start_route_index(pose, route)
        t.entry_arm[0, row] = vehicle.entry_arm
        t.exit_arm[0, row] = vehicle.exit_arm
        t.active[0, row] = True
        t.last_action[0, row] = core.NO_ACTION
        t.results[0, row] = RESULT_NONE
        self.stopped[row] = 0
        self.row_vehicle[row] = v
        driver_index = self.driver_names.index(vehicle.driver)
        self.row_driver[row] = driver_index
        vehicle.entered, vehicle.row = self.time, row
        driver = self.drivers[driver_index]
        self._row_agent[row] = driver is None
        if driver is not None:
            driver.reset_car(0, row, vehicle.policy_seed)

    # -- summaries ----------------------------------------------------------------------------
    def waiting(self) -> int:
        """Vehicles in the queues now."""
        return sum(len(queue) for queue in self.queues)


# -- the compiled parts of a step ------------------------------------------------------------


@njit(cache=True)
def advance_rows(
    poses,
    route_index,
    active,
    actions,
    routes,
    route_length,
    exit_arm,
    last_action,
    results,
    controls,
    dt,
    v_max,
    table,
    zones,
    weights,
    stop_speed,
    stuck_steps,
    row_vehicle,
    done,
    stopped,
    moved_poses,
    moved_index,
    phi,
    events,
    rewards,
    ended,
    marked,
):
    """Steps 3 and 4 of a step (module docstring) over the C rows, in place.

    In: the rows' arrays (poses float64 (C, 4), route_index, active, actions int64 (C,) (action
    ids, NO_ACTION for rows without a car), routes, route_length, exit_arm; as
    :func:`roundabout_env.core.transition` reads them), the model's controls, dt [s], v_max
    [m/s], road table, zones and reward weights, stop_speed [m/s], stuck_steps, row_vehicle int64
    (C,), and ``done`` (the run's last step). Written: poses, route_index (the transition),
    last_action int64 (C,) (the action taken, NO_ACTION off the road), phi float64 (C, 6),
    rewards float64 (C,) (R = wᵀΦ), stopped int64 (C,) (steps at rest of each car on the road, 0
    elsewhere), and for the cars that leave: active False, results int8 (C,) their result code,
    ended int64 (C, 2) their (row, result code): the end events in row order, then the car stuck
    longest (ties: the earlier vehicle), then at ``done`` every other car ("timeout"); marked
    int64 (C,) the rows whose car is on a marking. moved_poses, moved_index and events are scratch.

    Returns (cars that leave, whether every car on the road is at rest (and one is), rows on a
    marking)."""
    core.transition(
        poses,
        route_index,
        active,
        actions,
        routes,
        route_length,
        exit_arm,
        controls,
        dt,
        v_max,
        table,
        zones,
        moved_poses,
        moved_index,
        phi,
        events,
    )
    poses[:] = moved_poses
    route_index[:] = moved_index
    rows = poses.shape[0]
    on_road, moving, leaving, marking = False, False, 0, 0
    for row in range(rows):
        rewards[row] = stage_reward(phi[row], weights)
        last_action[row] = actions[row] if active[row] else core.NO_ACTION
        at_rest = not poses[row, 3] > stop_speed
        stopped[row] = stopped[row] + 1 if active[row] and at_rest else 0
        if not active[row]:
            continue
        on_road = True
        moving = moving or not at_rest
        if phi[row, Feature.MARKING] < 0.0:
            marked[marking] = row
            marking += 1
        if events[row] != core.EVENT_NONE:
            ended[leaving, 0], ended[leaving, 1] = row, events[row]
            leaving += 1
    longest = -1
    for row in range(rows):
        if active[row] and events[row] == core.EVENT_NONE and stopped[row] >= stuck_steps:
            if (
                longest < 0
                or stopped[row] > stopped[longest]
                or (stopped[row] == stopped[longest] and row_vehicle[row] < row_vehicle[longest])
            ):
                longest = row
    if longest >= 0:
        ended[leaving, 0], ended[leaving, 1] = longest, RESULT_DEADLOCK
        leaving += 1
    if done:
        for row in range(rows):
            if active[row] and events[row] == core.EVENT_NONE and row != longest:
                ended[leaving, 0], ended[leaving, 1] = row, RESULT_TIMEOUT
                leaving += 1
    for k in range(leaving):
        results[ended[k, 0]] = ended[k, 1]
        active[ended[k, 0]] = False
    return leaving, on_road and not moving, marking


@njit(cache=True)
def spawn_row(poses, active, x, y, clearance):
    """The lowest free row for a car spawning at (x, y) [m]: ROAD_FULL if every row (poses (C, 4),
    active (C,)) holds a car, SPAWN_OCCUPIED if a car's centre is closer than ``clearance`` [m]."""
    free = ROAD_FULL
    for row in range(active.shape[0]):
        if not active[row]:
            free = row
            break
    if free == ROAD_FULL:
        return ROAD_FULL
    for row in range(active.shape[0]):
        if active[row] and math.hypot(poses[row, 0] - x, poses[row, 1] - y) < clearance:
            return SPAWN_OCCUPIED
    return free

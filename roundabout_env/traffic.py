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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import core
from .arrivals import AGENT, ArrivalConfig, Schedule, arrival_schedule, coerce_arrivals
from .config import RoundaboutConfig, coerce_config
from .episode_rules import RESULT_DEADLOCK, RESULT_NAMES, RESULT_NONE, RESULT_TIMEOUT
from .features import Feature
from .model import RoundaboutModel
from .scenarios import entry_pose
from .vector_env import VectorTraffic, resolve_batched_opponent

#: The row of an empty slot's vehicle.
NO_VEHICLE = -1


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
        self._out = np.full((1, self.capacity), core.NO_ACTION, dtype=np.int64)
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
        return [
            int(row)
            for row in np.flatnonzero(self.traffic.active[0])
            if self.drivers[self.row_driver[row]] is None
        ]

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
        actions = actions or {}
        ids = self._out
        ids[...] = core.NO_ACTION
        for row in self.agent_rows:
            if row not in actions:
                raise ValueError(
                    f"no action for the agent car in row {row} (vehicle {self.row_vehicle[row]})"
                )
            ids[0, row] = actions[row]
        t.steps[0] = self.step_count
        for d, driver in enumerate(self.drivers):
            if driver is None:
                continue
            np.logical_and(t.active[0], self.row_driver == d, out=self._mask[0])
            if self._mask.any():
                driver.act(t, self._mask, ids)
        moved, phi, events = core.step(self.rows(), ids[0].copy(), self.model)
        t.poses[0] = moved.poses
        t.route_index[0] = moved.route_index
        t.last_action[0] = np.where(t.active[0], ids[0], core.NO_ACTION)
        self.phi = phi
        self.rewards = core.stage_rewards(phi, self.model.weights)
        self.step_count += 1
        now = self.time
        ended = []
        active = t.active[0]
        for row in np.flatnonzero(active).tolist():
            vehicle = self.vehicle_of(row)
            if phi[row, Feature.MARKING] < 0.0:
                vehicle.marking = True
            if events[row] != core.EVENT_NONE:
                ended.append((row, int(events[row])))
        moving = t.poses[0, :, 3] > self.config.stop_speed
        self.stopped = np.where(active & ~moving, self.stopped + 1, 0)
        if active.any() and not (active & moving).any():
            self._standstill += 1
            if self._standstill == self.config.deadlock_steps:
                self.deadlock_events += 1
        else:
            self._standstill = 0
        ended_rows = {row for row, _ in ended}
        on_road = [row for row in np.flatnonzero(active).tolist() if row not in ended_rows]
        stuck = [row for row in on_road if self.stopped[row] >= self.stuck_steps]
        if stuck:
            longest = max(stuck, key=lambda row: (self.stopped[row], -self.row_vehicle[row]))
            ended.append((longest, RESULT_DEADLOCK))
            ended_rows.add(longest)
        if self.done:
            ended += [(row, RESULT_TIMEOUT) for row in on_road if row not in ended_rows]
        left = []
        for row, code in ended:
            vehicle = self.vehicle_of(row)
            vehicle.ended, vehicle.result = now, RESULT_NAMES[code]
            t.results[0, row] = code
            left.append(vehicle.index)
        for row, _ in ended:
            active[row] = False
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
        t = self.traffic
        for arm in range(4):
            queue = self.queues[arm]
            if not queue:
                continue
            free = np.flatnonzero(~t.active[0])
            if not len(free):
                break
            spawn = self._spawn_points[arm]
            if t.active[0].any():
                on_road = t.poses[0, t.active[0]]
                if (
                    np.min(np.hypot(on_road[:, 0] - spawn[0], on_road[:, 1] - spawn[1]))
                    < self.arrivals.spawn_clearance
                ):
                    continue
            self._enter(queue.pop(0), int(free[0]))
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
        if driver is not None:
            driver.reset_car(0, row, vehicle.policy_seed)

    # -- summaries ----------------------------------------------------------------------------
    def waiting(self) -> int:
        """Vehicles in the queues now."""
        return sum(len(queue) for queue in self.queues)

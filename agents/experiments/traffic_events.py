"""What happened before a car's drive ended badly in continuous traffic: the traffic of the last
steps before every collision, off-road exit and stuck car removed (``roundabout traffic --events
STEPS``), to find the step, the cars and their actions of each failure.

:class:`EventRecorder` is an ``on_step`` hook of :func:`agents.experiments.traffic_runs.drive`: it
keeps the last ``window`` steps of the road (after each step, every car on it: vehicle, driver,
row, pose, the action it took in that step) and, when vehicles leave with a result of
:data:`FAILURES`, makes one event of them: the step and time, the vehicles and their records, and
the window up to and including that step (the vehicles that left with their poses after their
last step, :attr:`roundabout_env.traffic.Vehicle.end_pose`). The state of the whole run at a step
is reproduced by running the same seed to it (same seed, same traffic).
"""

from __future__ import annotations

import collections
import json
from pathlib import Path

import numpy as np

from roundabout_env.core import NO_ACTION
from roundabout_env.traffic import TrafficSim

#: The results an event is made of (a vehicle that reached its exit, or was on the road at the
#: end, is not one).
FAILURES = ("collision", "off_road", "deadlock")


def car_row(sim: TrafficSim, vehicle: int, pose, action: int, row: int) -> dict:
    """One car of a step: vehicle, driver, row, x, y [m], θ [rad], v [m/s], the action id it took
    in the step (NO_ACTION, −1, for a car that entered at its end)."""
    x, y, heading, speed = (round(float(value), 4) for value in pose)
    return {
        "vehicle": vehicle,
        "driver": sim.vehicles[vehicle].driver,
        "row": row,
        "x": x,
        "y": y,
        "theta": heading,
        "v": speed,
        "action": int(action),
    }


class EventRecorder:
    """The ``on_step`` hook that records the failures of a run (module docstring).

    Args:
        window: how many steps before a failure (the failing step included) an event holds (≥ 1).

    ``events`` is the list of events so far, each a JSON-ready dict: ``step``, ``time`` [s],
    ``result``, ``vehicles`` (the records of the vehicles that left so in that step) and
    ``window`` (one entry per step, oldest first: ``step``, ``time``, ``cars``)."""

    def __init__(self, window: int):
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"EventRecorder window must be an integer number of steps >= 1, got {window!r}")
        self.window = window
        self.events: list[dict] = []
        self._steps: collections.deque = collections.deque(maxlen=window)
        self._on_road: dict[int, int] = {}  # vehicle -> row, after the previous step

    def __call__(self, sim: TrafficSim) -> None:
        if sim.step_count == 1:
            self.events, self._on_road = [], {}
            self._steps.clear()
        left = [v for v in self._on_road if sim.vehicles[v].result is not None]
        cars = [
            car_row(
                sim,
                vehicle,
                sim.vehicles[vehicle].end_pose,
                sim.vehicles[vehicle].end_action,
                self._on_road[vehicle],
            )
            for vehicle in left
        ]
        poses, actions = sim.traffic.poses[0], sim.row_actions[0]
        self._on_road = {}
        for row in np.flatnonzero(sim.traffic.active[0]).tolist():
            vehicle = int(sim.row_vehicle[row])
            self._on_road[vehicle] = row
            # a car that entered at the end of this step has not acted yet
            action = NO_ACTION if sim.vehicles[vehicle].entered == sim.time else actions[row]
            cars.append(car_row(sim, vehicle, poses[row], action, row))
        cars.sort(key=lambda car: car["vehicle"])
        self._steps.append({"step": sim.step_count, "time": sim.time, "cars": cars})
        for result in FAILURES:
            vehicles = [v for v in left if sim.vehicles[v].result == result]
            if vehicles:
                self.events.append(
                    {
                        "step": sim.step_count,
                        "time": sim.time,
                        "result": result,
                        "vehicles": [vehicle_record(sim, v) for v in vehicles],
                        "window": list(self._steps),
                    }
                )


def vehicle_record(sim: TrafficSim, vehicle: int) -> dict:
    """A vehicle's record (:class:`roundabout_env.traffic.Vehicle`) as a JSON-ready dict."""
    v = sim.vehicles[vehicle]
    return {
        "vehicle": v.index,
        "driver": v.driver,
        "entry_arm": v.entry_arm,
        "exit_arm": v.exit_arm,
        "arrival": v.arrival,
        "entered": v.entered,
        "ended": v.ended,
        "result": v.result,
        "row": v.row,
    }


def write_events(events: list[dict], path: Path) -> None:
    """The events of a run, one JSON object a line."""
    path.write_text("".join(json.dumps(event) + "\n" for event in events))

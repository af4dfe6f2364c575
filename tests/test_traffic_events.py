"""The failures of a traffic run recorded with the steps before them
(agents/experiments/traffic_events.py, ``roundabout traffic --events``)."""

from __future__ import annotations

import math

import pytest

from agents.experiments.traffic_events import EventRecorder
from roundabout_env.core import NO_ACTION
from roundabout_env.geometry import boxes_overlap
from roundabout_env.traffic import TrafficSim

#: random drivers among gap-acceptance ones at a high flow: collisions, off-road exits and stuck cars
ARRIVALS = {
    "flow": 600.0,
    "duration": 120.0,
    "mix": (("gap-acceptance", 0.5), ("random", 0.5)),
    "stuck_timeout": 10.0,
}


def recorded_run(window: int) -> tuple[TrafficSim, EventRecorder]:
    sim, recorder = TrafficSim(ARRIVALS), EventRecorder(window)
    sim.reset(3)
    while not sim.done:
        sim.step()
        recorder(sim)
    return sim, recorder


def czone(car: dict, cfg) -> tuple:
    """(x, y, cos θ, sin θ, half length, half width) of a recorded car's c-zone, as
    :func:`roundabout_env.geometry.boxes_overlap` takes a box."""
    theta = car["theta"]
    return car["x"], car["y"], math.cos(theta), math.sin(theta), cfg.czone_length / 2, cfg.czone_width / 2


def test_every_failure_is_an_event_with_the_steps_before_it_and_colliding_cars_overlap():
    sim, recorder = recorded_run(8)
    failed = {v.index: v.result for v in sim.vehicles if v.result in ("collision", "off_road", "deadlock")}
    assert {"collision", "off_road"} <= set(failed.values())
    recorded = {car["vehicle"]: event["result"] for event in recorder.events for car in event["vehicles"]}
    assert recorded == failed
    cfg = sim.config
    for event in recorder.events:
        window = event["window"]
        # the last 8 steps up to and including the failing one (fewer only at the run's start)
        assert [step["step"] for step in window] == list(range(max(1, event["step"] - 7), event["step"] + 1))
        last = {car["vehicle"]: car for car in window[-1]["cars"]}
        for record in event["vehicles"]:
            vehicle = sim.vehicles[record["vehicle"]]
            assert record["ended"] == vehicle.ended == event["time"] and record["result"] == event["result"]
            car = last[vehicle.index]
            assert (car["x"], car["y"]) == pytest.approx(vehicle.end_pose[:2], abs=1e-4)
            assert car["action"] == vehicle.end_action != NO_ACTION
        if event["result"] == "collision":  # each crashed car's c-zone overlaps another's at the step
            crashed = [last[record["vehicle"]] for record in event["vehicles"]]
            assert len(crashed) >= 2
            for car in crashed:
                assert any(
                    boxes_overlap(*czone(car, cfg), *czone(other, cfg))
                    for other in window[-1]["cars"]
                    if other["vehicle"] != car["vehicle"]
                )


def test_a_recorded_run_is_the_same_run_and_the_window_is_checked():
    sim, _ = recorded_run(3)
    plain = TrafficSim(ARRIVALS)
    plain.reset(3)
    while not plain.done:
        plain.step()
    assert [(v.result, v.ended, v.end_pose) for v in sim.vehicles] == [
        (v.result, v.ended, v.end_pose) for v in plain.vehicles
    ]
    for window in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="window must be an integer number of steps >= 1"):
            EventRecorder(window)

"""The traffic measures of continuous traffic (``roundabout traffic``): runs of
:class:`roundabout_env.traffic.TrafficSim` at given flows, each summarised as throughput, delay
against the free-flow travel time, queue lengths, collisions and off-road exits per 1000
vehicles, stuck cars removed and deadlock events.

Definitions (per run of ``minutes`` at ``flow`` veh/h on every arm):

* **throughput** [veh/h]: vehicles that reached their exits, per hour of the run;
* **free-flow time** of a (driver, route): the travel time of that driver alone on the road,
  from entering at its arm's spawn point to its objective (:func:`free_flow_times`);
* **delay** of a vehicle that reached its exit: (exit time − arrival time) − its free-flow time,
  so it holds the wait in the queue off the road and the time lost on it;
* **queue**: vehicles waiting off the road on an arm, every step;
* **per 1000 vehicles**: the vehicles whose drive ended so (a collision, off road, removed), per
  1000 vehicles that entered the road (a crash of two cars counts two);
* **reached exit** [%]: of the vehicles that entered and left the road before the run's end
  (the cars still on the road at the end are not counted);
* **removed**: cars taken off the road after ``stuck_timeout`` without moving (counted, result
  "deadlock"); **deadlock events**: standstills of every car on the road for ``deadlock_steps``.

Each finished run is one record of ``runs.jsonl`` (:class:`agents.experiments.records.RecordFile`,
carrying the settings, the config hash and the package version), so a rerun skips the flows done
and an interrupted command leaves the finished runs on disk.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

import roundabout_env
from agents.experiments.records import RecordFile
from agents.experiments.traffic_events import EventRecorder, write_events
from roundabout_env.arrivals import ArrivalConfig, Schedule
from roundabout_env.traffic import TrafficSim, road_config

#: How long a lone car may take for its route when its free-flow time is measured [s].
FREE_FLOW_LIMIT = 120.0
#: The steps between two points of a run's timeline (alive cars, queued cars): 10 s.
TIMELINE_STEPS = 40
ROUTES = [(entry, exit_arm) for entry in range(4) for exit_arm in range(4) if entry != exit_arm]


def free_flow_times(arrivals: ArrivalConfig, road=None) -> dict[str, list[list[float]]]:
    """{driver name: 4×4 [s]}: each driver of the mix alone on the road (``road``: RoundaboutConfig
    overrides, as :class:`~roundabout_env.traffic.TrafficSim` takes them), the time from entering
    at the spawn point of the row's arm to reaching the column's exit (NaN on the diagonal, and
    where the lone car does not reach its exit within FREE_FLOW_LIMIT)."""
    lone = arrivals.replace(duration=FREE_FLOW_LIMIT, max_vehicles=1)
    sim = TrafficSim(lone, road)
    times = {}
    for driver, name in enumerate(lone.driver_names):
        table = np.full((4, 4), np.nan)
        for entry, exit_arm in ROUTES:
            one = np.zeros(1, dtype=np.int64)
            schedule = Schedule(np.zeros(1), one + entry, one + exit_arm, one + driver, one, 0)
            sim.reset(0, schedule=schedule)
            vehicle = sim.vehicles[0]
            while not sim.done and vehicle.result is None:
                sim.step()
            if vehicle.result == "objective":
                table[entry, exit_arm] = vehicle.ended - vehicle.entered
        times[name] = table.tolist()
    return times


def drive(sim: TrafficSim, seed: int, description: str | None, on_step=None) -> float:
    """Run ``sim`` from ``seed`` to its end, a progress bar over simulated seconds (none with
    ``description`` None), ``on_step(sim)`` after every step; returns the wall-clock seconds."""
    sim.reset(seed)
    bar = tqdm(
        total=int(round(sim.arrivals.duration)),
        desc=description,
        disable=description is None,
        unit="sim s",
        smoothing=0.05,
    )
    started = time.perf_counter()
    with bar:
        while not sim.done:
            sim.step()
            if on_step is not None:
                on_step(sim)
            if sim.step_count % TIMELINE_STEPS == 0:
                bar.update(int(round(sim.time)) - bar.n)
                bar.set_postfix(alive=int(sim.traffic.active[0].sum()), queued=sim.waiting(), refresh=False)
    return time.perf_counter() - started


def summarise(sim: TrafficSim, free_flow: dict, seconds: float) -> dict:
    """The measures of a finished run (module docstring), JSON-ready."""
    vehicles = sim.vehicles
    entered = [v for v in vehicles if v.entered is not None]
    results = [v.result for v in entered]
    count = {
        name: results.count(name) for name in ("objective", "collision", "off_road", "deadlock", "timeout")
    }
    left = len(entered) - count["timeout"]
    delays = [
        (v.ended - v.arrival) - free_flow[v.driver][v.entry_arm][v.exit_arm]
        for v in entered
        if v.result == "objective"
    ]
    delays = [delay for delay in delays if not math.isnan(delay)]
    queues = np.array(sim.queue_history)
    hours = sim.arrivals.duration / 3600.0
    per_1000 = 1000.0 / max(len(entered), 1)
    return {
        "arrived": len(vehicles),
        "entered": len(entered),
        "queued_at_end": len(vehicles) - len(entered),
        "dropped": int(sim.schedule.dropped),
        **count,
        "marking": sum(v.marking for v in entered),
        "throughput_veh_h": count["objective"] / hours,
        "reached_exit_pct": 100.0 * count["objective"] / left if left else float("nan"),
        "collisions_per_1000": count["collision"] * per_1000,
        "off_road_per_1000": count["off_road"] * per_1000,
        "removed_per_1000": count["deadlock"] * per_1000,
        "deadlock_events": sim.deadlock_events,
        "delay_mean_s": float(np.mean(delays)) if delays else float("nan"),
        "delay_p95_s": float(np.percentile(delays, 95)) if delays else float("nan"),
        "queue_mean": float(queues.sum(axis=1).mean()),
        "queue_max_arm": int(queues.max()),
        "steps": sim.step_count,
        "wall_s": seconds,
        "steps_per_s": sim.step_count / seconds if seconds > 0 else float("nan"),
    }


def run_settings(arrivals: ArrivalConfig, seed: int, config) -> dict:
    """What a record must match to be kept (every setting but the flow, which is its key)."""
    fields = arrivals.to_dict()
    del fields["flow"]
    settings = {
        **fields,
        "seed": seed,
        "config_hash": config.config_hash(),
        "version": roundabout_env.__version__,
    }
    return json.loads(json.dumps(settings))  # as a record reads back (tuples as lists)


def run_flows(
    flows: list[float],
    arrivals: ArrivalConfig,
    seed: int,
    out: Path,
    overwrite: bool = False,
    progress: bool = True,
    events: int = 0,
    road=None,
) -> list[dict]:
    """One run per flow (veh/h on every arm) on the road ``road`` (RoundaboutConfig overrides, as
    :class:`~roundabout_env.traffic.TrafficSim` takes them; None: the default), each kept in
    ``out/runs.jsonl`` when it finishes; the flows already there with these settings (the road's
    config hash among them) are not run again. With ``events`` > 0 a run
    also writes ``out/events_FLOW.jsonl``: the last ``events`` steps of the road before each
    collision, off-road exit and stuck car removed (:mod:`agents.experiments.traffic_events`).
    Returns the records, in the order of ``flows``."""
    records = RecordFile(
        out / "runs.jsonl",
        run_settings(arrivals, seed, road_config(road, arrivals)),
        key=lambda record: float(record["flow"]),
        overwrite=overwrite,
        key_name="flow",
    )
    done = records.load()
    free_flow = None
    for flow in flows:
        if flow in done:
            continue
        if free_flow is None:
            free_flow = free_flow_times(arrivals, road)
        sim = TrafficSim(arrivals.replace(flow=flow), road)
        timeline: list[tuple[float, int, int]] = []

        recorder = EventRecorder(events) if events else None

        def sample(sim: TrafficSim, timeline=timeline, recorder=recorder) -> None:
            if sim.step_count % TIMELINE_STEPS == 0 and not sim.done:  # at the end every car has left
                timeline.append((sim.time, int(sim.traffic.active[0].sum()), sim.waiting()))
            if recorder is not None:
                recorder(sim)

        seconds = drive(sim, seed, f"flow {flow:g} veh/h/arm" if progress else None, sample)
        record = {
            "flow": flow,
            **summarise(sim, free_flow, seconds),
            "timeline": timeline,
            "free_flow": free_flow,
        }
        done[flow] = records.append(record)
        write_vehicles(sim, out / f"vehicles_{flow:g}.csv")
        if recorder is not None:
            write_events(recorder.events, out / f"events_{flow:g}.jsonl")
    return [done[flow] for flow in flows]


def write_vehicles(sim: TrafficSim, path: Path) -> None:
    """Every vehicle of a finished run, one CSV row each (times in seconds, empty while unset)."""
    columns = ("index", "arrival", "entry_arm", "exit_arm", "driver", "entered", "ended", "result", "marking")
    lines = [",".join(columns)]
    for v in sim.vehicles:
        values = [getattr(v, column) for column in columns]
        lines.append(",".join("" if value is None else str(value) for value in values))
    path.write_text("\n".join(lines) + "\n")


#: The table's columns: (record key, header, format).
TABLE = (
    ("flow", "flow [veh/h/arm]", "{:g}"),
    ("entered", "entered", "{}"),
    ("throughput_veh_h", "throughput [veh/h]", "{:.0f}"),
    ("reached_exit_pct", "reached exit [%]", "{:.1f}"),
    ("delay_mean_s", "delay mean [s]", "{:.1f}"),
    ("delay_p95_s", "delay p95 [s]", "{:.1f}"),
    ("queue_mean", "queue mean [veh]", "{:.2f}"),
    ("queue_max_arm", "queue max [veh]", "{}"),
    ("collisions_per_1000", "collisions /1000", "{:.1f}"),
    ("off_road_per_1000", "off road /1000", "{:.1f}"),
    ("removed_per_1000", "removed /1000", "{:.1f}"),
    ("deadlock_events", "deadlock events", "{}"),
    ("steps_per_s", "steps/s", "{:.0f}"),
)


def markdown(records: list[dict], table=TABLE) -> str:
    """The records as a markdown table of the columns ``table`` ((key, header, format), ...)."""
    lines = ["| " + " | ".join(header for _, header, _ in table) + " |", "|" + "---:|" * len(table)]
    for record in records:
        lines.append("| " + " | ".join(fmt.format(record[key]) for key, _, fmt in table) + " |")
    return "\n".join(lines)


def write_tables(records: list[dict], out: Path) -> None:
    """``results.md`` and ``results.csv`` of the records."""
    (out / "results.md").write_text(markdown(records) + "\n")
    lines = [",".join(key for key, _, _ in TABLE)]
    lines += [",".join(str(record[key]) for key, _, _ in TABLE) for record in records]
    (out / "results.csv").write_text("\n".join(lines) + "\n")

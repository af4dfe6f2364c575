"""Entry capacity against the circulating flow (``roundabout capacity``), beside the Highway
Capacity Manual's single-lane roundabout model.

One run per conflicting demand q: the east arm's demand is far above what it can serve
(``demand``, 1800 veh/h by default, so its queue never empties: the entry works at saturation),
the west and south arms send q veh/h each and the north none, every car bound for the north exit
(:data:`DESTINATIONS`: the conflicting cars circulate past the east entry, the east cars leave at
the next exit and block no other entry). After a warm-up
(``warmup`` s) two flows are counted:

* the **entry flow** [veh/h] of the east arm: its cars entering the ring (the centre crossing the
  ring's outer circle), which at saturation is the entry's capacity;
* the **circulating flow** v_c [veh/h] in front of it: cars of the other arms on the ring
  passing the point where the east entry's path joins the ring's centre circle
  (counter-clockwise past ``merge_angle``), the flow an entering car must find a gap in (the east
  arm's own cars join the ring there and leave it before they come round again).

The HCM 6th edition's capacity of a single-lane entry opposed by one circulating lane is
c = 1380·exp(−1.02·10⁻³·v_c) passenger cars per hour (:func:`hcm_capacity`). Our cars are slower
than the manual's (v ≤ 5 m/s, 18 km/h, on a 10 m island; its critical headway of 5.19 s and
follow-up of 2.61 s are for real traffic), so the curves are compared for their shape, not
their level.
"""

from __future__ import annotations

import json
import math

import numpy as np

import roundabout_env
from agents.experiments.records import RecordFile
from agents.experiments.traffic_runs import drive
from roundabout_env.arrivals import ArrivalConfig
from roundabout_env.routes import merge_angle
from roundabout_env.traffic import NO_VEHICLE, TrafficSim, road_config

#: The entry whose capacity is measured (east).
SUBJECT_ARM = 0
#: Every car is bound for the north exit (the north arm sends none): the east cars leave the ring
#: at its first exit, so they block no other entry, and the west and south cars circulate past the
#: east entry (the west ones also past the south entry) to reach it: v_c comes from two arms.
DESTINATIONS = ((0, 1, 0, 0), (0, 0, 1, 0), (0, 1, 0, 0), (0, 1, 0, 0))


def point_arrivals(arrivals: ArrivalConfig, conflicting: float) -> ArrivalConfig:
    """The arrivals of one point: the east arm's demand ``arrivals.flow[0]``, ``conflicting``
    veh/h from the west and the south, none from the north, every car to the north exit."""
    return arrivals.replace(flow=(arrivals.flow[0], 0.0, conflicting, conflicting), destinations=DESTINATIONS)


def hcm_capacity(circulating: np.ndarray | float) -> np.ndarray | float:
    """HCM 6th edition, single-lane entry against one circulating lane: c = 1380·exp(−1.02·10⁻³·v_c)
    [pc/h], v_c the conflicting circulating flow [pc/h]."""
    return 1380.0 * np.exp(-1.02e-3 * np.asarray(circulating, dtype=float))


class FlowCounter:
    """Counts, after ``warmup`` [s], the subject arm's cars entering the ring and the cars on the
    ring passing its conflict point (module docstring); call it after every step."""

    def __init__(self, sim: TrafficSim, warmup: float):
        cfg = sim.config
        self.warmup = warmup
        self.outer = cfg.outer_radius
        self.conflict = SUBJECT_ARM * math.pi / 2.0 + merge_angle(cfg)
        self.entered = 0
        self.passed = 0
        self._angle = np.full(sim.capacity, np.nan)
        self._vehicle = np.full(sim.capacity, NO_VEHICLE)
        self._in_ring: set[int] = set()
        self.saturated_steps = 0
        self.steps = 0

    def __call__(self, sim: TrafficSim) -> None:
        poses, active = sim.traffic.poses[0], sim.traffic.active[0]
        counting = sim.time > self.warmup
        for row in np.flatnonzero(active).tolist():
            v = int(sim.row_vehicle[row])
            x, y = poses[row, 0], poses[row, 1]
            angle = math.atan2(y, x)
            on_ring = math.hypot(x, y) < self.outer
            if self._vehicle[row] != v:
                self._vehicle[row], self._angle[row] = v, np.nan
            previous = self._angle[row]
            if on_ring and not math.isnan(previous):
                turned = (angle - previous) % (2 * math.pi)
                passes = turned < math.pi and (self.conflict - previous) % (2 * math.pi) < turned
                # the subject arm's own cars join the ring there and leave it before they come back
                if passes and counting and sim.vehicles[v].entry_arm != SUBJECT_ARM:
                    self.passed += 1
            self._angle[row] = angle if on_ring else np.nan
            if on_ring and v not in self._in_ring:
                self._in_ring.add(v)
                if sim.vehicles[v].entry_arm == SUBJECT_ARM and counting:
                    self.entered += 1
        if counting:
            self.steps += 1
            self.saturated_steps += bool(sim.queues[SUBJECT_ARM])


def capacity_point(arrivals: ArrivalConfig, seed: int, warmup: float, progress: bool) -> dict:
    """One run (module docstring): entry flow, circulating flow, the HCM capacity at that v_c."""
    sim = TrafficSim(arrivals)
    counter = FlowCounter(sim, warmup)
    q = arrivals.flow[2]
    seconds = drive(sim, seed, f"conflicting {q:g} veh/h/arm" if progress else None, counter)
    hours = (arrivals.duration - warmup) / 3600.0
    entered = [v for v in sim.vehicles if v.entered is not None]
    circulating = counter.passed / hours
    return {
        "entry_veh_h": counter.entered / hours,
        "circulating_veh_h": circulating,
        "hcm_veh_h": float(hcm_capacity(circulating)),
        "saturated_pct": 100.0 * counter.saturated_steps / max(counter.steps, 1),
        "collisions": sum(v.result == "collision" for v in entered),
        "off_road": sum(v.result == "off_road" for v in entered),
        "removed": sum(v.result == "deadlock" for v in entered),
        "entered": len(entered),
        "wall_s": seconds,
        "steps_per_s": sim.step_count / seconds,
    }


def run_capacity(
    conflicting: list[float],
    arrivals: ArrivalConfig,
    seed: int,
    warmup: float,
    out,
    overwrite: bool = False,
    progress: bool = True,
) -> list[dict]:
    """One :func:`capacity_point` per conflicting demand (veh/h on each of the other arms; the
    subject arm's demand is ``arrivals.flow[0]``), each kept in ``out/capacity.jsonl`` when done
    and not run again with the same settings."""
    fields = arrivals.to_dict()
    fields["flow"] = fields["flow"][0]
    settings = {
        **fields,
        "seed": seed,
        "warmup": warmup,
        "config_hash": road_config(None, arrivals).config_hash(),
        "version": roundabout_env.__version__,
    }
    records = RecordFile(
        out / "capacity.jsonl",
        json.loads(json.dumps(settings)),
        key=lambda record: float(record["conflicting"]),
        overwrite=overwrite,
        key_name="conflicting demand",
    )
    done = records.load()
    for q in conflicting:
        if q in done:
            continue
        point = capacity_point(point_arrivals(arrivals, q), seed, warmup, progress)
        done[q] = records.append({"conflicting": q, **point})
    return [done[q] for q in conflicting]


TABLE = (
    ("conflicting", "conflicting demand [veh/h/arm]", "{:g}"),
    ("circulating_veh_h", "circulating v_c [veh/h]", "{:.0f}"),
    ("entry_veh_h", "entry capacity [veh/h]", "{:.0f}"),
    ("hcm_veh_h", "HCM c(v_c) [pc/h]", "{:.0f}"),
    ("saturated_pct", "queue present [%]", "{:.0f}"),
    ("collisions", "collisions", "{}"),
    ("removed", "removed", "{}"),
    ("steps_per_s", "steps/s", "{:.0f}"),
)

"""The gap-acceptance driver: the rule-based, non-game driver of traffic simulators.

It follows its route's reference path (:func:`roundabout_env.routes.reference_path`: entry lane,
turn arc, counter-clockwise round the ring, turn arc, exit lane) at a comfortable speed, and at the
entry it yields: it stops before the ring while a circulating car would reach the **conflict
point** (where its own path joins the ring's centre circle) within the **critical gap**, and
otherwise goes. 4 s is the usual critical gap of a single-lane roundabout entry in traffic
engineering (the HCM 2010 roundabout model: critical headway 4.1–4.6 s, follow-up 2.6–3.1 s).
No tree search: a few closed-form tests per decision. Every other car on the road counts: the
gap is refused if any circulating car refuses it, and the driver brakes for the soonest contact
with any of them (with two cars, the one other car).

Each decision, in order:

1. **Where am I.** The nearest point of the path (resampled every 0.25 m) within a window ahead of
   the last one gives the car's station s along its path.
2. **Brake for a car ahead.** Both cars are rolled forward at their current speed for 1.5 s (the
   driver along its path, the other car straight on); if the driver's s-zone (8 m × 2.4 m) would
   overlap the other car's c-zone while the other car is ahead of it, it brakes (the hard brake
   when that is 0.5 s away or less). A car at rest is rolled forward at the speed one step of
   acceleration gives, and stays at rest if that would overlap (a queued car waits behind the
   one ahead instead of creeping into it).
3. **Yield.** Before it has passed its stop point (where its centre is 0.5 m plus half a car
   length outside the ring's outer circle), the gap is refused while the other car is circulating
   (its centre inside the ring's outer circle), will pass the conflict point before it leaves the
   ring (its exit arm, as a turn signal tells), and reaches that point in less than
   ``critical_gap`` (from its current speed, allowing it 1.25 m/s² of acceleration up to v_max,
   so a slow car is not taken to stay slow), or is within a car length and a metre of the point
   (before or past it), or is moving and within 12 m of it (the entering car's body reaches the
   ring before its centre reaches the conflict point). A refused gap caps the speed at what
   stops the car at the stop point, braking at 2 m/s².
4. **Steer.** It aims at the path point ``max(3 m, 1.2 s · v)`` ahead (pure pursuit) and turns
   when the heading error exceeds half a turn step (ω·Δt/2); a turn takes the step (an action is
   a turn or a speed change, not both).
5. **Speed.** Otherwise it accelerates, holds or decelerates towards its target speed (``speed``,
   or the yield cap).

Deterministic (no randomness): the seed is not used.

Compiled: one call (:func:`decide_cars`) decides every masked car of every copy, the paths of the
twelve routes built once per config (:func:`route_paths`), each car's route and station kept in
arrays. It is the Python driver it replaced (commit daf7368) bit for bit, including CPython's
rounding of ``math.hypot`` and ``**`` (:mod:`agents.drivers.cpython_math`):
tests/test_traffic_fingerprint.py holds traffic runs, encounters and the vector env to digests
recorded from that driver.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numba import njit

from agents.drivers.cpython_math import python_hypot, python_pow
from agents.drivers.params import check_number
from agents.policy import DriverPolicy, check_bind
from roundabout_env import RoundaboutConfig
from roundabout_env.geometry import boxes_overlap
from roundabout_env.model import shared_model
from roundabout_env.routes import merge_angle, reference_path
from roundabout_env.vector_env import VectorTraffic

#: Spacing of the resampled path [m].
PATH_SPACING = 0.25
#: How far the driver looks ahead for a car to brake for [steps].
BRAKE_LOOKAHEAD_STEPS = 6
#: Braking for a stop at the stop point [m/s²].
STOP_DECELERATION = 2.0
#: Margin between the car's front and the ring's outer circle at the stop point [m].
STOP_MARGIN = 0.5
#: Length of the straight added beyond the objective [m].
EXTENSION = 15.0
#: The acceleration a circulating car is assumed to be capable of when its time to the conflict
#: point is estimated [m/s²] (a stopped car is not taken to stay stopped).
ASSUMED_ACCELERATION = 1.25
#: How far upstream of the conflict point a moving circulating car always blocks the entry [m]
#: (the entering car's body reaches the ring before its centre reaches the conflict point).
BLOCKING_UPSTREAM = 12.0
#: How far past its stop point [path points of PATH_SPACING] a car still yields (it may creep over).
STOP_GRACE = 2
#: Speed band around the target inside which the driver holds its speed [m/s].
SPEED_BAND = 0.3
#: How far back and ahead of its last station [path points] a car looks for its new one.
LOCATE_BEHIND, LOCATE_AHEAD = 8, 60
#: A car's route id before its first decision (route ids are entry_arm · 4 + exit_arm).
NO_ROUTE = -1
#: Decisions kept per car before the ``yielding`` record grows (it doubles when full).
YIELD_RECORD = 64

_TWO_PI = 2.0 * math.pi


def _action_indices(controls: np.ndarray) -> dict[str, int]:
    """The indices of the moves the driver uses among the config's actions (a ValueError if one
    is missing): maintain (0, 0), accelerate and decelerate (the gentlest a > 0, a < 0 with ω = 0),
    the hard brake (the strongest a < 0), turn left and right (the largest ω > 0, ω < 0 with a = 0)."""
    straight = [(float(a), i) for i, (a, w) in enumerate(controls) if w == 0.0]
    turning = [(float(w), i) for i, (a, w) in enumerate(controls) if a == 0.0 and w != 0.0]
    found = {
        "maintain": next((i for a, i in straight if a == 0.0), None),
        "accelerate": min(((a, i) for a, i in straight if a > 0), default=(None, None))[1],
        "decelerate": max(((a, i) for a, i in straight if a < 0), default=(None, None))[1],
        "hard_brake": min(((a, i) for a, i in straight if a < 0), default=(None, None))[1],
        "left": max(((w, i) for w, i in turning if w > 0), default=(None, None))[1],
        "right": min(((w, i) for w, i in turning if w < 0), default=(None, None))[1],
    }
    missing = [name for name, index in found.items() if index is None]
    if missing:
        raise ValueError(f"gap-acceptance policy: the config's actions lack the moves {missing}")
    return found


class RoutePaths(NamedTuple):
    """The driver's paths of the twelve routes of a config, route id r = entry_arm · 4 + exit_arm
    (the four ids with entry = exit unused), P the most points of a path; read-only.

    points float64 (16, P, 4): each point's (x [m], y [m]) and the unit direction (cos, sin) to the
    next point (the last point's: (0, 0) / 1, as the Python driver took it); length int64 (16,):
    the points of each path; stop int64 (16,): the stop point's index (where the centre is
    ``czone_length / 2 + STOP_MARGIN`` outside the ring's outer circle); conflict float64 (4,): the
    polar angle [rad] of each entry arm's conflict point."""

    points: np.ndarray
    length: np.ndarray
    stop: np.ndarray
    conflict: np.ndarray


def _resampled_path(config: RoundaboutConfig, entry_arm: int, exit_arm: int) -> np.ndarray:
    """The route's reference path every PATH_SPACING metres, then straight on for EXTENSION metres
    beyond the objective (so that the pursuit point never closes in at the end), (M, 2) [m]."""
    dense = reference_path(config, entry_arm, exit_arm)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    stations = np.arange(0.0, arc[-1], PATH_SPACING)
    path = np.column_stack([np.interp(stations, arc, dense[:, 0]), np.interp(stations, arc, dense[:, 1])])
    direction = (dense[-1] - dense[-20]) / np.linalg.norm(dense[-1] - dense[-20])
    beyond = dense[-1] + np.outer(np.arange(1, int(EXTENSION / PATH_SPACING) + 1) * PATH_SPACING, direction)
    return np.vstack([path, beyond])


@lru_cache(maxsize=8)
def route_paths(config: RoundaboutConfig) -> RoutePaths:
    """The paths of every route of ``config`` (:class:`RoutePaths`), made once per config."""
    paths = {
        (entry, exit_arm): _resampled_path(config, entry, exit_arm)
        for entry in range(4)
        for exit_arm in range(4)
        if entry != exit_arm
    }
    longest = max(len(path) for path in paths.values())
    points = np.zeros((16, longest, 4))
    length = np.zeros(16, dtype=np.int64)
    stop = np.zeros(16, dtype=np.int64)
    stop_radius = config.outer_radius + config.czone_length / 2.0 + STOP_MARGIN
    for (entry, exit_arm), path in paths.items():
        r = entry * 4 + exit_arm
        xs, ys = path[:, 0].tolist(), path[:, 1].tolist()
        last = len(xs) - 1
        for index in range(len(xs)):  # Python floats, as the look-ahead of the Python driver had them
            nxt = min(index + 1, last)
            dx, dy = xs[nxt] - xs[index], ys[nxt] - ys[index]
            norm = math.hypot(dx, dy) or 1.0
            points[r, index] = (xs[index], ys[index], dx / norm, dy / norm)
        length[r] = len(xs)
        stop[r] = int(np.argmax(np.hypot(path[:, 0], path[:, 1]) < stop_radius))
    conflict = np.array([entry * math.pi / 2.0 + merge_angle(config) for entry in range(4)])
    for array in (points, length, stop, conflict):
        array.setflags(write=False)
    return RoutePaths(points, length, stop, conflict)


class GapSettings(NamedTuple):
    """The numbers a decision reads (one per driver and config): the driver's ``critical_gap``
    [s] and ``speed`` [m/s]; the config's dt [s], v_max [m/s], outer radius [m], the ring's centre
    circle radius [m] and merge angle [rad]; ``clearance`` (czone_length + 1 m: a car this close to
    the conflict point blocks it), the s-zone's and c-zone's half length and width [m]; ``reach``
    (the two zones' half-diagonals and a metre [m]); ``start_speed`` (one step of acceleration
    [m/s]), ``turn_step`` (the largest yaw change of a step [rad]); ``square`` = 2.0 (the exponent
    of the Python driver's ``t ** 2``, a run-time value for :func:`python_pow`); the action ids of
    maintain, accelerate, decelerate, hard brake, left, right."""

    critical_gap: float
    speed: float
    dt: float
    v_max: float
    outer_radius: float
    ring: float
    merge: float
    clearance: float
    s_half_length: float
    s_half_width: float
    c_half_length: float
    c_half_width: float
    reach: float
    start_speed: float
    turn_step: float
    square: float
    maintain: int
    accelerate: int
    decelerate: int
    hard_brake: int
    left: int
    right: int


def gap_settings(critical_gap: float, speed: float, config: RoundaboutConfig) -> GapSettings:
    """The :class:`GapSettings` of a driver of these parameters on ``config`` (a ValueError if the
    config's actions lack a move the driver uses)."""
    model = shared_model(config)
    moves = _action_indices(model.controls)
    zones = model.zones  # the c-zone's and the s-zone's half length and width
    return GapSettings(
        critical_gap=critical_gap,
        speed=speed,
        dt=config.dt,
        v_max=config.v_max,
        outer_radius=config.outer_radius,
        ring=config.island_radius + config.ring_width / 2.0,
        merge=merge_angle(config),
        clearance=config.czone_length + 1.0,
        s_half_length=float(zones[2]),
        s_half_width=float(zones[3]),
        c_half_length=float(zones[0]),
        c_half_width=float(zones[1]),
        reach=math.hypot(zones[2], zones[3]) + math.hypot(zones[0], zones[1]) + 1.0,
        start_speed=float(model.controls[moves["accelerate"], 0]) * config.dt,
        turn_step=float(np.max(np.abs(model.controls[:, 1]))) * config.dt,
        square=2.0,
        **moves,
    )


class GapAcceptanceDriver:
    """Gap-acceptance drivers (see the module docstring) of any car among N in B copies
    (:class:`agents.policy.Driver`): per (copy, car) a route and a station along its path, set at
    the car's first decision after each reset (and after :meth:`reset_car`, a new car in a row of
    continuous traffic); every masked car decided in one compiled call.

    Args:
        critical_gap: the smallest time gap [s] (> 0) to a circulating car it enters in front of
            (default 4 s).
        speed: the comfortable speed [m/s] (> 0, at most the config's v_max) it drives at.

    ``yielding`` (a view attribute) flags, per decision of a car, whether it refused the gap.
    """

    view_attributes = ("yielding",)

    def __init__(self, critical_gap: float = 4.0, speed: float = 4.0):
        self.critical_gap = check_number(
            "gap-acceptance",
            "critical_gap",
            critical_gap,
            0.0,
            low_open=True,
            allowed="a time in seconds > 0",
        )
        self.speed = check_number(
            "gap-acceptance", "speed", speed, 0.0, low_open=True, allowed="a speed in m/s > 0"
        )
        self.name = "gap-acceptance"
        self.params = {"critical_gap": self.critical_gap, "speed": self.speed}
        self._config: RoundaboutConfig | None = None

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        num_envs = check_bind(config, num_envs, self.name)
        if self.speed > config.v_max:
            raise ValueError(
                f"gap-acceptance policy: speed must be at most the config's v_max = {config.v_max:g} m/s, "
                f"got speed={self.speed!r}"
            )
        self._settings = gap_settings(self.critical_gap, self.speed, config)
        self._paths = route_paths(config)
        self._config = config
        shape = (num_envs, config.n_cars)
        self._route = np.full(shape, NO_ROUTE, dtype=np.int64)
        self._station = np.zeros(shape, dtype=np.int64)
        self._yielded = np.zeros((*shape, YIELD_RECORD), dtype=bool)
        self._decisions = np.zeros(shape, dtype=np.int64)

    def _check_bound(self) -> None:
        if self._config is None:
            raise RuntimeError(f"{self.name}: used before bind(num_envs, config)")

    def reset(self, copy: int, seeds: tuple) -> None:
        self._check_bound()
        self._route[copy] = NO_ROUTE
        self._decisions[copy] = 0

    def reset_car(self, copy: int, car: int, seed) -> None:
        """A new car in row ``car`` of copy ``copy`` (continuous traffic): its own driver."""
        self._check_bound()
        self._route[copy, car] = NO_ROUTE
        self._decisions[copy, car] = 0

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        self._check_bound()
        while True:
            status = decide_cars(
                (traffic.poses, traffic.active, traffic.entry_arm, traffic.exit_arm),
                mask,
                out,
                (self._route, self._station, self._yielded, self._decisions),
                self._paths,
                self._settings,
            )
            if status == 0:
                return
            if status > 0:
                b, car = divmod(status - 1, mask.shape[1])
                arms = (int(traffic.entry_arm[b, car]), int(traffic.exit_arm[b, car]))
                raise ValueError(
                    f"{self.name}: car {car} of copy {b} has (entry arm, exit arm) = {arms}; a car needs "
                    "two different arms in 0..3"
                )
            grown = np.zeros((*self._yielded.shape[:2], 2 * self._yielded.shape[2]), dtype=bool)
            grown[:, :, : self._yielded.shape[2]] = self._yielded
            self._yielded = grown

    def view_attribute(self, name: str, copy: int, car: int):
        """``yielding``: car's flags in copy, one per decision (a list of bools)."""
        if name != "yielding":
            raise AttributeError(f"{self.name} has no view attribute {name!r}; it has {self.view_attributes}")
        if self._config is None:
            return []
        return self._yielded[copy, car, : self._decisions[copy, car]].tolist()


class GapAcceptancePolicy(DriverPolicy):
    """The gap-acceptance driver of one car (the scalar view of :class:`GapAcceptanceDriver`;
    ``critical_gap``, ``speed`` as there; ``yielding`` its flags)."""

    driver_class = GapAcceptanceDriver


# -- the compiled decision -------------------------------------------------------------------


@njit(cache=True)
def decide_cars(cars_on_road, mask, out, records, paths, s):
    """The action of every masked car, written into ``out`` int64 (B, N): ``mask`` bool (B, N);
    ``cars_on_road`` the tuple (poses float64 (B, N, 4), active bool (B, N), entry_arm and
    exit_arm int64 (B, N)) of the :class:`~roundabout_env.vector_env.VectorTraffic` arrays;
    ``records`` each car's state, updated, the tuple (route int64 (B, N): its route id, NO_ROUTE
    before its first decision; station int64 (B, N): its nearest path point; yielded bool (B, N,
    L) and decisions int64 (B, N): the flags of its decisions so far); ``paths`` the
    :class:`RoutePaths`, ``s`` the :class:`GapSettings`.

    Returns 0; −1 (nothing decided) if a masked car's record of flags is full (L decisions);
    1 + b·N + car if masked car (b, car) has no route (its arms equal, or outside 0..3)."""
    poses, active, entry_arm, exit_arm = cars_on_road
    route, station, yielded, decisions = records
    copies, cars = mask.shape
    for b in range(copies):
        for car in range(cars):
            if mask[b, car]:
                entry, leave = entry_arm[b, car], exit_arm[b, car]
                if entry < 0 or entry > 3 or leave < 0 or leave > 3 or entry == leave:
                    return 1 + b * cars + car
                if decisions[b, car] >= yielded.shape[2]:
                    return -1
    # what a decision reads of every car, computed once per copy: cos and sin of its heading,
    # whether it circulates (its centre within the outer circle) and its polar angle
    trig, angle, circulating = np.empty((cars, 2)), np.empty(cars), np.empty(cars, dtype=np.bool_)
    for b in range(copies):
        if not mask[b].any():
            continue
        for j in range(cars):
            if active[b, j] or mask[b, j]:
                trig[j, 0], trig[j, 1] = math.cos(poses[b, j, 2]), math.sin(poses[b, j, 2])
                circulating[j] = _within(poses[b, j, 0], poses[b, j, 1], s.outer_radius)
                angle[j] = math.atan2(poses[b, j, 1], poses[b, j, 0])
        for car in range(cars):
            if not mask[b, car]:
                continue
            r = entry_arm[b, car] * 4 + exit_arm[b, car]
            x, y = poses[b, car, 0], poses[b, car, 1]
            if route[b, car] != r:
                route[b, car] = r
                station[b, car] = _nearest(paths.points[r], 0, paths.length[r], x, y)
            low = max(station[b, car] - LOCATE_BEHIND, 0)
            high = min(station[b, car] + LOCATE_AHEAD, paths.length[r])
            station[b, car] = _nearest(paths.points[r], low, high, x, y)
            view = (poses[b], active[b], exit_arm[b], trig, angle, circulating)
            action, refused = _decide(view, car, r, station[b, car], paths, s)
            out[b, car] = action
            yielded[b, car, decisions[b, car]] = refused
            decisions[b, car] += 1
    return 0


@njit(cache=True)
def _within(dx, dy, distance):
    """Whether ``math.hypot(dx, dy) <= distance`` (CPython's hypot, :func:`python_hypot`; a
    component longer than ``distance`` settles it first: the hypot is at least either)."""
    if abs(dx) > distance or abs(dy) > distance:
        return False
    return python_hypot(dx, dy) <= distance


@njit(cache=True)
def _nearest(points, low, high, x, y):
    """The index in [low, high) of the path point nearest to (x, y) (the first of equals)."""
    best, least = low, np.inf
    for index in range(low, high):
        dx, dy = points[index, 0] - x, points[index, 1] - y
        distance = dx * dx + dy * dy
        if distance < least:
            best, least = index, distance
    return best


@njit(cache=True)
def _decide(view, car, r, station, paths, s):
    """(action, refused) of car ``car`` of one copy on route r at ``station``: steps 3, 2, 4, 5
    of the module docstring, in that order. ``view`` is the copy: (poses (N, 4), active (N,),
    exit_arm (N,), trig (N, 2) the cos and sin of each car's heading, angle (N,) its polar angle
    [rad], circulating bool (N,))."""
    poses, active, exit_arm, trig, angle, circulating = view
    x, y, heading, v = poses[car, 0], poses[car, 1], poses[car, 2], poses[car, 3]
    others = 0
    for j in range(poses.shape[0]):
        if j != car and active[j]:
            others += 1
    # 3. the yield at the entry (judged first, so that every decision records it)
    target = s.speed
    refused = False
    if others and station < paths.stop[r] + STOP_GRACE:
        conflict = paths.conflict[r // 4]
        for j in range(poses.shape[0]):
            if (
                j != car
                and active[j]
                and circulating[j]
                and _gap_refused(angle[j], poses[j, 3], exit_arm[j], conflict, s)
            ):
                refused = True
                break
        if refused:
            to_stop = (paths.stop[r] - station) * PATH_SPACING
            if to_stop - v * s.dt < STOP_MARGIN:
                target = 0.0
            else:
                cap = math.sqrt(2.0 * STOP_DECELERATION * (to_stop - STOP_MARGIN))
                if cap < target:
                    target = cap
    # 2. a car ahead to brake for (the soonest contact with any other car); a car at rest looks
    # ahead at the speed one step of acceleration gives, and stays at rest if that would run
    # into a car (without this a queued car crept into the one ahead of it)
    if others:
        probe = v if v > 0.0 else s.start_speed
        # a car further than both can drive in the look-ahead plus the zones' reach cannot touch
        reach = (probe + s.v_max) * s.dt * BRAKE_LOOKAHEAD_STEPS + s.reach
        soonest = 0
        for j in range(poses.shape[0]):
            if j == car or not active[j] or not _within(poses[j, 0] - x, poses[j, 1] - y, reach):
                continue
            path = (paths.points[r], paths.length[r])
            step = _steps_to_contact(poses[car], trig[car], probe, station, poses[j], trig[j], path, s)
            if step > 0 and (soonest == 0 or step < soonest):
                soonest = step
        if soonest > 0:
            return (s.hard_brake if soonest <= 2 or v == 0.0 else s.decelerate), refused
    # 4. steer by pure pursuit
    look = 1.2 * v
    if not look > 3.0:
        look = 3.0
    ahead = min(station + int(look / PATH_SPACING), paths.length[r] - 1)
    points = paths.points[r]
    error = (math.atan2(points[ahead, 1] - y, points[ahead, 0] - x) - heading + math.pi) % _TWO_PI - math.pi
    if v > 0.0 and abs(error) > s.turn_step / 2.0 and target > 0.0:
        return (s.left if error > 0 else s.right), refused
    # 5. speed
    if v < target - SPEED_BAND:
        return s.accelerate, refused
    if v > target + SPEED_BAND:
        return (s.hard_brake if v - target > 2.0 else s.decelerate), refused
    return s.maintain, refused


@njit(cache=True)
def _gap_refused(angle, ov, exit_other, conflict, s):
    """Whether the other car, circulating at polar angle ``angle`` [rad] at ov [m/s] and bound for
    arm ``exit_other``, is or will be at the conflict point (polar angle ``conflict``) within the
    critical gap."""
    to_conflict = (conflict - angle) % _TWO_PI * s.ring  # counter-clockwise arc [m]
    past_conflict = (angle - conflict) % _TWO_PI * s.ring
    if to_conflict < s.clearance or past_conflict < s.clearance:
        return True  # at the conflict point
    to_exit = (exit_other * math.pi / 2.0 - s.merge - angle) % _TWO_PI * s.ring
    if to_exit < to_conflict:
        return False  # it leaves the ring before it reaches the conflict point
    if ov > 0.5 and to_conflict < BLOCKING_UPSTREAM:
        return True
    return _time_to(to_conflict, ov, s) < s.critical_gap


@njit(cache=True)
def _time_to(distance, speed, s):
    """Time [s] a car at ``speed`` needs for ``distance`` when it accelerates at
    ASSUMED_ACCELERATION up to v_max."""
    a = ASSUMED_ACCELERATION
    to_top = s.v_max - speed
    if 0.0 > to_top:
        to_top = 0.0
    to_top = to_top / a
    reach = speed * to_top + 0.5 * a * python_pow(to_top, s.square)
    if distance >= reach:
        return to_top + (distance - reach) / s.v_max
    return (-speed + math.sqrt(speed * speed + 2.0 * a * distance)) / a


@njit(cache=True)
def _steps_to_contact(own, own_trig, v, station, other, other_trig, path, s):
    """The first of the next steps at which this car's s-zone (pose ``own``, heading of cos and
    sin ``own_trig``, driven along its path at speed v from point ``station``; ``path`` the
    (points, length) of its route) overlaps the c-zone of the other car (pose ``other``, heading
    of cos and sin ``other_trig``, driven straight on at its speed) with the other car ahead, or 0."""
    x, y = own[0], own[1]
    points, length = path
    ox, oy, ov = other[0], other[1], other[3]
    dt, last = s.dt, length - 1
    cos, sin = own_trig[0], own_trig[1]
    ocos, osin = other_trig[0], other_trig[1]
    if (ox - x) * cos + (oy - y) * sin < -1.0:
        return 0  # the other car is behind: braking would not help
    for step in range(1, BRAKE_LOOKAHEAD_STEPS + 1):
        if step == 1:
            px, py, pc, ps = x + v * dt * cos, y + v * dt * sin, cos, sin
        else:
            index = min(station + int(round(v * dt * step / PATH_SPACING)), last)
            px, py, pc, ps = points[index, 0], points[index, 1], points[index, 2], points[index, 3]
        qx, qy = ox + ov * dt * step * ocos, oy + ov * dt * step * osin
        if boxes_overlap(
            px,
            py,
            pc,
            ps,
            s.s_half_length,
            s.s_half_width,
            qx,
            qy,
            ocos,
            osin,
            s.c_half_length,
            s.c_half_width,
        ):
            return step
    return 0

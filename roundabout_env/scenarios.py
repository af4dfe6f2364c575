"""Initial conditions: seeded random encounters, named fixed ones, and hand-placed cars.

A scenario is N = ``RoundaboutConfig.n_cars`` poses (x [m], y [m], θ [rad], v [m/s]) and N routes
(entry_arm, exit_arm). Random encounters (docs/design.md section 2, docs/traffic_core.md): each car
starts on the entry lane of an arm, heading in, ``start_distance_range`` before the ring's outer
radius, at a speed drawn from ``start_speed_range``, bound for a random exit other than its own
arm; up to four cars on different arms, and with N > 4 a second car on some arms, queued at
least an s-zone length (8 m) apart from the first. Drawn independently, cars mostly chase each
other round the ring and never interact; so by default (``meet_time_window``) the start distance
of every car but car_0 is solved for so that it meets one of the cars before it. The draws are
compiled, one call per encounter for any N, on numpy's own random streams, drawn on the
generator's state array (:mod:`roundabout_env.pcg64`; :func:`random_scenario`). The small kernels
the draw calls in its loops are inlined into their callers (``inline="always"``): each call
passes the settings and encounter tuples, and numba counts a reference to every array in them
on the way in and out, which took a third of an eight-car draw (127 µs against 85 µs a draw).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from gymnasium import logger
from numba import njit

from . import pcg64
from .config import RoundaboutConfig
from .dynamics import step_pose
from .geometry import (
    ARM_NAMES,
    ENTRY_LANE,
    EXIT_LANE,
    N_ARMS,
    RING,
    RoadGeometry,
    arm_axes,
    box_corners,
    box_direction_violation,
    box_off_road,
    boxes_overlap,
    locate_point,
)
from .routes import merge_angle, reference_path


@dataclass(frozen=True)
class Scenario:
    """poses: float64 (n_cars, 4) of (x, y, θ, v); routes: ((entry_arm, exit_arm), ...)."""

    poses: np.ndarray
    routes: tuple[tuple[int, int], ...]

    def reset_options(self) -> dict:
        """The ``reset`` options that place the cars of this scenario by hand."""
        return {"initial_state": self.poses.tolist(), "routes": [list(route) for route in self.routes]}


def entry_pose(
    config: RoundaboutConfig, arm: int, distance: float, speed: float
) -> tuple[float, float, float, float]:
    """Pose on ``arm``'s entry lane centre line, ``distance`` [m] before the ring, heading in."""
    x, y, heading, speed = _entry_pose(sampler_settings(config), arm, distance, speed)
    return float(x), float(y), float(heading), float(speed)


def queue_gap(config: RoundaboutConfig) -> float:
    """The least distance [m] between the centres of two cars starting on the same entry lane:
    the s-zone length (8 m by default), so that their s-zones do not overlap."""
    return config.szone_length


class SamplerSettings(NamedTuple):
    """What the compiled sampler reads of a config (:func:`sampler_settings`).

    ranges: (distance low, high [m], speed low, high [m/s]), ``start_distance_range`` and
    ``start_speed_range``; window: ``meet_time_window`` [s], NaN for none; gap:
    :func:`queue_gap` [m]; accel: the largest acceleration of the actions [m/s²]; v_max [m/s];
    arm_length, outer_radius [m]; meetings: float64 (4, 4, 4, 4, 2), :func:`_meeting_point` of
    the routes (entry0, exit0) and (entry1, exit1) at [entry0, exit0, entry1, exit1], NaN where
    not computed yet, −1 where the routes never meet (filled as pairs of routes come up,
    :func:`_draw`); arms: float64 (4, 5), per arm the outward unit vector (u_x, u_y), the entry
    lane centre line's offset from the arm's axis (x, y) [m] and the heading in [rad].
    """

    ranges: tuple[float, float, float, float]
    window: float
    gap: float
    accel: float
    v_max: float
    arm_length: float
    outer_radius: float
    meetings: np.ndarray
    arms: np.ndarray


@lru_cache(maxsize=64)
def sampler_settings(config: RoundaboutConfig) -> SamplerSettings:
    """The :class:`SamplerSettings` of a config, built once (its meeting table fills up as
    encounters are drawn)."""
    arms = np.zeros((N_ARMS, 5))
    for arm in range(N_ARMS):
        u, n = arm_axes(arm)
        arms[arm, :2], arms[arm, 2:4] = u, n * config.lane_width / 2
        arms[arm, 4] = math.atan2(-u[1], -u[0])
    return SamplerSettings(
        ranges=(*map(float, config.start_distance_range), *map(float, config.start_speed_range)),
        window=math.nan if config.meet_time_window is None else float(config.meet_time_window),
        gap=float(queue_gap(config)),
        accel=float(max(a for a, _ in config.actions)),
        v_max=float(config.v_max),
        arm_length=float(config.arm_length),
        outer_radius=float(config.outer_radius),
        meetings=np.full((N_ARMS,) * 4 + (2,), np.nan),
        arms=arms,
    )


class Encounter(NamedTuple):
    """The arrays the compiled sampler fills, (n_cars,) each unless said.

    entries, exits: int64, each car's route (entry_arm, exit_arm); distances: float64 [m], the
    start distance before the ring (as drawn by :func:`draw_car`; once the car is placed by a
    meeting, the one solved for); speeds: float64 [m/s]; placed: int64, the cars placed, in the
    order they were (the first ones valid); waiting: int64, the cars still to place, in order;
    missing: int64 (4,), the route pair (entry0, exit0, entry1, exit1) whose meeting point a
    draw stopped at (status ``_NEEDS_MEETING``); poses: float64 (n_cars, 4), every car's entry
    pose (x, y, θ, v) once the encounter is drawn (:func:`_entry_poses`).
    """

    entries: np.ndarray
    exits: np.ndarray
    distances: np.ndarray
    speeds: np.ndarray
    placed: np.ndarray
    waiting: np.ndarray
    missing: np.ndarray
    poses: np.ndarray


def _encounter(n_cars: int) -> Encounter:
    """An :class:`Encounter` of ``n_cars`` cars, zeros (the ints one allocation, the floats
    another: the poses are a block of their own, handed out as the scenario's)."""
    ints, floats = np.zeros((5, max(n_cars, 4)), dtype=np.int64), np.zeros((2, n_cars))
    return Encounter(
        ints[0, :n_cars],
        ints[1, :n_cars],
        floats[0],
        floats[1],
        ints[2, :n_cars],
        ints[3, :n_cars],
        ints[4, :4],
        np.zeros((n_cars, 4)),
    )


@njit(cache=True)
def _entry_pose(s, arm, distance, speed):
    """(x, y, θ, v) on ``arm``'s entry lane centre line, ``distance`` [m] before the ring
    (:func:`entry_pose`, from the settings ``s``)."""
    along = s.outer_radius + distance
    axes = s.arms[arm]
    return along * axes[0] + axes[2], along * axes[1] + axes[3], axes[4], speed


@njit(cache=True)
def _entry_poses(s, e):
    """Every car's entry pose into ``e.poses``, float64 (n_cars, 4)."""
    poses = e.poses
    for car in range(e.entries.shape[0]):
        poses[car, 0], poses[car, 1], poses[car, 2], poses[car, 3] = _entry_pose(
            s, e.entries[car], e.distances[car], e.speeds[car]
        )


@njit(cache=True, inline="always")
def _integer(state, low, high):
    """``Generator.integers(low, high)`` (int64, ``high − low`` at most 2³²) as numpy draws it on
    the PCG64 state array ``state``: ``low`` without a draw when the range holds one value, else
    Lemire's rejection on 32-bit outputs (:func:`roundabout_env.pcg64.bounded`)."""
    if high - low == 1:
        return low
    return low + np.int64(pcg64.bounded(state, high - low - 1))


@njit(cache=True, inline="always")
def draw_car(state, s, entry):
    """(exit_arm, start distance [m], start speed [m/s]) of a car entering from arm ``entry``: an
    exit other than its own arm, a distance and a speed uniform in ``s.ranges`` (the draws of
    ``numpy.random.Generator`` ``integers`` and ``uniform``, in this order)."""
    exit_arm = (entry + _integer(state, 1, N_ARMS)) % N_ARMS
    distance = pcg64.uniform(state, s.ranges[0], s.ranges[1])
    speed = pcg64.uniform(state, s.ranges[2], s.ranges[3])
    return exit_arm, distance, speed


@njit(cache=True, inline="always")
def _redraw(state, s, e, car):
    """Draw car ``car``'s exit, distance and speed again (:func:`draw_car`)."""
    e.exits[car], e.distances[car], e.speeds[car] = draw_car(state, s, e.entries[car])


@njit(cache=True)
def _choose_arms(state, count, out):
    """``count`` different arms into ``out[:count]``: ``Generator.choice(N_ARMS, size=count,
    replace=False)``, as numpy draws it for so small a population (Floyd's algorithm, then a
    shuffle; tests/fixtures replays encounters drawn by numpy itself)."""
    for filled, top in enumerate(range(N_ARMS - count, N_ARMS)):
        value = _integer(state, 0, top + 1)
        for earlier in range(filled):
            if out[earlier] == value:
                value = top
                break
        out[filled] = value
    for i in range(count - 1, 0, -1):
        j = _integer(state, 0, i + 1)
        out[i], out[j] = out[j], out[i]


@njit(cache=True)
def _draw_entries(state, entries):
    """The entry arms of ``len(entries)`` cars into ``entries``: different arms for the first
    four, and with more than four cars the fifth and later cars on different arms again (so at
    most two per arm)."""
    n_cars = entries.shape[0]
    _choose_arms(state, min(n_cars, N_ARMS), entries)
    if n_cars > N_ARMS:
        _choose_arms(state, n_cars - N_ARMS, entries[N_ARMS:])


@njit(cache=True)
def _queued_apart(entries, distances, gap) -> bool:
    """Is every car at least ``gap`` [m] from every earlier car on its entry lane?"""
    for car in range(entries.shape[0]):
        for other in range(car):
            if entries[other] == entries[car] and abs(distances[car] - distances[other]) < gap:
                return False
    return True


@njit(cache=True, inline="always")
def _queue(e, placed, car):
    """float64 (k,): the start distances [m] of the ``placed`` cars on ``car``'s entry lane."""
    queued = np.empty(placed.shape[0])
    count = 0
    for other in placed:
        if e.entries[other] == e.entries[car]:
            queued[count] = e.distances[other]
            count += 1
    return queued[:count]


@njit(cache=True, inline="always")
def _apart(distance, queued, gap) -> bool:
    """Is a start ``distance`` [m] at least ``gap`` from each of the ``queued`` ones?"""
    for other in queued:
        if abs(distance - other) < gap:
            return False
    return True


#: How often a car after car_1 draws its exit and speed again to meet one of the cars placed.
LATER_CAR_TRIES = 20
#: How often :func:`random_scenario` draws car_0's and car_1's routes before it gives up.
ENCOUNTER_TRIES = 1000
#: Statuses of the sampler: an encounter drawn, the tries used up, a meeting point needed (its
#: routes in ``Encounter.missing``), the later cars could not join (draw the encounter again).
_DRAWN, _EXHAUSTED, _NEEDS_MEETING, _REDRAW = 0, 1, 2, 3
#: What :func:`_join` and :func:`_join_pair` return instead of a car: none could join, or a
#: meeting point is needed.
_NO_CAR, _NO_MEETING_YET = -1, -2


@njit(cache=True, inline="always")
def _meeting(s, e, car0, car1):
    """(arc length along car0's route, along car1's) [m] of the two cars' meeting point
    (:func:`_meeting_point`; −1 where the routes never meet), NaN with the route pair written to
    ``e.missing`` where it is not in ``s.meetings`` yet."""
    e0, x0, e1, x1 = e.entries[car0], e.exits[car0], e.entries[car1], e.exits[car1]
    meeting0, meeting1 = s.meetings[e0, x0, e1, x1]
    if math.isnan(meeting0):
        e.missing[0], e.missing[1], e.missing[2], e.missing[3] = e0, x0, e1, x1
    return meeting0, meeting1


@njit(cache=True)
def _first_pair(state, s, e, tries):
    """Draw encounters until one is accepted, at most ``tries``: the entries, then every car's
    exit, distance and speed (:func:`draw_car`), then, with a window and two cars or more, the
    offset [s] in ±window and car_1's start distance so that it meets car_0
    (:func:`meeting_distance`; a draw in which it cannot is drawn again). Without a window a
    draw is accepted when queued cars are ``s.gap`` apart. Fills ``e``'s entries, exits,
    distances and speeds and returns (status, tries used); ``_NEEDS_MEETING`` stops at the
    draw that needs a meeting point not known yet."""
    n_cars = e.entries.shape[0]
    for attempt in range(tries):
        _draw_entries(state, e.entries)
        for car in range(n_cars):
            _redraw(state, s, e, car)
        if math.isnan(s.window):
            if _queued_apart(e.entries, e.distances, s.gap):
                return _DRAWN, attempt + 1
            continue
        if n_cars == 1:
            return _DRAWN, attempt + 1
        offset = pcg64.uniform(state, -s.window, s.window)
        meeting = _meeting(s, e, 0, 1)
        if math.isnan(meeting[0]):
            return _NEEDS_MEETING, attempt
        if meeting[0] < 0.0:
            continue
        distance1 = meeting_distance(s, meeting, e.distances[0], e.speeds[0], e.speeds[1], offset)
        if not math.isnan(distance1):
            e.distances[1] = distance1
            return _DRAWN, attempt + 1
    return _EXHAUSTED, tries


@njit(cache=True, inline="always")
def _allowed_starts(s, queued):
    """float64 (k, 2): the start distances [m] in ``s.ranges`` at least ``s.gap`` from each of
    the ``queued`` ones, as disjoint increasing (low, high) intervals."""
    allowed = np.empty((queued.shape[0] + 1, 2))
    allowed[0, 0], allowed[0, 1] = s.ranges[0], s.ranges[1]
    count = 1
    for other in queued:
        pieces = np.empty_like(allowed)
        kept = 0
        for low, high in allowed[:count]:
            for piece_low, piece_high in ((low, min(high, other - s.gap)), (max(low, other + s.gap), high)):
                if piece_high > piece_low:
                    pieces[kept, 0], pieces[kept, 1] = piece_low, piece_high
                    kept += 1
        allowed, count = pieces, kept
    return allowed[:count]


@njit(cache=True, inline="always")
def _meeting_offsets(s, meeting, start0, speed0, speed1, allowed, offsets):
    """The offsets [s] in ±``s.window`` for which :func:`meeting_distance` (meeting point
    ``meeting``, the placed car ``start0`` [m] out at ``speed0`` [m/s], the joining car at
    ``speed1``) gives a start distance in the ``allowed`` intervals (:func:`_allowed_starts`),
    as disjoint (low, high) intervals written to ``offsets[:k]`` (as long as ``allowed``);
    returns k. The distance grows with the offset (a later arrival is a start further out), so
    each allowed interval of distances maps to one interval of offsets."""
    to_go0 = meeting[0] - (s.arm_length - start0)
    if meeting[0] < 0.0 or to_go0 <= 0:
        return 0
    arrival0 = _travel_time(to_go0, speed0, s.accel, s.v_max)
    count = 0
    for low, high in allowed:
        # the distance to cover up to the meeting point, from a start ``low`` .. ``high`` out
        cover_low = max(meeting[1] - s.arm_length + low, 0.0)
        cover_high = meeting[1] - s.arm_length + high
        if cover_high <= cover_low:
            continue
        first = max(_travel_time(cover_low, speed1, s.accel, s.v_max) - arrival0, -s.window)
        last = min(_travel_time(cover_high, speed1, s.accel, s.v_max) - arrival0, s.window)
        if last > first:
            offsets[count, 0], offsets[count, 1] = first, last
            count += 1
    return count


@njit(cache=True, inline="always")
def _pick_offset(state, offsets):
    """An offset [s] uniform over the (low, high) intervals ``offsets`` (one ``uniform`` draw
    over their total length, then the interval it falls in); NaN, and nothing drawn, if they
    are empty."""
    total = 0.0
    for low, high in offsets:
        total += high - low
    if total <= 0.0:
        return math.nan
    pick = pcg64.uniform(state, 0.0, total)
    low = high = 0.0
    for low, high in offsets:
        if pick <= high - low:
            break
        pick -= high - low
    return min(low + pick, high)


@njit(cache=True, inline="always")
def _shuffled(state, cars, out):
    """``cars`` (int64) in a random order, written to ``out`` (as long) and returned:
    ``Generator.permutation(cars)`` as numpy draws it (Fisher–Yates from the last element down,
    each index by ``random_interval``, the masked rejection numpy's shuffle uses:
    :func:`roundabout_env.pcg64.interval`)."""
    out[:] = cars
    for i in range(out.shape[0] - 1, 0, -1):
        j = np.int64(pcg64.interval(state, i))
        out[i], out[j] = out[j], out[i]
    return out


@njit(cache=True)
def _join(state, s, e, placed, waiting):
    """The car of ``waiting`` (int64 car indices) placed so that it meets one of the ``placed``
    ones (its distance written to ``e.distances``), or ``_NO_CAR`` if none can (``_NO_MEETING_YET``:
    a meeting point is needed). The waiting cars are tried in a random order; each tries the
    placed cars in a random order, and for each, draws its offset [s] uniformly among the
    offsets in ±window that give a start distance in range at least ``s.gap`` from the placed
    cars on its entry lane (:func:`_meeting_offsets`); with none, it draws its exit and speed
    again (:func:`draw_car`), up to LATER_CAR_TRIES times. (Drawing the offset as car_1 does and
    rejecting, most cars after the third fail, and encounters of four or more cars would almost
    never be accepted.)"""
    partners = np.empty_like(placed)
    for car in _shuffled(state, waiting, np.empty_like(waiting)):
        queued = _queue(e, placed, car)
        allowed = _allowed_starts(s, queued)
        offsets = np.empty_like(allowed)
        for _ in range(LATER_CAR_TRIES):
            for partner in _shuffled(state, placed, partners):
                meeting = _meeting(s, e, partner, car)
                if math.isnan(meeting[0]):
                    return _NO_MEETING_YET
                start0, speed0 = e.distances[partner], e.speeds[partner]
                count = _meeting_offsets(s, meeting, start0, speed0, e.speeds[car], allowed, offsets)
                offset = _pick_offset(state, offsets[:count])
                if math.isnan(offset):
                    continue
                distance = meeting_distance(s, meeting, start0, speed0, e.speeds[car], offset)
                if not math.isnan(distance) and _apart(distance, queued, s.gap):
                    e.distances[car] = distance
                    return car
            _redraw(state, s, e, car)
    return _NO_CAR


@njit(cache=True, inline="always")
def _without(cars, count, car):
    """Remove ``car`` from ``cars[:count]``, keeping the order; returns the new count."""
    at = 0
    while cars[at] != car:
        at += 1
    cars[at : count - 1] = cars[at + 1 : count].copy()
    return count - 1


@njit(cache=True)
def _join_pair(state, s, e, n_placed, n_waiting):
    """Place two of the ``n_waiting`` waiting cars, on different arms, that meet each other,
    when no waiting car can meet a placed one: the first at its drawn start distance (drawn
    again, up to LATER_CAR_TRIES times, until it is ``s.gap`` from the placed cars on its lane),
    the second joining it as in :func:`_join`. Appends both to ``e.placed`` and removes them
    from ``e.waiting``; returns the first, or ``_NO_CAR`` if no pair could (``_NO_MEETING_YET``)."""
    waiting = e.waiting[:n_waiting]
    for first in _shuffled(state, waiting, np.empty_like(waiting)):
        queued = _queue(e, e.placed[:n_placed], first)
        for _ in range(LATER_CAR_TRIES):
            if _apart(e.distances[first], queued, s.gap):
                break
            _redraw(state, s, e, first)
        else:
            continue
        partners = waiting[(waiting != first) & (e.entries[waiting] != e.entries[first])]
        if partners.shape[0] == 0:
            continue
        e.placed[n_placed] = first
        joined = _join(state, s, e, e.placed[: n_placed + 1], partners)
        if joined == _NO_MEETING_YET:
            return joined
        if joined >= 0:
            e.placed[n_placed + 1] = joined
            _without(e.waiting, _without(e.waiting, n_waiting, first), joined)
            return first
    return _NO_CAR


@njit(cache=True)
def _join_later_cars(state, s, e):
    """Place car_2 and later, car_0 and car_1 being placed: one at a time (:func:`_join`) or,
    when none can join, two at a time (:func:`_join_pair`). Returns ``_DRAWN``, ``_REDRAW`` if
    some car could not join, or ``_NEEDS_MEETING``."""
    n_cars = e.entries.shape[0]
    e.placed[0], e.placed[1] = 0, 1
    e.waiting[: n_cars - 2] = np.arange(2, n_cars)
    n_placed, n_waiting = 2, n_cars - 2
    while n_waiting > 0:
        car = _join(state, s, e, e.placed[:n_placed], e.waiting[:n_waiting])
        if car >= 0:
            e.placed[n_placed] = car
            n_placed, n_waiting = n_placed + 1, _without(e.waiting, n_waiting, car)
            continue
        if car == _NO_CAR:
            car = _join_pair(state, s, e, n_placed, n_waiting)
        if car == _NO_MEETING_YET:
            return _NEEDS_MEETING
        if car == _NO_CAR:
            return _REDRAW
        n_placed, n_waiting = n_placed + 2, n_waiting - 2
    return _DRAWN


@njit(cache=True)
def _draw_encounter(state, s, e):
    """Draw a whole encounter into ``e`` (:func:`random_scenario`): car_0 and car_1
    (:func:`_first_pair`), then with a window the later cars (:func:`_join_later_cars`), the
    whole encounter drawn again when they cannot join; ENCOUNTER_TRIES draws of the first pair
    in all; the cars' entry poses once drawn (:func:`_entry_poses`). Returns ``_DRAWN``,
    ``_EXHAUSTED`` or ``_NEEDS_MEETING``."""
    tries = ENCOUNTER_TRIES
    while tries > 0:
        status, used = _first_pair(state, s, e, tries)
        if status != _DRAWN:
            return status
        tries -= used
        if not math.isnan(s.window) and e.entries.shape[0] > 2:
            status = _join_later_cars(state, s, e)
            if status == _NEEDS_MEETING:
                return status
            if status == _REDRAW:
                continue
        _entry_poses(s, e)
        return _DRAWN
    return _EXHAUSTED


def _draw(config: RoundaboutConfig, s: SamplerSettings, state: np.ndarray, e: Encounter) -> bool:
    """:func:`_draw_encounter` with the config's settings on the PCG64 state array ``state``,
    computing each meeting point it needs: the state is put back to where it was and the
    encounter drawn again, which repeats the same draws up to that point (the meeting points only
    decide between draws, they are not drawn), so the encounter is the one drawn with every
    meeting point known. A config needs at most 144 meeting points (12 × 12 routes), each
    computed once. True if an encounter was drawn, False if the tries were used up."""
    start = state.copy()
    while True:
        status = _draw_encounter(state, s, e)
        if status != _NEEDS_MEETING:
            return status == _DRAWN
        pair = tuple(int(arm) for arm in e.missing)
        meeting = _meeting_point(config, pair[:2], pair[2:])
        s.meetings[pair] = (-1.0, -1.0) if meeting is None else meeting
        state[:] = start


def random_scenario(config: RoundaboutConfig, rng: np.random.Generator) -> Scenario:
    """``config.n_cars`` cars on entry lanes (:func:`_draw_entries`), random exits, distances and
    speeds; cars on the same entry lane at least :func:`queue_gap` apart.

    With ``config.meet_time_window`` set, the start distance of every car but car_0 is not drawn
    but solved for, so that each car would reach the first point its route shares with some other
    car's within the window of that car. car_1 meets car_0 (:func:`meeting_distance` with an
    offset drawn in the window; a draw in which it cannot is drawn again: with two cars this is
    the rule as it always was). The later cars then join one at a time, each meeting one of the
    cars already placed (:func:`_join`): the next to join is the first, in a random order, that
    can, each drawing its own exit and speed again up to LATER_CAR_TRIES times; if none can, two
    waiting cars that meet each other join as a pair (:func:`_join_pair`), and if no pair can
    either, the whole encounter is drawn again. Without the window the distances are drawn, and
    drawn again until queued cars are apart.

    Every draw is compiled (:func:`_draw_encounter`, the entry poses included) on the state of
    ``rng``'s PCG64 bit generator (:func:`roundabout_env.pcg64.load`, then ``store``d back; a
    TypeError for any other bit generator), with numpy's algorithms: the same encounters, and the
    same generator state afterwards, as when the joins were Python and drew on the Generator
    itself (tests/test_scenario_sampler.py holds 9,830 seeds to digests recorded then).
    RuntimeError if ENCOUNTER_TRIES draws of car_0 and car_1 give no encounter.
    """
    s, e, state = sampler_settings(config), _encounter(config.n_cars), pcg64.load(rng)
    drawn = _draw(config, s, state, e)
    pcg64.store(rng, state)
    if not drawn:
        raise RuntimeError(
            f"could not draw an encounter of {config.n_cars} cars in {ENCOUNTER_TRIES} tries; widen "
            "start_distance_range or meet_time_window"
        )
    return Scenario(e.poses, tuple(zip(e.entries.tolist(), e.exits.tolist())))


@njit(cache=True, inline="always")
def _travel_time(distance: float, speed: float, accel: float, v_max: float) -> float:
    """Time [s] to cover ``distance`` [m] from ``speed``, accelerating at ``accel`` up to v_max."""
    ramp_time = (v_max - speed) / accel
    ramp_distance = speed * ramp_time + 0.5 * accel * ramp_time**2
    if distance <= ramp_distance:
        return (-speed + math.sqrt(speed**2 + 2 * accel * distance)) / accel
    return ramp_time + (distance - ramp_distance) / v_max


@njit(cache=True, inline="always")
def _travel_distance(time: float, speed: float, accel: float, v_max: float) -> float:
    """Distance [m] covered in ``time`` [s] from ``speed``, accelerating at ``accel`` up to v_max."""
    ramp_time = min(time, (v_max - speed) / accel)
    return speed * ramp_time + 0.5 * accel * ramp_time**2 + v_max * (time - ramp_time)


@lru_cache(maxsize=1024)  # 12 x 12 route pairs per config
def _meeting_point(
    config: RoundaboutConfig, route0: tuple[int, int], route1: tuple[int, int]
) -> tuple[float, float] | None:
    """Arc lengths [m], from each reference path's start at the arm's end, of the earliest pair
    of points of the two paths closer than a c-zone width; None if the paths never come close."""
    paths = [reference_path(config, *route)[::10] for route in (route0, route1)]
    lengths = [np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]) for p in paths]
    gaps = np.linalg.norm(paths[0][:, None, :] - paths[1][None, :, :], axis=2)
    close = np.argwhere(gaps < config.czone_width)
    if len(close) == 0:
        return None
    i, j = close[np.argmin(lengths[0][close[:, 0]] + lengths[1][close[:, 1]])]
    return float(lengths[0][i]), float(lengths[1][j])


@njit(cache=True, inline="always")
def meeting_distance(s, meeting, distance0, speed0, speed1, offset):
    """The start distance before the ring [m] of a car starting at ``speed1`` [m/s] such that it
    reaches the meeting point ``meeting`` of two routes (arc lengths along the first, along the
    second [m], :func:`_meeting_point`) ``offset`` [s] after a car on the first route that
    starts ``distance0`` [m] out at ``speed0`` (both accelerating to v_max); NaN if that
    distance is outside ``start_distance_range`` (``s.ranges``) or the first car has passed the
    point. (With two cars, car_1's distance against car_0.)"""
    # A reference path starts at the arm's end, arm_length + d before a car that starts d out.
    to_go0 = meeting[0] - (s.arm_length - distance0)
    if to_go0 <= 0:
        return math.nan
    arrival = _travel_time(to_go0, speed0, s.accel, s.v_max) + offset
    if arrival <= 0:
        return math.nan
    distance1 = s.arm_length - (meeting[1] - _travel_distance(arrival, speed1, s.accel, s.v_max))
    return distance1 if s.ranges[0] <= distance1 <= s.ranges[1] else math.nan


def fig3_scenario(config: RoundaboutConfig, rng: np.random.Generator) -> Scenario:
    """The paper's Fig. 3 set-up: one initial condition where the ego (car_0, from the south,
    bound north) and the opponent (car_1, from the east, bound west) meet where car_1 enters the
    ring. Chosen by a grid search over start distances and speeds, in the default config
    (``python benchmarks/scenario_search.py``), so that the adaptive controller passes first
    against a type-1 opponent and yields, then goes, against a type-2 one (tests/test_level_k.py
    holds it to that). A two-car scenario: ValueError for any other ``n_cars``."""
    _check_cars("fig3", config, (2,))
    poses = [entry_pose(config, 3, 8.0, 3.5), entry_pose(config, 0, 19.0, 2.0)]
    return Scenario(np.array(poses), ((3, 1), (0, 2)))


#: Where a disturbed car may start: on the ring (between the island and the outer circle) or in an
#: arm's mouth (the circulating area beyond the outer circle, before the arm's lanes begin).
DISTURBED_REGIONS = ("ring", "mouth")
#: Speeds of a disturbed car [m/s]: at 2.5 m/s a hard stop takes 2 steps and 0.94 m.
DISTURBED_SPEED_RANGE = (0.0, 2.5)
#: Largest angle between a disturbed car's heading and the counter-clockwise direction [deg].
DISTURBED_HEADING_SPREAD_DEG = 60.0


@lru_cache(maxsize=8)
def _road(config: RoundaboutConfig) -> RoadGeometry:
    """The road of a config, built once (the hand-placed start checks and the disturbed draws
    run at every reset)."""
    return RoadGeometry(config)


def parked_pose(config: RoundaboutConfig, arm: int) -> tuple[float, float, float, float]:
    """A car at rest on ``arm``'s exit lane, halfway between its objective point and the arm's
    end, heading out: it has passed its objective and leaves the road at the first step."""
    u, n = arm_axes(arm)
    along = config.outer_radius + (config.exit_reference_distance + config.arm_length) / 2.0
    x, y = along * u - n * config.lane_width / 2
    return float(x), float(y), math.atan2(u[1], u[0]), 0.0


def disturbed_region(config: RoundaboutConfig, x: float, y: float) -> str:
    """ "ring" or "mouth" for a point (x, y) [m] of the circulating area: the ring is within the
    outer circle, the mouths (and the rounded corners beside them) beyond it."""
    return "ring" if math.hypot(x, y) <= config.outer_radius else "mouth"


def _routes_over(config: RoundaboutConfig, angle: float) -> list[tuple[int, int]]:
    """The (entry, exit) routes a car at polar ``angle`` [rad] can still follow heading along the
    circulation: those whose counter-clockwise sweep from the entry arm's axis to the start of
    the exit turn (:func:`~roundabout_env.routes.merge_angle` before the exit arm) contains it."""
    routes = []
    for entry in range(N_ARMS):
        past_entry = (angle - entry * math.pi / 2) % (2 * math.pi)
        for turn in range(1, N_ARMS):
            if past_entry < turn * math.pi / 2 - merge_angle(config):
                routes.append((entry, (entry + turn) % N_ARMS))
    return routes


def _stops_on_road(config: RoundaboutConfig, road: RoadGeometry, pose) -> bool:
    """Does a hard stop from ``pose`` (x, y, θ, v) keep the c-zone on the road at every step?
    (eq. (1) moves the car with its old speed first, so a car too close to a kerb has no choice.)"""
    brake = min(a for a, _ in config.actions)
    x, y, heading, speed = pose
    while speed > 0.0:
        x, y, heading, speed = step_pose(x, y, heading, speed, brake, 0.0, config.dt, config.v_max)
        if box_off_road(x, y, heading, config.czone_length / 2, config.czone_width / 2, road.table):
            return False
    return True


def disturbed_scenario(
    config: RoundaboutConfig,
    rng: np.random.Generator,
    region: str | None = None,
    speed_range: tuple[float, float] = DISTURBED_SPEED_RANGE,
) -> Scenario:
    """car_0 at a random on-road state of the circulating area, car_1 parked out of the way.

    The position is uniform over the ``region`` (one of DISTURBED_REGIONS; None: uniform over
    the whole circulating area, ring and mouths, by area); the heading within
    DISTURBED_HEADING_SPREAD_DEG of the counter-clockwise tangent there; the speed uniform in
    ``speed_range`` [m/s]; the route one of those that pass
    the car's polar angle before their exit turn begins (a car past its exit turn would have to
    go round again, which a route does not do). States whose c-zone is off the road or
    violates φ5 (crosses a marking, overlaps another exit lane, drives the wrong way), or from
    which even a hard stop runs the c-zone off the road, are drawn again. car_1 is parked by
    :func:`parked_pose` on the arm opposite car_0's exit (its route ends there), so it cannot be
    in car_0's way. With ``n_cars = 1`` there is only car_0 (the draws are the same); other
    ``n_cars`` are a ValueError.
    """
    _check_cars("disturbed", config, (1, 2))
    if region is not None and region not in DISTURBED_REGIONS:
        raise ValueError(f"region must be one of {DISTURBED_REGIONS} or None, got {region!r}")
    road = _road(config)
    reach = road.lane_start
    hl, hw = config.czone_length / 2, config.czone_width / 2
    spread = math.radians(DISTURBED_HEADING_SPREAD_DEG)
    for _ in range(100_000):
        x, y = rng.uniform(-reach, reach, 2)
        if locate_point(x, y, road.table)[0] != RING or region not in (None, disturbed_region(config, x, y)):
            continue
        angle = math.atan2(y, x)
        heading = angle + math.pi / 2 + rng.uniform(-spread, spread)
        routes = _routes_over(config, angle)
        entry, exit_arm = routes[int(rng.integers(len(routes)))]
        if box_off_road(x, y, heading, hl, hw, road.table):
            continue
        if box_direction_violation(x, y, heading, hl, hw, exit_arm, road.table):
            continue
        speed = float(rng.uniform(*speed_range))
        if not _stops_on_road(config, road, (x, y, heading, speed)):
            continue
        car_0 = (float(x), float(y), float((heading + math.pi) % (2 * math.pi) - math.pi), speed)
        if config.n_cars == 1:
            return Scenario(np.array([car_0]), ((entry, exit_arm),))
        parked_arm = (exit_arm + 2) % N_ARMS
        poses = [car_0, parked_pose(config, parked_arm)]
        return Scenario(np.array(poses), ((entry, exit_arm), ((parked_arm + 1) % N_ARMS, parked_arm)))
    raise RuntimeError(f"could not draw a disturbed state ({region or 'anywhere'}) in 100000 tries")


def _check_cars(name: str, config: RoundaboutConfig, allowed: tuple[int, ...]) -> None:
    if config.n_cars not in allowed:
        raise ValueError(
            f"scenario {name!r} places {' or '.join(map(str, allowed))} car(s), but "
            f"n_cars = {config.n_cars}; use the 'random' scenario or 'initial_state' for other "
            "numbers of cars"
        )


#: Named scenarios for ``reset(options={"scenario": NAME})``.
SCENARIOS: dict[str, Callable[[RoundaboutConfig, np.random.Generator], Scenario]] = {
    "random": random_scenario,
    "fig3": fig3_scenario,
    "disturbed": disturbed_scenario,
}


def _count_word(n: int) -> str:
    words = ("no", "one", "two", "three", "four", "five", "six", "seven", "eight")
    return words[n] if n < len(words) else str(n)


def _as_route(item, car: int) -> tuple[int, int]:
    if not isinstance(item, (tuple, list)) or len(item) != 2:
        raise ValueError(
            f"routes[{car}] must be an (entry_arm, exit_arm) pair of arm indices 0..3, got {item!r}"
        )
    pair = []
    for value in item:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < N_ARMS:
            raise ValueError(f"routes[{car}] = {item!r}: arms must be ints 0..3 (east, north, west, south)")
        pair.append(int(value))
    if pair[0] == pair[1]:
        raise ValueError(f"routes[{car}] = {item!r}: the exit arm must differ from the entry arm")
    return pair[0], pair[1]


def nearest_entry_arm(x: float, y: float) -> int:
    """The arm whose axis is nearest to the direction of (x, y) from the centre."""
    return int(round(math.atan2(y, x) / (math.pi / 2))) % N_ARMS


def _arm(arm: int) -> str:
    return f"arm {arm} ({ARM_NAMES[arm]})"


def _off_route(road: RoadGeometry, x: float, y: float, route: tuple[int, int]) -> str | None:
    """Why a car whose centre is at (x, y) [m], on the road, does not start on its ``route``, or
    None if it does. A car starts on its route when its centre is on the route's entry lane, on
    its exit lane (also beyond the objective point: the car has already arrived), or in the
    circulating area (ring, mouths, flares) within the sweep the route drives: counter-clockwise
    from the entry arm's axis to the exit arm's, widened by π/4 at both ends to take in the two
    arms' mouths (so a route that turns three quarters covers the whole ring)."""
    entry, exit_arm = route
    region, arm = locate_point(x, y, road.table)
    if region == ENTRY_LANE and arm != entry:
        return f"is on the entry lane of {_arm(arm)}, but its route {route} enters from {_arm(entry)}"
    if region == EXIT_LANE and arm != exit_arm:
        return f"is on the exit lane of {_arm(arm)}, but its route {route} leaves by {_arm(exit_arm)}"
    if region == RING:
        past_entry = (math.atan2(y, x) - entry * math.pi / 2 + math.pi / 4) % (2 * math.pi) - math.pi / 4
        sweep = ((exit_arm - entry) % N_ARMS) * math.pi / 2
        if past_entry > sweep + math.pi / 4:
            return (
                f"is on the ring at {math.degrees(math.atan2(y, x)):.0f}°, where its route {route} "
                f"from {_arm(entry)} to {_arm(exit_arm)} does not go (it drives counter-clockwise "
                f"from {entry * 90}° to {exit_arm * 90}°)"
            )
    return None


def start_problems(
    config: RoundaboutConfig, poses: np.ndarray, routes: tuple[tuple[int, int], ...]
) -> list[str]:
    """What makes hand-placed cars an invalid start, one line per problem (empty if none): a
    car's c-zone off the road (on the island, over a kerb, beyond an arm's end), a car not on
    its route (:func:`_off_route`), or the c-zones of two cars overlapping."""
    road = _road(config)
    hl, hw = config.czone_length / 2, config.czone_width / 2
    problems = []
    for car, ((x, y, heading, _), route) in enumerate(zip(poses, routes)):
        where = f"car_{car} at ({x:.2f}, {y:.2f})"
        if box_off_road(x, y, heading, hl, hw, road.table):
            from shapely.geometry import Polygon

            on_island = road.island_polygon.intersects(Polygon(box_corners(x, y, heading, hl, hw)))
            problems.append(
                f"{where}: its c-zone {'overlaps the central island' if on_island else 'is off the road'}"
            )
            continue
        reason = _off_route(road, x, y, route)
        if reason is not None:
            problems.append(f"{where} {reason}")
    for a in range(len(poses)):
        for b in range(a + 1, len(poses)):
            (x0, y0, h0, _), (x1, y1, h1, _) = poses[a], poses[b]
            c0, s0, c1, s1 = math.cos(h0), math.sin(h0), math.cos(h1), math.sin(h1)
            if boxes_overlap(x0, y0, c0, s0, hl, hw, x1, y1, c1, s1, hl, hw):
                problems.append(
                    f"the c-zones of car_{a} and car_{b} overlap (the cars would start in a collision)"
                )
    return problems


def scenario_from_options(
    config: RoundaboutConfig, options: dict | None, rng: np.random.Generator
) -> Scenario:
    """Resolve ``reset`` options into a Scenario, or raise a ValueError naming the bad option.

    Options: ``{"scenario": NAME}`` (one of SCENARIOS; default "random"), or
    ``{"initial_state": [[x, y, θ, v], ...], "routes": [(entry_arm, exit_arm), ...]}``, one row
    per car (``config.n_cars`` rows each).
    Without routes, a hand-placed car enters from the arm nearest to it and leaves by the
    opposite one. Hand-placed cars must be a valid start (:func:`start_problems`: each c-zone on
    the road, each car on its route, the c-zones apart) unless ``"allow_invalid_start": True``
    (for tests that want to start in a collision or off the road).
    """
    if options is None:
        options = {}
    if not isinstance(options, dict):
        raise TypeError(f"reset options must be a dict or None, got {type(options).__name__}")
    known = {"scenario", "initial_state", "routes", "allow_invalid_start"}
    unknown = set(options) - known
    if unknown:
        # Not an error: PettingZoo's own API test resets with an unrelated option.
        logger.warn(f"ignoring unknown reset option(s) {sorted(unknown)}; this env reads {sorted(known)}")
    if "initial_state" not in options:
        for needs_state in ("routes", "allow_invalid_start"):
            if needs_state in options:
                raise ValueError(f"reset option {needs_state!r} needs 'initial_state' beside it")
        name = options.get("scenario", "random")
        if not isinstance(name, str) or name not in SCENARIOS:
            raise ValueError(f"unknown scenario {name!r}; known scenarios: {sorted(SCENARIOS)}")
        return SCENARIOS[name](config, rng)
    if "scenario" in options:
        raise ValueError("give either reset option 'scenario' or 'initial_state', not both")
    allow_invalid = options.get("allow_invalid_start", False)
    if not isinstance(allow_invalid, bool):
        raise ValueError(f"reset option 'allow_invalid_start' must be True or False, got {allow_invalid!r}")
    n_cars = config.n_cars
    rows = f"one [x, y, θ, v] row per car, n_cars = {n_cars}"
    try:
        poses = np.array(options["initial_state"], dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"initial_state must be numbers shaped ({n_cars}, 4), {rows}: {error}") from None
    if poses.shape != (n_cars, 4):
        raise ValueError(f"initial_state must have shape ({n_cars}, 4), {rows}; got shape {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise ValueError(f"initial_state must be finite, got {poses.tolist()}")
    limit = config.outer_radius + config.arm_length
    for car, (x, y, _, v) in enumerate(poses):
        if abs(x) > limit or abs(y) > limit:
            raise ValueError(
                f"initial_state[{car}] position ({x}, {y}) is outside the map; |x| and |y| must be <= {limit}"
            )
        if not 0.0 <= v <= config.v_max:
            raise ValueError(f"initial_state[{car}] speed {v} is out of range; allowed [0, {config.v_max}]")
    poses[:, 2] = (poses[:, 2] + math.pi) % (2 * math.pi) - math.pi
    if "routes" in options:
        routes = options["routes"]
        if not isinstance(routes, (tuple, list)) or len(routes) != n_cars:
            raise ValueError(
                f"routes must be {_count_word(n_cars)} (entry_arm, exit_arm) pairs, one per car "
                f"(n_cars = {n_cars}), got {routes!r}"
            )
        pairs = tuple(_as_route(item, car) for car, item in enumerate(routes))
    else:
        entries = [nearest_entry_arm(x, y) for x, y, _, _ in poses]
        pairs = tuple((entry, (entry + 2) % N_ARMS) for entry in entries)
    problems = [] if allow_invalid else start_problems(config, poses, pairs)
    if problems:
        raise ValueError(
            f"initial_state is not a valid start: {'; '.join(problems)}. Place the cars apart, on the "
            "road and on their routes, or pass reset option 'allow_invalid_start': True to start there anyway"
        )
    return Scenario(poses, pairs)

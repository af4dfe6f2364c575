"""The network input: the traffic state X as the ego sees it, as a fixed-length feature vector.

X holds, for both cars, the pose (x, y, θ, v) and the objective (entry arm, exit arm, the route
and the index of its current reference point), read from the ego's info dict (``state``,
``active``, ``objective``); the observation vector carries the same information less the route
index, so the info is what the features are built from.

The roundabout is four-fold symmetric, so the state is first rotated by a multiple of 90° that
takes the ego's entry arm onto the east arm ("canonical frame"); arms are then counted relative to
the ego's entry arm. The vector is two *tokens* of :data:`TOKEN_SIZE` values, one per car (ego
first, then the opponent), each the car's own view of the state:

=====  =====================================================================================
index  value (car c, other car o; lengths in metres, scaled)
=====  =====================================================================================
0, 1   position x, y in the canonical frame / 25
2..4   distance from the centre / 25, cos and sin of its polar angle
5, 6   cos, sin of the heading in the canonical frame
7, 8   cos, sin of the heading relative to the counter-clockwise tangent at its position
9      speed / v_max
10, 11 position along and across the nearest arm's axis / 25 (across: + on the entry side)
12..17 the current, next and next-but-one reference points of its route, ahead/left in the
       car's frame / 10
18, 19 cos, sin of the route direction at the current reference point relative to the heading
20, 21 offset from the current reference point along and across the route direction / 5
22     L1 distance still to go along the route / 100 (minus φ3 / 100)
23     route progress: index of the current reference point / number of points
24..27 entry arm, one-hot, relative to the ego's entry arm
28..31 exit arm, one-hot, relative to the ego's entry arm
32..34 turn (exit − entry mod 4 = 1, 2, 3), one-hot
35, 36 the other car's position ahead/left in this car's frame / 20
37     distance between the cars / 20
38, 39 cos, sin of the other car's heading relative to this car's
40, 41 the other car's velocity relative to this car's, in this car's frame / v_max
42     1 if the other car is on the road
43     1 (the token is present)
44..47 the current and next reference points minus the position, in the canonical frame / 10
       (φ3 is an L1 distance, so the axis-aligned offsets matter, not only the car-frame ones)
48, 49 rate of decrease of the L1 distance to those two points per unit speed along the
       heading: sign(Δx) cos θ + sign(Δy) sin θ
50..53 the c-zone's corners: largest and smallest distance from the centre / 25, and largest
       and smallest offset across the nearest arm's axis / 25
54, 55 the other car's position after 1 s at constant velocities, ahead/left in this car's
       frame (both cars moved) / 20
56, 57 time of closest approach at constant velocities (clipped to [0, 4] s) / 4, and the
       distance then / 20
58..   kinematic look-ahead, 8 values per action a (6 actions): the car applies a, then
       maintains, for 3 steps (eq. (1), no search); at steps 1, 2, 3 whether its c-zone is off
       road (φ2) and crosses a marking (φ5), and at steps 2, 3 the change of the L1 distance to
       go (φ3) from now / 5
106..  interaction look-ahead, 3 values per (own action a, other car's continuation b) for the
       6 actions a (then maintain) and b in (maintain, hard brake, accelerate), over 4 steps
       (1 s, PAIR_STEPS; eq. (1), no search): the fraction of steps with the c-zones
       overlapping (φ1), with the s-zones overlapping (φ4), and the smallest centre distance / 20
=====  =====================================================================================

The opponent's token is all zeros once it has left the road; the ego's relative-car values (35..42,
54..57) are zero then too. The same compiled function serves the online controller (one state) and the
data set (a loop over records), so training and inference cannot disagree.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from roundabout_env.core import advance_car
from roundabout_env.dynamics import step_pose
from roundabout_env.features import own_features, pair_features
from roundabout_env.routes import distance_to_go

#: Bumped whenever the meaning of the vector changes; saved models record it.
FEATURE_VERSION = 1
LOOKAHEAD_STEPS = 3
LOOKAHEAD_BASE = 58
PAIR_BASE = LOOKAHEAD_BASE + 6 * 8
PAIR_STEPS = 4
OTHER_CONTINUATIONS = (0, 3, 1)  # maintain, hard brake, accelerate
TOKEN_SIZE = PAIR_BASE + 6 * len(OTHER_CONTINUATIONS) * 3
N_TOKENS = 2
STATE_SIZE = N_TOKENS * TOKEN_SIZE

_QUARTER = math.pi / 2.0
#: Scales of the table above [m, or m/s for speeds]: positions in the canonical frame, reference
#: points, offsets from the current reference point, the distance still to go, the other car.
POSITION_SCALE = 25.0
REFERENCE_SCALE = 10.0
OFFSET_SCALE = 5.0
DISTANCE_TO_GO_SCALE = 100.0
OTHER_CAR_SCALE = 20.0
#: Longest time of closest approach counted [s].
CLOSEST_APPROACH_HORIZON = 4.0
_CONTINUATIONS = np.array(OTHER_CONTINUATIONS, dtype=np.int64)


@njit(cache=True)
def _rotate(x, y, c, s):
    return x * c - y * s, x * s + y * c


@njit(cache=True)
def _pose_values(out, base, x, y, heading, v, v_max):
    """Values 0..11: position, polar position, heading, heading against the tangent, speed, the
    position along and across the nearest arm's axis. Returns that arm's axis (cos, sin)."""
    ch, sh = math.cos(heading), math.sin(heading)
    r = math.sqrt(x * x + y * y)
    polar = math.atan2(y, x)
    out[base + 0] = x / POSITION_SCALE
    out[base + 1] = y / POSITION_SCALE
    out[base + 2] = r / POSITION_SCALE
    out[base + 3] = math.cos(polar)
    out[base + 4] = math.sin(polar)
    out[base + 5] = ch
    out[base + 6] = sh
    tangent = heading - (polar + _QUARTER)
    out[base + 7] = math.cos(tangent)
    out[base + 8] = math.sin(tangent)
    out[base + 9] = v / v_max
    arm = math.floor(polar / _QUARTER + 0.5) % 4
    ua, na = math.cos(arm * _QUARTER), math.sin(arm * _QUARTER)
    out[base + 10] = (x * ua + y * na) / POSITION_SCALE
    out[base + 11] = (-x * na + y * ua) / POSITION_SCALE
    return ua, na


@njit(cache=True)
def _route_values(out, base, x, y, heading, route, route_index, rot_c, rot_s):
    """Values 12..23 and 44..49: the next reference points in the car's frame and in the
    canonical frame, the route direction and the offset from the current point, the distance
    still to go and the progress."""
    ch, sh = math.cos(heading), math.sin(heading)
    count = route.shape[0]
    for j in range(3):
        k = min(route_index + j, count - 1)
        rx, ry = _rotate(route[k, 0], route[k, 1], rot_c, rot_s)
        dx, dy = rx - x, ry - y
        out[base + 12 + 2 * j] = (dx * ch + dy * sh) / REFERENCE_SCALE
        out[base + 13 + 2 * j] = (-dx * sh + dy * ch) / REFERENCE_SCALE
    k = min(route_index, count - 1)
    rx, ry = _rotate(route[k, 0], route[k, 1], rot_c, rot_s)
    dirx, diry = _rotate(route[k, 2], route[k, 3], rot_c, rot_s)
    out[base + 18] = dirx * ch + diry * sh
    out[base + 19] = -dirx * sh + diry * ch
    px, py = x - rx, y - ry
    out[base + 20] = (px * dirx + py * diry) / OFFSET_SCALE
    out[base + 21] = (-px * diry + py * dirx) / OFFSET_SCALE
    out[base + 22] = (abs(rx - x) + abs(ry - y) + route[k, 5]) / DISTANCE_TO_GO_SCALE
    out[base + 23] = route_index / count
    for j in range(2):
        k = min(route_index + j, count - 1)
        rx, ry = _rotate(route[k, 0], route[k, 1], rot_c, rot_s)
        dx, dy = rx - x, ry - y
        out[base + 44 + 2 * j] = dx / REFERENCE_SCALE
        out[base + 45 + 2 * j] = dy / REFERENCE_SCALE
        out[base + 48 + j] = math.copysign(1.0, dx) * ch + math.copysign(1.0, dy) * sh


@njit(cache=True)
def _czone_extent(out, base, x, y, heading, ua, na, half_length, half_width):
    """Values 50..53: the c-zone corners' largest and smallest distance from the centre and
    offset across the nearest arm's axis (ua, na)."""
    ch, sh = math.cos(heading), math.sin(heading)
    r_max, r_min, lat_max, lat_min = 0.0, 1e9, -1e9, 1e9
    for corner in range(4):
        fx = half_length if corner < 2 else -half_length
        fy = half_width if corner % 2 == 0 else -half_width
        cx = x + fx * ch - fy * sh
        cy = y + fx * sh + fy * ch
        rc = math.sqrt(cx * cx + cy * cy)
        lat = -cx * na + cy * ua
        r_max, r_min = max(r_max, rc), min(r_min, rc)
        lat_max, lat_min = max(lat_max, lat), min(lat_min, lat)
    out[base + 50] = r_max / POSITION_SCALE
    out[base + 51] = r_min / POSITION_SCALE
    out[base + 52] = lat_max / POSITION_SCALE
    out[base + 53] = lat_min / POSITION_SCALE


@njit(cache=True)
def _own_lookahead(out, base, pose, route, route_index, exit_arm, controls, dt, v_max, table, zones):
    """Values LOOKAHEAD_BASE..: per action, apply it and then maintain for LOOKAHEAD_STEPS steps
    (world frame: the flags and distances do not depend on the rotation)."""
    d0 = distance_to_go(pose[0], pose[1], route, route_index)
    for a in range(controls.shape[0]):
        px, py, ph, pv = pose[0], pose[1], pose[2], pose[3]
        k = route_index
        slot = base + LOOKAHEAD_BASE + 8 * a
        for step in range(LOOKAHEAD_STEPS):
            act = a if step == 0 else 0
            px, py, ph, pv, k = advance_car(
                px, py, ph, pv, controls[act, 0], controls[act, 1], route, k, dt, v_max
            )
            off_road, distance, marking, _ = own_features(px, py, ph, pv, route, k, exit_arm, table, zones)
            out[slot + 2 * step] = off_road
            out[slot + 2 * step + 1] = marking
            if step > 0:
                out[slot + 6 + step - 1] = (-distance - d0) / OFFSET_SCALE


@njit(cache=True)
def _other_car_values(out, base, x, y, heading, v, other, rot_c, rot_s, rot_angle, v_max):
    """Values 35..42 and 54..57: where the other car is and how it moves in this car's frame, and
    the constant-velocity extrapolation (position after 1 s, time and distance of closest
    approach)."""
    ch, sh = math.cos(heading), math.sin(heading)
    ox, oy = _rotate(other[0], other[1], rot_c, rot_s)
    oheading = other[2] + rot_angle
    dx, dy = ox - x, oy - y
    out[base + 35] = (dx * ch + dy * sh) / OTHER_CAR_SCALE
    out[base + 36] = (-dx * sh + dy * ch) / OTHER_CAR_SCALE
    out[base + 37] = math.sqrt(dx * dx + dy * dy) / OTHER_CAR_SCALE
    rel = oheading - heading
    out[base + 38] = math.cos(rel)
    out[base + 39] = math.sin(rel)
    out[base + 40] = (other[3] * math.cos(rel) - v) / v_max
    out[base + 41] = other[3] * math.sin(rel) / v_max
    out[base + 42] = 1.0
    rvx = other[3] * math.cos(rel) - v
    rvy = other[3] * math.sin(rel)
    ahead = dx * ch + dy * sh
    left = -dx * sh + dy * ch
    out[base + 54] = (ahead + rvx) / OTHER_CAR_SCALE
    out[base + 55] = (left + rvy) / OTHER_CAR_SCALE
    speed2 = rvx * rvx + rvy * rvy
    horizon = CLOSEST_APPROACH_HORIZON
    t_close = 0.0 if speed2 < 1e-9 else min(horizon, max(0.0, -(ahead * rvx + left * rvy) / speed2))
    cxa, cya = ahead + rvx * t_close, left + rvy * t_close
    out[base + 56] = t_close / horizon
    out[base + 57] = math.sqrt(cxa * cxa + cya * cya) / OTHER_CAR_SCALE


@njit(cache=True)
def _pair_lookahead(out, base, pose, other, controls, continuations, dt, v_max, zones):
    """Values PAIR_BASE..: per own action a (then maintain) and other car's continuation b, over
    PAIR_STEPS steps: the fraction of steps with c-zones and with s-zones overlapping, and the
    smallest centre distance."""
    for a in range(controls.shape[0]):
        for bi in range(continuations.shape[0]):
            b = continuations[bi]
            px, py, ph, pv = pose[0], pose[1], pose[2], pose[3]
            qx, qy, qh, qv = other[0], other[1], other[2], other[3]
            collide, near, closest = 0.0, 0.0, 1e9
            for step in range(PAIR_STEPS):
                act = a if step == 0 else 0
                px, py, ph, pv = step_pose(px, py, ph, pv, controls[act, 0], controls[act, 1], dt, v_max)
                qx, qy, qh, qv = step_pose(qx, qy, qh, qv, controls[b, 0], controls[b, 1], dt, v_max)
                collision, safety = pair_features(px, py, ph, qx, qy, qh, zones)
                collide -= collision
                near -= safety
                closest = min(closest, math.sqrt((px - qx) ** 2 + (py - qy) ** 2))
            slot = base + PAIR_BASE + 9 * a + 3 * bi
            out[slot] = collide / PAIR_STEPS
            out[slot + 1] = near / PAIR_STEPS
            out[slot + 2] = closest / OTHER_CAR_SCALE


@njit(cache=True)
def _token(out, base, car, other, other_present, frame, ego_entry, controls, continuations, dt, table, zones):
    """Fill ``out[base : base + TOKEN_SIZE]`` with one car's token (the table above).

    car: (pose (4,), route (K, 6), route_index, entry_arm, exit_arm) of this car; other: the other
    car's pose (4,), used when other_present; frame: (cos, sin, angle) of the rotation onto the
    canonical frame; zones: (v_max, c-zone half length, c-zone half width, zones (4,)).
    """
    pose, route, route_index, entry, exit_arm = car
    rot_c, rot_s, rot_angle = frame
    v_max, half_length, half_width, zone_sizes = zones
    x, y = _rotate(pose[0], pose[1], rot_c, rot_s)
    heading = pose[2] + rot_angle
    ua, na = _pose_values(out, base, x, y, heading, pose[3], v_max)
    _route_values(out, base, x, y, heading, route, route_index, rot_c, rot_s)
    _czone_extent(out, base, x, y, heading, ua, na, half_length, half_width)
    _own_lookahead(out, base, pose, route, route_index, exit_arm, controls, dt, v_max, table, zone_sizes)
    out[base + 24 + (entry - ego_entry) % 4] = 1.0
    out[base + 28 + (exit_arm - ego_entry) % 4] = 1.0
    out[base + 32 + ((exit_arm - entry) % 4) - 1] = 1.0
    if other_present:
        _other_car_values(out, base, x, y, heading, pose[3], other, rot_c, rot_s, rot_angle, v_max)
        _pair_lookahead(out, base, pose, other, controls, continuations, dt, v_max, zone_sizes)
    out[base + 43] = 1.0


@njit(cache=True)
def state_features(
    out,
    ego_pose,
    opp_pose,
    ego_route,
    opp_route,
    ego_index,
    opp_index,
    ego_entry,
    ego_exit,
    opp_entry,
    opp_exit,
    opp_present,
    v_max,
    half_length,
    half_width,
    controls,
    dt,
    table,
    zones,
):
    """Fill ``out`` (STATE_SIZE,) with the feature vector; see the module docstring."""
    out[:] = 0.0
    angle = -ego_entry * _QUARTER
    frame = (math.cos(angle), math.sin(angle), angle)
    sizes = (v_max, half_length, half_width, zones)
    ego = (ego_pose, ego_route, ego_index, ego_entry, ego_exit)
    _token(out, 0, ego, opp_pose, opp_present, frame, ego_entry, controls, _CONTINUATIONS, dt, table, sizes)
    if opp_present:
        opponent = (opp_pose, opp_route, opp_index, opp_entry, opp_exit)
        _token(
            out,
            TOKEN_SIZE,
            opponent,
            ego_pose,
            True,
            frame,
            ego_entry,
            controls,
            _CONTINUATIONS,
            dt,
            table,
            sizes,
        )


@njit(cache=True)
def traffic_row_features(out_row, b, ego, traffic, model):
    """Fill ``out_row`` (float64 (STATE_SIZE,)) with the feature vector of car ``ego`` (0 or 1) of
    copy ``b`` of the two-car :class:`roundabout_env.vector_env.VectorTraffic` ``traffic`` (its
    routes as stored there), on the calling thread; ``model`` is
    :attr:`FeatureBuilder.arrays` (v_max [m/s], the c-zone's half length and half width [m], the
    controls (6, 2), dt [s], the road table, the zones)."""
    v_max, half_length, half_width, controls, dt, table, zones = model
    opp = 1 - ego
    present = traffic.active[b, opp]
    ego_route = traffic.routes[b, ego, : traffic.route_length[b, ego]]
    opp_route = traffic.routes[b, opp, : traffic.route_length[b, opp]] if present else ego_route
    state_features(
        out_row,
        traffic.poses[b, ego],
        traffic.poses[b, opp],
        ego_route,
        opp_route,
        traffic.route_index[b, ego],
        traffic.route_index[b, opp] if present else 0,
        traffic.entry_arm[b, ego],
        traffic.exit_arm[b, ego],
        traffic.entry_arm[b, opp],
        traffic.exit_arm[b, opp],
        present,
        v_max,
        half_length,
        half_width,
        controls,
        dt,
        table,
        zones,
    )


@njit(cache=True, parallel=True)
def traffic_features(out, copies, cars, traffic, model):
    """Fill row i of ``out`` (float64 (M, STATE_SIZE)) with :func:`traffic_row_features` of car
    ``cars[i]`` of copy ``copies[i]`` (int64 (M,)), the rows shared between numba's threads (each
    row is written by one thread only, so the vectors do not depend on the thread count)."""
    for row in prange(copies.shape[0]):
        traffic_row_features(out[row], copies[row], cars[row], traffic, model)


#: Below this many rows :meth:`FeatureBuilder.from_traffic_batch` stays on the calling thread.
PARALLEL_ROWS = 8


class FeatureBuilder:
    """Feature vectors from the traffic arrays (online) and from stored records (data set), one model."""

    def __init__(self, model):
        self.model = model
        self.v_max = float(model.config.v_max)
        self.half_length = float(model.config.czone_length) / 2.0
        self.half_width = float(model.config.czone_width) / 2.0
        self.controls = model.controls
        self.dt = float(model.config.dt)
        self.table = model.table
        self.zones = model.zones
        #: what the compiled traffic kernels take after the traffic (:func:`traffic_row_features`)
        self.arrays = (
            self.v_max,
            self.half_length,
            self.half_width,
            self.controls,
            self.dt,
            self.table,
            self.zones,
        )

    def from_traffic(self, traffic, b: int, ego: int, out: np.ndarray | None = None) -> np.ndarray:
        """The float64 (STATE_SIZE,) vector of the ego car ``ego`` (0 or 1) in copy ``b`` of a
        :class:`roundabout_env.vector_env.VectorTraffic` (its routes as stored there), computed on
        the calling thread (:func:`traffic_row_features`)."""
        if out is None:
            out = np.empty(STATE_SIZE)
        traffic_row_features(out, b, ego, traffic, self.arrays)
        return out

    def from_traffic_batch(
        self, traffic, copies: np.ndarray, cars: np.ndarray, out: np.ndarray
    ) -> np.ndarray:
        """float64 (M, STATE_SIZE) ``out``: the vector of car ``cars[i]`` in copy ``copies[i]``
        (int64 (M,)) in row i: fewer than :data:`PARALLEL_ROWS` rows on the calling thread, more
        in one compiled call that shares them between numba's threads (:func:`traffic_features`).
        A parallel region waits for numba's threads to be scheduled: with both cores of this
        machine busy, an explicit controller's act() took 8 ms through it, 0.21 ms without."""
        if len(copies) < PARALLEL_ROWS:
            for row in range(len(copies)):
                traffic_row_features(out[row], copies[row], cars[row], traffic, self.arrays)
        else:
            traffic_features(out, copies, cars, traffic, self.arrays)
        return out

    def from_records(
        self,
        poses: np.ndarray,
        arms: np.ndarray,
        route_index: np.ndarray,
        active: np.ndarray,
        ego: np.ndarray,
    ) -> np.ndarray:
        """float32 (N, STATE_SIZE) from record arrays: poses (N, 2, 4), arms (N, 2, 2) of
        (entry, exit), route_index (N, 2), active (N, 2), ego (N,)."""
        count = len(ego)
        out = np.zeros((count, STATE_SIZE), dtype=np.float32)
        row = np.empty(STATE_SIZE)
        for i in range(count):
            e = int(ego[i])
            o = 1 - e
            present = bool(active[i, o])
            ego_route = self.model.route(int(arms[i, e, 0]), int(arms[i, e, 1]))
            opp_route = self.model.route(int(arms[i, o, 0]), int(arms[i, o, 1])) if present else ego_route
            state_features(
                row,
                poses[i, e],
                poses[i, o],
                ego_route,
                opp_route,
                int(route_index[i, e]),
                int(route_index[i, o]) if present else 0,
                int(arms[i, e, 0]),
                int(arms[i, e, 1]),
                int(arms[i, o, 0]),
                int(arms[i, o, 1]),
                present,
                self.v_max,
                self.half_length,
                self.half_width,
                self.controls,
                self.dt,
                self.table,
                self.zones,
            )
            out[i] = row
        return out

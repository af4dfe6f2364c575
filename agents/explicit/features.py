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
from numba import njit

from roundabout_env import AGENTS
from roundabout_env.dynamics import step_pose
from roundabout_env.features import own_features, pair_features
from roundabout_env.routes import advance_route, distance_to_go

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


@njit(cache=True)
def _rotate(x, y, c, s):
    return x * c - y * s, x * s + y * c


@njit(cache=True)
def _token(
    out,
    base,
    pose,
    route,
    route_index,
    entry,
    exit_arm,
    other,
    other_present,
    rot_c,
    rot_s,
    rot_angle,
    ego_entry,
    v_max,
    half_length,
    half_width,
    controls,
    dt,
    table,
    zones,
):
    x, y = _rotate(pose[0], pose[1], rot_c, rot_s)
    heading = pose[2] + rot_angle
    v = pose[3]
    ch, sh = math.cos(heading), math.sin(heading)
    r = math.sqrt(x * x + y * y)
    polar = math.atan2(y, x)
    out[base + 0] = x / 25.0
    out[base + 1] = y / 25.0
    out[base + 2] = r / 25.0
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
    out[base + 10] = (x * ua + y * na) / 25.0
    out[base + 11] = (-x * na + y * ua) / 25.0
    count = route.shape[0]
    for j in range(3):
        k = min(route_index + j, count - 1)
        rx, ry = _rotate(route[k, 0], route[k, 1], rot_c, rot_s)
        dx, dy = rx - x, ry - y
        out[base + 12 + 2 * j] = (dx * ch + dy * sh) / 10.0
        out[base + 13 + 2 * j] = (-dx * sh + dy * ch) / 10.0
    k = min(route_index, count - 1)
    rx, ry = _rotate(route[k, 0], route[k, 1], rot_c, rot_s)
    dirx, diry = _rotate(route[k, 2], route[k, 3], rot_c, rot_s)
    out[base + 18] = dirx * ch + diry * sh
    out[base + 19] = -dirx * sh + diry * ch
    px, py = x - rx, y - ry
    out[base + 20] = (px * dirx + py * diry) / 5.0
    out[base + 21] = (-px * diry + py * dirx) / 5.0
    out[base + 22] = (abs(rx - x) + abs(ry - y) + route[k, 5]) / 100.0
    out[base + 23] = route_index / count
    for j in range(2):
        k = min(route_index + j, count - 1)
        rx, ry = _rotate(route[k, 0], route[k, 1], rot_c, rot_s)
        dx, dy = rx - x, ry - y
        out[base + 44 + 2 * j] = dx / 10.0
        out[base + 45 + 2 * j] = dy / 10.0
        out[base + 48 + j] = math.copysign(1.0, dx) * ch + math.copysign(1.0, dy) * sh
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
    out[base + 50] = r_max / 25.0
    out[base + 51] = r_min / 25.0
    out[base + 52] = lat_max / 25.0
    out[base + 53] = lat_min / 25.0
    # look-ahead in the world frame (flags and distances do not depend on the rotation)
    d0 = distance_to_go(pose[0], pose[1], route, route_index)
    for a in range(controls.shape[0]):
        px, py, ph, pv = pose[0], pose[1], pose[2], pose[3]
        k = route_index
        slot = base + LOOKAHEAD_BASE + 8 * a
        for step in range(LOOKAHEAD_STEPS):
            act = a if step == 0 else 0
            px, py, ph, pv = step_pose(px, py, ph, pv, controls[act, 0], controls[act, 1], dt, v_max)
            k = advance_route(px, py, route, k)
            off_road, distance, marking, _ = own_features(px, py, ph, pv, route, k, exit_arm, table, zones)
            out[slot + 2 * step] = off_road
            out[slot + 2 * step + 1] = marking
            if step > 0:
                out[slot + 6 + step - 1] = (-distance - d0) / 5.0
    out[base + 24 + (entry - ego_entry) % 4] = 1.0
    out[base + 28 + (exit_arm - ego_entry) % 4] = 1.0
    out[base + 32 + ((exit_arm - entry) % 4) - 1] = 1.0
    if other_present:
        ox, oy = _rotate(other[0], other[1], rot_c, rot_s)
        oheading = other[2] + rot_angle
        dx, dy = ox - x, oy - y
        out[base + 35] = (dx * ch + dy * sh) / 20.0
        out[base + 36] = (-dx * sh + dy * ch) / 20.0
        out[base + 37] = math.sqrt(dx * dx + dy * dy) / 20.0
        rel = oheading - heading
        out[base + 38] = math.cos(rel)
        out[base + 39] = math.sin(rel)
        out[base + 40] = (other[3] * math.cos(rel) - v) / v_max
        out[base + 41] = other[3] * math.sin(rel) / v_max
        out[base + 42] = 1.0
        # constant-velocity extrapolation: relative position and velocity in this car's frame
        rvx = other[3] * math.cos(rel) - v
        rvy = other[3] * math.sin(rel)
        ahead = dx * ch + dy * sh
        left = -dx * sh + dy * ch
        out[base + 54] = (ahead + rvx) / 20.0
        out[base + 55] = (left + rvy) / 20.0
        speed2 = rvx * rvx + rvy * rvy
        t_close = 0.0 if speed2 < 1e-9 else min(4.0, max(0.0, -(ahead * rvx + left * rvy) / speed2))
        cxa, cya = ahead + rvx * t_close, left + rvy * t_close
        out[base + 56] = t_close / 4.0
        out[base + 57] = math.sqrt(cxa * cxa + cya * cya) / 20.0
        for a in range(controls.shape[0]):
            for bi in range(3):
                b = 0 if bi == 0 else (3 if bi == 1 else 1)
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
                out[slot + 2] = closest / 20.0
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
    c, s = math.cos(angle), math.sin(angle)
    _token(
        out,
        0,
        ego_pose,
        ego_route,
        ego_index,
        ego_entry,
        ego_exit,
        opp_pose,
        opp_present,
        c,
        s,
        angle,
        ego_entry,
        v_max,
        half_length,
        half_width,
        controls,
        dt,
        table,
        zones,
    )
    if opp_present:
        _token(
            out,
            TOKEN_SIZE,
            opp_pose,
            opp_route,
            opp_index,
            opp_entry,
            opp_exit,
            ego_pose,
            True,
            c,
            s,
            angle,
            ego_entry,
            v_max,
            half_length,
            half_width,
            controls,
            dt,
            table,
            zones,
        )


class FeatureBuilder:
    """Feature vectors from info dicts (online) and from stored records (data set), one model."""

    def __init__(self, model):
        self.model = model
        self.v_max = float(model.config.v_max)
        self.half_length = float(model.config.czone_length) / 2.0
        self.half_width = float(model.config.czone_width) / 2.0
        self.controls = model.controls
        self.dt = float(model.config.dt)
        self.table = model.table
        self.zones = model.zones

    def from_info(self, info: dict, ego: int, out: np.ndarray | None = None) -> np.ndarray:
        """The float64 (STATE_SIZE,) vector of the ego car ``ego`` (0 or 1) from its info dict."""
        if out is None:
            out = np.empty(STATE_SIZE)
        opp = 1 - ego
        state = info["state"]
        objective = info["objective"]
        own, other = objective[AGENTS[ego]], objective[AGENTS[opp]]
        present = bool(info["active"][opp])
        ego_route = self.model.route(own["entry_arm"], own["exit_arm"])
        opp_route = self.model.route(other["entry_arm"], other["exit_arm"]) if present else ego_route
        poses = np.asarray(state, dtype=np.float64)
        state_features(
            out,
            poses[ego],
            poses[opp],
            ego_route,
            opp_route,
            int(own["route_index"]),
            int(other["route_index"]) if present else 0,
            int(own["entry_arm"]),
            int(own["exit_arm"]),
            int(other["entry_arm"]),
            int(other["exit_arm"]),
            present,
            self.v_max,
            self.half_length,
            self.half_width,
            self.controls,
            self.dt,
            self.table,
            self.zones,
        )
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

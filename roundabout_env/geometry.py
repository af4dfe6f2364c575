"""The roundabout's road: shapely polygons for drawing and checking, compiled queries for speed.

Layout (docs/design.md section 2), centred at the origin, right-hand traffic, counter-clockwise
circulation. Arm ``a`` (0 east, 1 north, 2 west, 3 south) points along ``u_a = (cos α_a, sin α_a)``
with ``α_a = a·π/2``; ``n_a = (−sin α_a, cos α_a)`` is its counter-clockwise normal. Each arm is
``2·lane_width`` wide: the entry lane (driving towards the centre) is on the ``+n_a`` side, the exit
lane on the ``−n_a`` side, and the marking that separates them runs along the arm's axis from the
end of the flares (``lane_start``) to the arm's end; between the ring and ``lane_start`` is the arm's
mouth, part of the circulating area, where no marking is painted and no lane is assigned. The ring
is the annulus ``R_i <= |p| <= R_o``. The four
concave corners between an arm edge and the outer circle are cut by straight flares (chamfers) of
``flare_length`` so that a car can turn in and out with the paper's yaw rate.

Off-road area: the island ``|p| < R_i``; everything beyond an arm's end (``|x|`` or ``|y|`` greater
than ``arm_end``); and the four corner regions between neighbouring arms outside the ring and the
flares. Each corner region is ``K \\ disc(R_o)`` where ``K`` is a convex set, the intersection of four
half-planes (the two arm edges and the two flares); by symmetry the four regions are reflections
of the one in the first quadrant.

Two views of the same layout are built from one :class:`~roundabout_env.config.RoundaboutConfig`:

* :class:`RoadGeometry` holds shapely polygons (drivable area, island, lanes, markings) for the
  renderer and the reference tests, and packs the layout into the array ``RoadGeometry.table``.
* The ``@njit`` functions below answer the hot-path questions (does a c-zone leave the road, cross
  a marking, which lane is a point on) exactly, in closed form, from that table. The tree search,
  the environment step and the tests all call these same functions.

``table`` layout (float64, shape (TABLE_ROWS, 6)):

==========  ==================================================================
row         content
==========  ==================================================================
0           R_i, R_o, lane_width, arm_end, cos(wrong_way_angle), lane_start
1..4        first-quadrant corner half-planes ``a_x·x + a_y·y >= b`` as (a_x, a_y, b)
5..8        marking of arm a as a zero-width box (cx, cy, cos θ, sin θ, half_len, half_wid)
9..12       entry lane of arm a as a box, θ = direction of travel (towards the centre)
13..16      exit lane of arm a as a box, θ = direction of travel (away from the centre)
==========  ==================================================================
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np
from numba import njit

from .config import RoundaboutConfig

N_ARMS = 4
ARM_NAMES = ("east", "north", "west", "south")

ROW_ROAD = 0
ROW_CORNER_PLANES = 1
ROW_MARKINGS = 5
ROW_ENTRY_LANES = 9
ROW_EXIT_LANES = 13
TABLE_ROWS = 17

#: Region codes returned by :func:`locate_point`.
OFF_ROAD, RING, ENTRY_LANE, EXIT_LANE = 0, 1, 2, 3
REGION_NAMES = ("off_road", "ring", "entry_lane", "exit_lane")

_QUADRANT_SIGNS = ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0))


def arm_axes(arm: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (u_a, n_a) of an arm: outward along the arm, and its counter-clockwise normal."""
    angle = arm * math.pi / 2.0
    return np.array([math.cos(angle), math.sin(angle)]), np.array([-math.sin(angle), math.cos(angle)])


class RoadGeometry:
    """The default four-arm layout built from a config; see the module docstring.

    Attributes:
        config: the RoundaboutConfig it was built from.
        island_radius, outer_radius, lane_width, arm_end: the main sizes [m].
        table: float64 array (TABLE_ROWS, 6), the packed layout the compiled queries read.
    """

    def __init__(self, config: RoundaboutConfig):
        self.config = config
        self.island_radius = config.island_radius
        self.outer_radius = config.outer_radius
        self.lane_width = config.lane_width
        self.arm_end = config.outer_radius + config.arm_length
        #: Distance from the centre at which an arm's lanes and marking begin [m]: the end of the
        #: flares. Nearer the centre is the mouth of the arm, counted as ring.
        self.lane_start = self.flare_points[0][0]
        self.table = self._build_table()
        self.table.setflags(write=False)

    # -- the flares -------------------------------------------------------------------------
    @cached_property
    def flare_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First-quadrant flare of the east arm's north edge: A on the edge, M the sharp corner it
        replaces (edge meets outer circle), B on the outer circle. Each an array (2,) [m]."""
        w, r_o, f = self.lane_width, self.outer_radius, self.config.flare_length
        x_m = math.sqrt(r_o**2 - w**2)
        corner_angle = math.atan2(w, x_m)
        a = np.array([x_m + f, w])
        m = np.array([x_m, w])
        b = r_o * np.array([math.cos(corner_angle + f / r_o), math.sin(corner_angle + f / r_o)])
        return a, m, b

    def _build_table(self) -> np.ndarray:
        cfg = self.config
        table = np.zeros((TABLE_ROWS, 6))
        table[ROW_ROAD, :] = (
            self.island_radius,
            self.outer_radius,
            self.lane_width,
            self.arm_end,
            math.cos(math.radians(cfg.wrong_way_angle_deg)),
            self.lane_start,
        )
        # Corner region K in the first quadrant: x >= w, y >= w, and the off-road side of both flares.
        a, m, b = self.flare_points
        w = self.lane_width
        planes = [(1.0, 0.0, w), (0.0, 1.0, w)]
        for p, q, corner in ((a, b, m), (a[::-1], b[::-1], m[::-1])):
            normal = np.array([q[1] - p[1], p[0] - q[0]])
            offset = float(normal @ p)
            if normal @ corner > offset:  # orient so the replaced corner is on the road side
                normal, offset = -normal, -offset
            planes.append((normal[0], normal[1], offset))
        table[ROW_CORNER_PLANES : ROW_CORNER_PLANES + 4, :3] = planes
        half_len = (self.arm_end - self.lane_start) / 2.0
        mid = (self.arm_end + self.lane_start) / 2.0
        for arm in range(N_ARMS):
            u, n = arm_axes(arm)
            centre = mid * u
            table[ROW_MARKINGS + arm] = (*centre, u[0], u[1], half_len, 0.0)
            table[ROW_ENTRY_LANES + arm] = (*(centre + n * w / 2), -u[0], -u[1], half_len, w / 2)
            table[ROW_EXIT_LANES + arm] = (*(centre - n * w / 2), u[0], u[1], half_len, w / 2)
        return table

    # -- shapely views (reference and drawing) ----------------------------------------------
    @cached_property
    def island_polygon(self):
        from shapely.geometry import Point

        return Point(0.0, 0.0).buffer(self.island_radius, quad_segs=64)

    @cached_property
    def drivable_polygon(self):
        """The roadway (ring, arms, flares) minus the island, as a shapely Polygon."""
        from shapely.geometry import Point, Polygon, box
        from shapely.ops import unary_union

        e, w = self.arm_end, self.lane_width
        pieces = [
            Point(0.0, 0.0).buffer(self.outer_radius, quad_segs=64),
            box(-e, -w, e, w),
            box(-w, -e, w, e),
        ]
        a, m, b = self.flare_points
        # Each flare triangle (A, M, B) is drawn with the centre O as a fourth vertex: the triangle
        # M, O, B lies inside the disc anyway, and without it the chord MB leaves sliver holes
        # between the triangle and the polygonal circle (whose vertices miss M and B).
        o = np.zeros(2)
        for sx, sy in _QUADRANT_SIGNS:
            for quad in ((a, m, o, b), (a[::-1], m[::-1], o, b[::-1])):
                pieces.append(Polygon([(sx * p[0], sy * p[1]) for p in quad]))
        return unary_union(pieces).difference(self.island_polygon)

    def _box_polygon(self, row: np.ndarray):
        from shapely.geometry import LineString, Polygon

        corners = box_corners(row[0], row[1], math.atan2(row[3], row[2]), row[4], row[5])
        if row[5] == 0.0:  # a segment: front to rear (corners 0 and 1 are both at the front)
            return LineString([corners[0], corners[3]])
        return Polygon(corners)

    @cached_property
    def marking_lines(self) -> list:
        """The four opposite-direction markings as shapely LineStrings, arm order."""
        return [self._box_polygon(self.table[ROW_MARKINGS + arm]) for arm in range(N_ARMS)]

    @cached_property
    def entry_lane_polygons(self) -> list:
        return [self._box_polygon(self.table[ROW_ENTRY_LANES + arm]) for arm in range(N_ARMS)]

    @cached_property
    def exit_lane_polygons(self) -> list:
        return [self._box_polygon(self.table[ROW_EXIT_LANES + arm]) for arm in range(N_ARMS)]

    # -- batch queries (numpy in, numpy out) -------------------------------------------------
    def czone_off_road(self, poses: np.ndarray) -> np.ndarray:
        """For poses (N, >=3) of (x, y, θ, ...): bool (N,), the c-zone overlaps off-road area."""
        poses = np.asarray(poses, dtype=np.float64)  # (a list of poses works too)
        poses = np.ascontiguousarray(poses.reshape(-1, poses.shape[-1]))
        cfg = self.config
        return off_road_batch(poses, cfg.czone_length / 2, cfg.czone_width / 2, self.table)

    def locate(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For points (N, 2): (region codes (N,), arm (N,), -1 where not on an arm lane)."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        return locate_batch(points, self.table)


# ----------------------------------------------------------------------------------------------
# Compiled primitives. Boxes are (cx, cy, cos θ, sin θ, half_len, half_wid); all sizes in metres.
# ----------------------------------------------------------------------------------------------


@njit(cache=True)
def box_corners(x: float, y: float, heading: float, half_len: float, half_wid: float) -> np.ndarray:
    """Corners (4, 2) [m] of the rectangle centred at (x, y) with its long side along heading,
    counter-clockwise from front-right."""
    c, s = math.cos(heading), math.sin(heading)
    hl, hw = half_len, half_wid
    out = np.empty((4, 2))
    signs = ((1.0, -1.0), (1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0))
    for i in range(4):
        fl, fw = signs[i]
        out[i, 0] = x + fl * hl * c - fw * hw * s
        out[i, 1] = y + fl * hl * s + fw * hw * c
    return out


@njit(cache=True)
def boxes_overlap(ax, ay, ac, as_, ahl, ahw, bx, by, bc, bs, bhl, bhw) -> bool:
    """Separating-axis test: do two oriented boxes share interior points? Touching is not overlap.
    A zero half-width box is a segment, so this also tests a segment against a box."""
    dx, dy = bx - ax, by - ay
    reach = ahl + ahw + bhl + bhw
    if dx * dx + dy * dy >= reach * reach:
        return False
    # axes of A: u = (ac, as_), v = (-as_, ac); of B likewise
    uu = abs(ac * bc + as_ * bs)
    uv = abs(-ac * bs + as_ * bc)
    vu = abs(-as_ * bc + ac * bs)
    vv = abs(as_ * bs + ac * bc)
    if abs(dx * ac + dy * as_) >= ahl + bhl * uu + bhw * uv:
        return False
    if abs(-dx * as_ + dy * ac) >= ahw + bhl * vu + bhw * vv:
        return False
    if abs(dx * bc + dy * bs) >= bhl + ahl * uu + ahw * vu:
        return False
    if abs(-dx * bs + dy * bc) >= bhw + ahl * uv + ahw * vv:
        return False
    return True


@njit(cache=True)
def _clip_max_norm(px: np.ndarray, py: np.ndarray, table: np.ndarray) -> float:
    """Clip the convex polygon (px, py) (4 vertices) by the corner half-planes of the table and
    return the largest distance from the origin of the clipped polygon, or -1 if it is empty."""
    xs = np.empty(12)
    ys = np.empty(12)
    nx = np.empty(12)
    ny = np.empty(12)
    count = 4
    for i in range(4):
        xs[i] = px[i]
        ys[i] = py[i]
    for plane in range(4):
        a_x = table[ROW_CORNER_PLANES + plane, 0]
        a_y = table[ROW_CORNER_PLANES + plane, 1]
        b = table[ROW_CORNER_PLANES + plane, 2]
        out = 0
        for i in range(count):
            j = (i + 1) % count
            si = a_x * xs[i] + a_y * ys[i] - b
            sj = a_x * xs[j] + a_y * ys[j] - b
            if si >= 0.0:
                nx[out] = xs[i]
                ny[out] = ys[i]
                out += 1
            if (si >= 0.0) != (sj >= 0.0):
                t = si / (si - sj)
                nx[out] = xs[i] + t * (xs[j] - xs[i])
                ny[out] = ys[i] + t * (ys[j] - ys[i])
                out += 1
        count = out
        if count == 0:
            return -1.0
        for i in range(count):
            xs[i] = nx[i]
            ys[i] = ny[i]
    best = 0.0
    for i in range(count):
        best = max(best, math.sqrt(xs[i] * xs[i] + ys[i] * ys[i]))
    return best


@njit(cache=True)
def box_off_road(x, y, heading, half_len, half_wid, table) -> bool:
    """Exact: does the box (centre (x, y), heading, half sizes) overlap the off-road area?"""
    r_i = table[ROW_ROAD, 0]
    r_o = table[ROW_ROAD, 1]
    w = table[ROW_ROAD, 2]
    arm_end = table[ROW_ROAD, 3]
    c, s = math.cos(heading), math.sin(heading)
    # Island: the box's distance from the origin is below the island radius.
    lx = abs(-x * c - y * s)
    ly = abs(x * s - y * c)
    ex = max(lx - half_len, 0.0)
    ey = max(ly - half_wid, 0.0)
    if ex * ex + ey * ey < r_i * r_i:
        return True
    if math.sqrt(x * x + y * y) + math.sqrt(half_len * half_len + half_wid * half_wid) <= r_o:
        return False  # the whole box is inside the outer circle (the tree search's common case)
    corners = box_corners(x, y, heading, half_len, half_wid)
    px = corners[:, 0]
    py = corners[:, 1]
    max_norm = 0.0
    for i in range(4):
        if abs(px[i]) > arm_end or abs(py[i]) > arm_end:
            return True
        max_norm = max(max_norm, px[i] * px[i] + py[i] * py[i])
    if max_norm <= r_o * r_o:
        return False  # the whole box is inside the outer circle and clear of the island
    qx = np.empty(4)
    qy = np.empty(4)
    for q in range(4):
        sx = 1.0 if (q == 0 or q == 3) else -1.0
        sy = 1.0 if q < 2 else -1.0
        reach_x = -1e300
        reach_y = -1e300
        for i in range(4):
            qx[i] = sx * px[i]
            qy[i] = sy * py[i]
            reach_x = max(reach_x, qx[i])
            reach_y = max(reach_y, qy[i])
        if reach_x <= w or reach_y <= w:
            continue
        if _clip_max_norm(qx, qy, table) > r_o:
            return True
    return False


@njit(cache=True)
def locate_point(x, y, table):
    """(region, arm) of a point: region OFF_ROAD, RING (ring, flares, mouths), ENTRY_LANE or
    EXIT_LANE; arm is the arm index for a lane, -1 otherwise."""
    r_i = table[ROW_ROAD, 0]
    r_o = table[ROW_ROAD, 1]
    w = table[ROW_ROAD, 2]
    arm_end = table[ROW_ROAD, 3]
    r2 = x * x + y * y
    if r2 < r_i * r_i or abs(x) > arm_end or abs(y) > arm_end:
        return OFF_ROAD, -1
    if r2 <= r_o * r_o:
        return RING, -1
    for arm in range(4):
        uc = table[ROW_MARKINGS + arm, 2]
        us = table[ROW_MARKINGS + arm, 3]
        along = x * uc + y * us
        lateral = -x * us + y * uc
        if along >= 0.0 and abs(lateral) <= w:
            if along < table[ROW_ROAD, 5]:
                return RING, -1  # the arm's mouth
            if lateral >= 0.0:
                return ENTRY_LANE, arm
            return EXIT_LANE, arm
    # Between two arms outside the ring: road only inside a flare (outside the corner set K).
    qx, qy = abs(x), abs(y)
    for plane in range(4):
        a_x = table[ROW_CORNER_PLANES + plane, 0]
        a_y = table[ROW_CORNER_PLANES + plane, 1]
        b = table[ROW_CORNER_PLANES + plane, 2]
        if a_x * qx + a_y * qy < b:
            return RING, -1
    return OFF_ROAD, -1


@njit(cache=True)
def point_in_box(x, y, box) -> bool:
    """Is (x, y) inside or on the box row (cx, cy, cos θ, sin θ, half_len, half_wid)?"""
    dx, dy = x - box[0], y - box[1]
    return abs(dx * box[2] + dy * box[3]) <= box[4] and abs(-dx * box[3] + dy * box[2]) <= box[5]


@njit(cache=True)
def box_direction_violation(x, y, heading, half_len, half_wid, exit_arm, table) -> bool:
    """φ5's condition for a box (a car's c-zone): it crosses a marking between opposite
    directions, overlaps an exit lane other than ``exit_arm``'s, or the car drives the wrong way
    (its centre on the ring or a lane, heading more than the wrong-way angle off the direction of
    travel there: counter-clockwise on the ring, inwards on entry lanes, outwards on exit lanes)."""
    c, s = math.cos(heading), math.sin(heading)
    # Markings and lanes lie beyond lane_start from the centre; a box nearer in cannot reach them.
    reach = math.sqrt(x * x + y * y) + math.sqrt(half_len * half_len + half_wid * half_wid)
    for arm in range(4 if reach >= table[ROW_ROAD, 5] else 0):
        m = table[ROW_MARKINGS + arm]
        if boxes_overlap(x, y, c, s, half_len, half_wid, m[0], m[1], m[2], m[3], m[4], m[5]):
            return True
        if arm != exit_arm:
            e = table[ROW_EXIT_LANES + arm]
            if boxes_overlap(x, y, c, s, half_len, half_wid, e[0], e[1], e[2], e[3], e[4], e[5]):
                return True
    region, arm = locate_point(x, y, table)
    cos_limit = table[ROW_ROAD, 4]
    if region == RING:
        r = math.sqrt(x * x + y * y)
        if r > 0.0 and (-y * c + x * s) / r < cos_limit:
            return True
    elif region == ENTRY_LANE:
        lane = table[ROW_ENTRY_LANES + arm]
        if c * lane[2] + s * lane[3] < cos_limit:
            return True
    elif region == EXIT_LANE:
        lane = table[ROW_EXIT_LANES + arm]
        if c * lane[2] + s * lane[3] < cos_limit:
            return True
    return False


@njit(cache=True)
def off_road_batch(poses, half_len, half_wid, table):
    out = np.empty(poses.shape[0], dtype=np.bool_)
    for i in range(poses.shape[0]):
        out[i] = box_off_road(poses[i, 0], poses[i, 1], poses[i, 2], half_len, half_wid, table)
    return out


@njit(cache=True)
def locate_batch(points, table):
    regions = np.empty(points.shape[0], dtype=np.int64)
    arms = np.empty(points.shape[0], dtype=np.int64)
    for i in range(points.shape[0]):
        regions[i], arms[i] = locate_point(points[i, 0], points[i, 1], table)
    return regions, arms

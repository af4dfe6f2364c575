"""Road geometry: the compiled exact queries against shapely references built from the same layout.

References (shapely, from ``RoadGeometry``'s own polygons):

* off-road: ``not drivable_polygon.contains(czone)``;
* marking: the c-zone intersects a marking line, or its intersection with the exit lane of an arm
  other than the objective one has positive area;
* locate: the drivable polygon and the lane polygons;
* box overlap: the shapely intersection of the two boxes has positive area.

Shapely's circles are polygons (quad_segs=64) and its predicates count touching, the compiled
queries use exact circles and count only interior overlap. So a sample is excluded when the
reference answer changes within 1e-2 m: when growing or shrinking the c-zone by 1e-2 m (a mitred
buffer: every edge moved by that distance) changes the shapely answer, i.e. when the road boundary
passes within 1e-2 m of the c-zone's boundary in a way that matters. The assertion itself is exact.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, Polygon

from roundabout_env import RoundaboutModel
from roundabout_env import geometry as G
from roundabout_env.routes import advance_route

EPS = 1e-2
PROPERTY = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
EDGE_PROPERTY = settings(PROPERTY, max_examples=600)  # for the strategies aimed at boundaries
ANGLE = (-math.pi, math.pi)


# -- pose generators: one function per region, fed by hypothesis or by numpy --------------------


def _polar(radius, angle, heading):
    return radius * math.cos(angle), radius * math.sin(angle), heading


def _on_arm(arm, along, lateral, heading):
    u, n = G.arm_axes(int(arm))
    p = along * u + lateral * n
    return float(p[0]), float(p[1]), heading


def _symmetry(k, x, y, heading):
    """One of the 8 symmetries of the layout (rotations by 90°, then optionally a mirror)."""
    k = int(k)
    if k >= 4:
        x, y, heading = x, -y, -heading
    angle = (k % 4) * math.pi / 2
    c, s = math.cos(angle), math.sin(angle)
    return c * x - s * y, s * x + c * y, heading + angle


def _whole_map(x, y, heading):
    return x, y, heading


def _near_line(lines):
    """Points within 0.3 m of a point on ``lines`` (the heading is unused)."""

    def point(which, t, dx, dy):
        p = lines[int(which)].interpolate(t, normalized=True)
        return p.x + dx, p.y + dy, 0.0

    return point, [("int", len(lines)), (0.0, 1.0), (-0.3, 0.3), (-0.3, 0.3)]


OFF_ROAD_REGIONS = ["whole_map", "island_edge", "outer_edge", "arm_mouths", "arm_ends", "flares", "road_edge"]


def robust(pred, poly):
    """pred(poly), or reject the sample when the answer changes within EPS of the boundary."""
    shrunk = poly.buffer(-EPS, join_style="mitre")
    grown = poly.buffer(EPS, join_style="mitre")
    answer = pred(poly)
    assume(pred(shrunk) == answer == pred(grown))
    return answer


class Layout:
    """The default model's road under the names these tests use: its sizes, its shapely polygons
    and lines (the references), the pose generators aimed at its regions, and the references'
    answers."""

    def __init__(self, model):
        cfg = model.config
        self.road = road = model.road
        self.table = table = model.table
        self.hl, self.hw = cfg.czone_length / 2, cfg.czone_width / 2
        self.r_i, self.r_o = road.island_radius, road.outer_radius
        self.w, self.e = road.lane_width, road.arm_end
        self.ring_mid = self.r_i + cfg.ring_width / 2
        self.wrong_way_limit = math.radians(cfg.wrong_way_angle_deg)

        self.drivable = road.drivable_polygon
        shapely.prepare(self.drivable)
        self.markings = road.marking_lines
        self.entries = road.entry_lane_polygons
        self.exits = road.exit_lane_polygons

        # φ5's marking / wrong-exit-lane part alone: the road table with a wrong-way cosine no
        # heading can fall below (row 0, column 4 of the documented table layout).
        self.no_wrong_way = table.copy()
        self.no_wrong_way[G.ROW_ROAD, 4] = -2.0

        # c-zone anchors in its own frame: the 4 corners and the 4 edge midpoints
        hl, hw = self.hl, self.hw
        self.anchors = [(sx * hl, sy * hw) for sx in (1, -1) for sy in (1, -1)] + [
            (hl, 0.0),
            (-hl, 0.0),
            (0.0, hw),
            (0.0, -hw),
        ]

        self.road_edges = [self.drivable.exterior, self.drivable.interiors[0]]
        # the markings, the lanes' edges, and the arm mouths (where the markings and the lanes begin)
        self.lane_start, mouths = [], []
        for arm in range(G.N_ARMS):
            row, (u, n) = table[G.ROW_MARKINGS + arm], G.arm_axes(arm)
            self.lane_start.append(float(np.dot(row[:2], u) - row[4]))
            mouths.append(LineString([self.lane_start[arm] * u + t * self.w * n for t in (-1.0, 1.0)]))
        self.lane_edges = (
            list(self.markings) + [lane.exterior for lane in self.exits + self.entries] + mouths * 4
        )

        r_i, r_o, w, e = self.r_i, self.r_o, self.w, self.e
        # name -> (generator, parameter ranges: (lo, hi) floats or ("int", n) integers 0..n-1)
        self.regions = {
            "whole_map": (_whole_map, [(-e - 3, e + 3), (-e - 3, e + 3), ANGLE]),
            "island_edge": (_polar, [(r_i - 1.0, r_i + hl + 1.0), ANGLE, ANGLE]),
            "outer_edge": (_polar, [(r_o - hl - 1.0, r_o + hl + 1.0), ANGLE, ANGLE]),
            "arm_mouths": (_on_arm, [("int", 4), (r_o - 6.0, r_o + 10.0), (-w - 3.0, w + 3.0), ANGLE]),
            "arm_ends": (_on_arm, [("int", 4), (e - hl - 1.0, e + 1.0), (-w - 3.0, w + 3.0), ANGLE]),
            "flares": (self._near_flare, [("int", 8), (-0.3, 1.3), (-3.0, 3.0), ANGLE]),
            "markings": (_on_arm, [("int", 4), (r_o - 4.0, e + 3.0), (-hl - 1.0, hl + 1.0), ANGLE]),
            "road_edge": self._anchored(self.road_edges),  # a c-zone corner or side at the road's edge
            "lane_edge": self._anchored(self.lane_edges),  # ... at a marking or a lane's edge
            "points_near_road_edge": _near_line(self.road_edges),
            "points_near_lane_edge": _near_line(self.lane_edges),
        }
        self._strategies = {}

    def _near_flare(self, k, t, offset, heading):
        """Near the flare A-B of the east arm's north edge, moved by symmetry k onto any of the 8."""
        a, _, b = self.road.flare_points
        d = (b - a) / np.linalg.norm(b - a)
        p = a + t * (b - a) + offset * np.array([-d[1], d[0]])
        return _symmetry(k, float(p[0]), float(p[1]), heading)

    def _anchored(self, lines):
        """Poses whose c-zone has a corner or edge midpoint within 0.3 m of a point on ``lines``."""
        anchors = self.anchors

        def pose(which, t, anchor, heading, dx, dy):
            p = lines[int(which)].interpolate(t, normalized=True)
            ax, ay = anchors[int(anchor)]
            c, s = math.cos(heading), math.sin(heading)
            return p.x + dx - (c * ax - s * ay), p.y + dy - (s * ax + c * ay), heading

        return pose, [("int", len(lines)), (0.0, 1.0), ("int", len(anchors)), ANGLE, (-0.3, 0.3), (-0.3, 0.3)]

    def strategy(self, region):
        """The hypothesis strategy of a region's poses (built once)."""
        if region not in self._strategies:
            func, params = self.regions[region]
            parts = [st.integers(0, p[1] - 1) if p[0] == "int" else st.floats(p[0], p[1]) for p in params]
            self._strategies[region] = st.tuples(*parts).map(lambda args: func(*args))
        return self._strategies[region]

    def sample(self, region, count, seed):
        func, params = self.regions[region]
        rng = np.random.default_rng(seed)
        columns = [
            rng.integers(0, p[1], count) if p[0] == "int" else rng.uniform(p[0], p[1], count) for p in params
        ]
        return np.array([func(*args) for args in zip(*columns)], dtype=np.float64)

    # -- shapely references ----------------------------------------------------------------------

    def czone(self, pose, hl=None, hw=None) -> Polygon:
        hl, hw = self.hl if hl is None else hl, self.hw if hw is None else hw
        return Polygon(G.box_corners(pose[0], pose[1], pose[2], hl, hw))

    def off_road_ref(self, poly) -> bool:
        return not self.drivable.contains(poly)

    def marking_ref(self, poly, exit_arm) -> bool:
        if any(poly.intersects(line) for line in self.markings):
            return True
        return any(poly.intersection(self.exits[arm]).area > 0 for arm in range(G.N_ARMS) if arm != exit_arm)

    def locate_ref(self, x, y):
        point = Point(x, y)
        boundaries = [self.drivable.boundary] + [lane.boundary for lane in self.entries + self.exits]
        assume(min(boundary.distance(point) for boundary in boundaries) > EPS)
        if not self.drivable.contains(point):
            return G.OFF_ROAD, -1
        for arm in range(G.N_ARMS):
            if self.entries[arm].contains(point):
                return G.ENTRY_LANE, arm
            if self.exits[arm].contains(point):
                return G.EXIT_LANE, arm
        return G.RING, -1


@pytest.fixture(scope="module")
def layout(model) -> Layout:
    return Layout(model)


# -- the layout itself ---------------------------------------------------------------------------


def test_flares_are_the_configured_chamfers(cfg, layout):
    r_o, w = layout.r_o, layout.w
    a, m, b = layout.road.flare_points
    f = cfg.flare_length
    assert m[1] == pytest.approx(w) and np.hypot(*m) == pytest.approx(r_o)  # edge meets circle
    assert a[1] == pytest.approx(w) and a[0] - m[0] == pytest.approx(f)  # f along the arm edge
    assert np.hypot(*b) == pytest.approx(r_o)  # f along the outer circle
    assert (math.atan2(b[1], b[0]) - math.atan2(m[1], m[0])) * r_o == pytest.approx(f)


def test_drivable_polygon_is_the_layout(cfg, layout):
    """One polygon whose only hole is the island, with the area of ring + arms + 8 flares."""
    r_i, r_o, w, e = layout.r_i, layout.r_o, layout.w, layout.e
    assert layout.drivable.is_valid and layout.drivable.geom_type == "Polygon"
    assert len(layout.drivable.interiors) == 1  # no slivers between the flares and the polygonal circle
    assert Polygon(layout.drivable.interiors[0]).symmetric_difference(layout.road.island_polygon).area < 1e-9
    assert layout.road.island_polygon.area == pytest.approx(math.pi * r_i**2, rel=1e-3)
    ring = math.pi * (r_o**2 - r_i**2)
    # one arm beyond the outer circle: ∫_{-w}^{w} (E - sqrt(R_o² - y²)) dy
    arm = 2 * w * e - (w * math.sqrt(r_o**2 - w**2) + r_o**2 * math.asin(w / r_o))
    a, m, b = layout.road.flare_points
    triangle = 0.5 * abs((m[0] - a[0]) * (b[1] - a[1]) - (m[1] - a[1]) * (b[0] - a[0]))
    phi = cfg.flare_length / r_o
    flare = triangle - 0.5 * r_o**2 * (phi - math.sin(phi))  # minus the circular segment M-B
    assert layout.drivable.area == pytest.approx(ring + 4 * arm + 8 * flare, rel=1e-3)
    # the bounding box is the arms' ends
    assert layout.drivable.bounds == pytest.approx((-e, -e, e, e))


@pytest.mark.parametrize("arm", range(G.N_ARMS))
def test_lanes_and_marking_of_each_arm(arm, layout):
    """Two lanes of lane_width × arm_length on the arm, right-hand traffic, the marking between."""
    r_o, w, e, table = layout.r_o, layout.w, layout.e, layout.table
    u, n = G.arm_axes(arm)
    entry, exit_, marking = layout.entries[arm], layout.exits[arm], layout.markings[arm]
    # the lanes and the marking begin where the arm leaves the ring (at the latest where the
    # flares end) and run to the arm's end
    row = table[G.ROW_MARKINGS + arm]
    lane_start = layout.lane_start[arm]
    assert lane_start == pytest.approx(float(np.dot(row[:2], u) - row[4]))
    flare_end = layout.road.flare_points[0][0]
    assert r_o <= lane_start <= flare_end + 1e-9
    lane_length = e - lane_start
    for lane in (entry, exit_):
        assert lane.area == pytest.approx(w * lane_length)
        assert layout.drivable.buffer(1e-9).contains(lane)  # (up to rounding of the box corners)
    # right-hand traffic: each lane lies to the right of its direction of travel
    inward, outward = -u, u

    def right_of(direction, point):
        return direction[0] * point[1] - direction[1] * point[0] < 0  # cross(direction, point - axis)

    assert right_of(inward, np.array(entry.centroid.coords[0]))
    assert right_of(outward, np.array(exit_.centroid.coords[0]))
    # the marking is the lanes' shared edge, from the ring's outer circle to the arm's end
    assert marking.length == pytest.approx(lane_length)
    assert entry.intersection(exit_).area < 1e-9
    for lane in (entry, exit_):
        assert lane.exterior.buffer(1e-9).contains(marking)
    ends = sorted(marking.coords, key=lambda p: np.hypot(*p))
    np.testing.assert_allclose(ends, [lane_start * u, e * u], atol=1e-9)
    # compiled lane boxes carry the direction of travel
    np.testing.assert_allclose(table[G.ROW_ENTRY_LANES + arm, 2:4], inward, atol=1e-12)
    np.testing.assert_allclose(table[G.ROW_EXIT_LANES + arm, 2:4], outward, atol=1e-12)


def test_box_corners(layout):
    hl, hw = layout.hl, layout.hw
    corners = G.box_corners(1.0, 2.0, 0.0, hl, hw)
    np.testing.assert_allclose(
        corners, [[1 + hl, 2 - hw], [1 + hl, 2 + hw], [1 - hl, 2 + hw], [1 - hl, 2 - hw]]
    )
    turned = G.box_corners(1.0, 2.0, math.pi / 2, hl, hw)  # front-right is now east of the nose
    np.testing.assert_allclose(
        turned, [[1 + hw, 2 + hl], [1 - hw, 2 + hl], [1 - hw, 2 - hl], [1 + hw, 2 - hl]], atol=1e-12
    )
    poly = Polygon(G.box_corners(3.0, -4.0, 0.7, hl, hw))
    assert poly.is_valid and poly.exterior.is_ccw
    assert poly.area == pytest.approx(4 * hl * hw)
    assert poly.centroid.coords[0] == pytest.approx((3.0, -4.0))


# -- off-road ------------------------------------------------------------------------------------


def _check_off_road(layout, pose):
    expected = robust(layout.off_road_ref, layout.czone(pose))
    assert G.box_off_road(pose[0], pose[1], pose[2], layout.hl, layout.hw, layout.table) == expected
    assert bool(layout.road.czone_off_road(np.array([pose]))[0]) == expected


@pytest.mark.parametrize("region", [r for r in OFF_ROAD_REGIONS if r != "road_edge"])
@PROPERTY
@given(data=st.data())
def test_box_off_road_matches_shapely(region, data, layout):
    _check_off_road(layout, data.draw(layout.strategy(region), label="pose"))


@EDGE_PROPERTY
@given(data=st.data())
def test_box_off_road_at_the_road_edge(data, layout):
    _check_off_road(layout, data.draw(layout.strategy("road_edge"), label="pose"))


@PROPERTY
@given(data=st.data(), half_len=st.floats(0.2, 6.0), half_wid=st.floats(0.1, 3.0))
def test_box_off_road_any_box_size(data, half_len, half_wid, layout):
    """The compiled query is exact for any box, not only the default c-zone (e.g. the s-zone)."""
    regions = ["whole_map", "outer_edge", "flares", "island_edge", "road_edge"]
    pose = data.draw(st.one_of(*[layout.strategy(region) for region in regions]), label="pose")
    expected = robust(layout.off_road_ref, layout.czone(pose, half_len, half_wid))
    assert G.box_off_road(pose[0], pose[1], pose[2], half_len, half_wid, layout.table) == expected


def _vectorised_reference(predicate, polygons):
    """(answer, unambiguous) for arrays of shapely polygons, with the EPS exclusion of ``robust``."""
    answer = predicate(polygons)
    low = predicate(shapely.buffer(polygons, -EPS, join_style="mitre"))
    high = predicate(shapely.buffer(polygons, EPS, join_style="mitre"))
    return answer, (answer == low) & (answer == high)


@pytest.mark.parametrize("region", OFF_ROAD_REGIONS)
def test_czone_off_road_batch(region, layout):
    """The batch query over many poses at once; each focused region holds both answers."""
    poses = layout.sample(region, 4000, seed=zlib.crc32(region.encode()))  # stable across runs
    fast = layout.road.czone_off_road(poses)
    assert fast.shape == (len(poses),) and fast.dtype == bool
    polygons = shapely.polygons(np.array([G.box_corners(x, y, t, layout.hl, layout.hw) for x, y, t in poses]))
    expected, clear = _vectorised_reference(lambda p: ~shapely.contains(layout.drivable, p), polygons)
    assert clear.mean() > 0.9
    mismatches = np.flatnonzero(clear & (fast != expected))
    assert mismatches.size == 0, f"off-road mismatch at poses {poses[mismatches[:5]].tolist()}"
    assert 0.03 < expected[clear].mean() < 0.97, "the region must exercise both answers"
    # extra columns (speed) are ignored; a list of poses or one pose work too
    with_speed = np.column_stack([poses, np.full(len(poses), 3.0)])
    np.testing.assert_array_equal(layout.road.czone_off_road(with_speed), fast)
    np.testing.assert_array_equal(layout.road.czone_off_road(with_speed[:20].tolist()), fast[:20])
    assert layout.road.czone_off_road(poses[0]).tolist() == [fast[0]]


@pytest.mark.parametrize(
    "overrides",
    [
        {"flare_length": 0.0},
        {"ring_width": 7.0, "island_radius": 12.0, "lane_width": 3.0, "flare_length": 3.0},
        {"czone_length": 3.0, "czone_width": 1.0, "szone_length": 4.0, "szone_width": 1.5},
    ],
)
def test_other_layouts_match_shapely(overrides, cfg):
    """The layout and its compiled queries follow the config, not the default numbers."""
    config = cfg.replace(**overrides)
    road = RoundaboutModel(config).road
    drivable = road.drivable_polygon
    assert drivable.geom_type == "Polygon" and len(drivable.interiors) == 1
    hl, hw = config.czone_length / 2, config.czone_width / 2
    rng = np.random.default_rng(zlib.crc32(repr(overrides).encode()))
    n = 3000
    radius, angle = (
        rng.uniform(config.island_radius - 2, config.outer_radius + 8, n),
        rng.uniform(-math.pi, math.pi, n),
    )
    poses = np.column_stack(
        [radius * np.cos(angle), radius * np.sin(angle), rng.uniform(-math.pi, math.pi, n)]
    )
    polygons = shapely.polygons(np.array([G.box_corners(x, y, t, hl, hw) for x, y, t in poses]))
    expected, clear = _vectorised_reference(lambda p: ~shapely.contains(drivable, p), polygons)
    fast = road.czone_off_road(poses)
    assert clear.mean() > 0.9 and 0.1 < expected[clear].mean() < 0.95
    np.testing.assert_array_equal(fast[clear], expected[clear])


def test_off_road_hand_cases(layout):
    hl, hw, table = layout.hl, layout.hw, layout.table
    r_i, r_o, w, e = layout.r_i, layout.r_o, layout.w, layout.e
    on_ring = (r_i + hw + 0.05, 0.0, math.pi / 2)  # inner long side 0.05 m clear of the island
    assert not G.box_off_road(*on_ring, hl, hw, table)
    into_island = (r_i + hw - 0.05, 0.0, math.pi / 2)
    assert G.box_off_road(*into_island, hl, hw, table)
    over_edge = _on_arm(0, e - hl + 0.05, w / 2, math.pi)  # rear 0.05 m beyond the arm's end
    assert G.box_off_road(*over_edge, hl, hw, table)
    assert not G.box_off_road(*_on_arm(0, e - hl - 0.05, w / 2, math.pi), hl, hw, table)
    # a corner between two arms, beyond the flares, is off the road
    corner = _polar(r_o + 3.0, math.pi / 4, 0.0)
    assert G.box_off_road(*corner, hl, hw, table)
    # the middle of a flare triangle is road
    a, m, b = layout.road.flare_points
    centroid = (a + m + b) / 3
    assert layout.drivable.contains(Point(centroid)) and np.hypot(*centroid) > r_o
    assert G.locate_point(centroid[0], centroid[1], table) == (G.RING, -1)


# -- locate --------------------------------------------------------------------------------------


def _check_locate(layout, x, y):
    expected = layout.locate_ref(x, y)
    assert G.locate_point(x, y, layout.table) == expected
    regions, arms = layout.road.locate(np.array([[x, y]]))
    assert (int(regions[0]), int(arms[0])) == expected


@pytest.mark.parametrize(
    "region", ["whole_map", "island_edge", "outer_edge", "arm_mouths", "arm_ends", "flares", "markings"]
)
@PROPERTY
@given(data=st.data())
def test_locate_matches_shapely(region, data, layout):
    x, y, _ = data.draw(layout.strategy(region), label="point")
    _check_locate(layout, x, y)


@pytest.mark.parametrize("region", ["points_near_road_edge", "points_near_lane_edge"])
@EDGE_PROPERTY
@given(data=st.data())
def test_locate_at_edges(region, data, layout):
    x, y, _ = data.draw(layout.strategy(region), label="point")
    _check_locate(layout, x, y)


def test_locate_batch_covers_every_region(layout):
    points = np.vstack([layout.sample(name, 1500, seed=i)[:, :2] for i, name in enumerate(layout.regions)])
    regions, arms = layout.road.locate(points)
    assert regions.shape == arms.shape == (len(points),)
    for i in range(0, len(points), 7):
        assert (regions[i], arms[i]) == G.locate_point(points[i, 0], points[i, 1], layout.table)
    # the shapely reference, vectorised
    geoms = shapely.points(points)
    edges = [layout.drivable.boundary] + [lane.boundary for lane in layout.entries + layout.exits]
    clear = np.min([shapely.distance(edge, geoms) for edge in edges], axis=0) > EPS
    expected_region = np.where(shapely.contains(layout.drivable, geoms), G.RING, G.OFF_ROAD)
    expected_arm = np.full(len(points), -1)
    for arm in range(G.N_ARMS):
        for kind, lane in ((G.ENTRY_LANE, layout.entries[arm]), (G.EXIT_LANE, layout.exits[arm])):
            inside = shapely.contains(lane, geoms)
            expected_region[inside], expected_arm[inside] = kind, arm
    assert clear.mean() > 0.8
    np.testing.assert_array_equal(regions[clear], expected_region[clear])
    np.testing.assert_array_equal(arms[clear], expected_arm[clear])
    found = set(zip(regions.tolist(), arms.tolist()))
    expected = {(G.OFF_ROAD, -1), (G.RING, -1)} | {
        (kind, arm) for kind in (G.ENTRY_LANE, G.EXIT_LANE) for arm in range(4)
    }
    assert found == expected


# -- markings and wrong exit lanes ------------------------------------------------------------


def _check_marking(layout, pose, exit_arm):
    hl, hw, table, no_wrong_way = layout.hl, layout.hw, layout.table, layout.no_wrong_way
    expected = robust(lambda poly: layout.marking_ref(poly, exit_arm), layout.czone(pose))
    assert G.box_direction_violation(pose[0], pose[1], pose[2], hl, hw, exit_arm, no_wrong_way) == expected
    if expected:  # the full φ5 test adds the wrong-way condition to this one
        assert G.box_direction_violation(pose[0], pose[1], pose[2], hl, hw, exit_arm, table)


@pytest.mark.parametrize("region", ["markings", "arm_mouths", "whole_map", "outer_edge"])
@PROPERTY
@given(data=st.data())
def test_marking_and_exit_lane_match_shapely(region, data, layout):
    _check_marking(
        layout,
        data.draw(layout.strategy(region), label="pose"),
        data.draw(st.integers(0, 3), label="exit_arm"),
    )


@EDGE_PROPERTY
@given(data=st.data(), exit_arm=st.integers(0, 3))
def test_marking_and_exit_lane_at_lane_edges(data, exit_arm, layout):
    _check_marking(layout, data.draw(layout.strategy("lane_edge"), label="pose"), exit_arm)


@pytest.mark.parametrize("region", ["markings", "lane_edge"])
def test_marking_batch_holds_both_answers(region, layout):
    hl, hw = layout.hl, layout.hw
    poses = layout.sample(region, 3000, seed=7)
    exit_arms = np.random.default_rng(8).integers(0, 4, len(poses))
    polygons = shapely.polygons(np.array([G.box_corners(x, y, t, hl, hw) for x, y, t in poses]))
    fast = np.array(
        [
            G.box_direction_violation(x, y, t, hl, hw, int(e), layout.no_wrong_way)
            for (x, y, t), e in zip(poses, exit_arms)
        ]
    )
    lines = shapely.union_all(layout.markings)
    exits = np.array(layout.exits, dtype=object)

    def reference(polys):
        crossing = shapely.intersects(polys, lines)
        areas = np.column_stack([shapely.area(shapely.intersection(polys, exits[arm])) for arm in range(4)])
        areas[np.arange(len(polys)), exit_arms] = 0.0
        return crossing | (areas > 0).any(axis=1)

    expected, clear = _vectorised_reference(reference, polygons)
    assert clear.mean() > 0.9
    assert np.array_equal(fast[clear], expected[clear])
    assert 0.2 < expected[clear].mean() < 0.9


@pytest.mark.parametrize("arm", range(G.N_ARMS))
def test_exit_lane_of_the_objective_is_allowed(arm, layout):
    hl, hw, r_o, w, table = layout.hl, layout.hw, layout.r_o, layout.w, layout.table
    outward = arm * math.pi / 2
    out = _on_arm(arm, r_o + 8.0, -w / 2, outward)
    for exit_arm in range(G.N_ARMS):
        assert G.box_direction_violation(*out, hl, hw, exit_arm, table) == (exit_arm != arm)
    straddling = _on_arm(arm, r_o + 8.0, 0.0, outward)  # on the marking: never allowed
    assert all(G.box_direction_violation(*straddling, hl, hw, e, table) for e in range(G.N_ARMS))
    # a c-zone whose side just reaches the marking touches it without crossing it
    touching = _on_arm(arm, r_o + 8.0, -hw - 1e-9, outward)
    assert not G.box_direction_violation(*touching, hl, hw, arm, table)
    assert G.box_direction_violation(*_on_arm(arm, r_o + 8.0, -hw + 0.01, outward), hl, hw, arm, table)


# -- wrong way -------------------------------------------------------------------------------------


@pytest.mark.parametrize("angle_deg", [0, 45, 100, 135, 200, 225, 280, 315])
def test_clockwise_on_the_ring_is_flagged(angle_deg, layout):
    hl, hw, table = layout.hl, layout.hw, layout.table
    angle = math.radians(angle_deg)
    ccw = _polar(layout.ring_mid, angle, angle + math.pi / 2)
    cw = _polar(layout.ring_mid, angle, angle - math.pi / 2)
    for exit_arm in range(G.N_ARMS):
        assert not G.box_direction_violation(*ccw, hl, hw, exit_arm, table)
        assert G.box_direction_violation(*cw, hl, hw, exit_arm, table)


@pytest.mark.parametrize("delta", [0.0, 0.5, 1.0, -1.0])
def test_wrong_way_threshold_on_the_ring(delta, layout):
    """Flagged exactly beyond wrong_way_angle_deg off the counter-clockwise direction."""
    hl, hw, table = layout.hl, layout.hw, layout.table
    ring_mid, limit = layout.ring_mid, layout.wrong_way_limit
    angle = math.radians(135)
    tangent = angle + math.pi / 2
    for side in (1.0, -1.0):
        within = _polar(ring_mid, angle, tangent + side * (limit - math.radians(1.0) - abs(delta) * 0.3))
        beyond = _polar(ring_mid, angle, tangent + side * (limit + math.radians(1.0) + abs(delta) * 0.3))
        assert not G.box_direction_violation(*within, hl, hw, 0, table)
        assert G.box_direction_violation(*beyond, hl, hw, 0, table)


@pytest.mark.parametrize("arm", range(G.N_ARMS))
def test_wrong_way_on_arm_lanes(arm, layout):
    hl, hw, r_o, w, table = layout.hl, layout.hw, layout.r_o, layout.w, layout.table
    objective = (arm + 1) % 4
    inward_on_entry = _on_arm(arm, r_o + 10.0, w / 2, arm * math.pi / 2 + math.pi)
    outward_on_entry = _on_arm(arm, r_o + 10.0, w / 2, arm * math.pi / 2)
    assert not G.box_direction_violation(*inward_on_entry, hl, hw, objective, table)
    assert G.box_direction_violation(*outward_on_entry, hl, hw, objective, table)
    # on the exit lane of the objective arm (allowed), driving in is the wrong way
    outward_on_exit = _on_arm(arm, r_o + 10.0, -w / 2, arm * math.pi / 2)
    inward_on_exit = _on_arm(arm, r_o + 10.0, -w / 2, arm * math.pi / 2 + math.pi)
    assert not G.box_direction_violation(*outward_on_exit, hl, hw, arm, table)
    assert G.box_direction_violation(*inward_on_exit, hl, hw, arm, table)
    # the marking/lane part alone does not see the heading
    assert not G.box_direction_violation(*inward_on_exit, hl, hw, arm, layout.no_wrong_way)


# -- oriented boxes ------------------------------------------------------------------------------

BOX = st.tuples(
    st.floats(-6, 6), st.floats(-6, 6), st.floats(*ANGLE), st.floats(0.1, 5.0), st.floats(0.1, 3.0)
)


def _overlap(a, b):
    return G.boxes_overlap(
        a[0],
        a[1],
        math.cos(a[2]),
        math.sin(a[2]),
        a[3],
        a[4],
        b[0],
        b[1],
        math.cos(b[2]),
        math.sin(b[2]),
        b[3],
        b[4],
    )


@PROPERTY
@given(a=BOX, b=BOX)
def test_boxes_overlap_matches_shapely(a, b):
    pa, pb = Polygon(G.box_corners(*a)), Polygon(G.box_corners(*b))
    expected = robust(lambda p: p.intersection(pb).area > 0, pa)
    assert _overlap(a, b) == expected
    assert _overlap(b, a) == expected


@PROPERTY
@given(a=BOX, segment=st.tuples(st.floats(-6, 6), st.floats(-6, 6), st.floats(*ANGLE), st.floats(0.1, 8.0)))
def test_box_against_segment_matches_shapely(a, segment):
    """A zero half-width box is a segment (how the markings are stored)."""
    x, y, t, half = segment
    line = LineString(
        [(x - half * math.cos(t), y - half * math.sin(t)), (x + half * math.cos(t), y + half * math.sin(t))]
    )
    expected = robust(lambda p: p.intersects(line), Polygon(G.box_corners(*a)))
    assert _overlap(a, (x, y, t, half, 0.0)) == expected


def test_boxes_overlap_hand_cases(layout):
    hl, hw = layout.hl, layout.hw
    a = (0.0, 0.0, 0.0, hl, hw)
    assert _overlap(a, a)
    assert _overlap(a, (0.0, 0.0, 0.3, 0.5, 0.2))  # contained
    assert not _overlap(a, (2 * hl, 0.0, 0.0, hl, hw))  # end to end, touching
    assert _overlap(a, (2 * hl - 1e-6, 0.0, 0.0, hl, hw))
    assert not _overlap(a, (0.0, 2 * hw, 0.0, hl, hw))  # side by side, touching
    assert not _overlap(a, (hl + hw, 0.0, math.pi / 2, hl, hw))  # T-bone, touching
    assert _overlap(a, (hl + hw - 1e-6, 0.0, math.pi / 2, hl, hw))
    # diagonal: corner to corner of two squares rotated by 45° is separated by a diagonal axis
    d = math.sqrt(2) * 1.0 + 1.0 + 1e-6
    assert not _overlap((0.0, 0.0, math.pi / 4, 1.0, 1.0), (d, 0.0, 0.0, 1.0, 1.0))


# -- routes ----------------------------------------------------------------------------------------

ALL_ROUTES = [(entry, exit_) for entry in range(4) for exit_ in range(4) if entry != exit_]


def _polar_angles(points):
    return np.unwrap(np.arctan2(points[:, 1], points[:, 0]))


def test_route_south_to_west_goes_counter_clockwise(model):
    """The trap of docs/design.md section 2: the west exit is 90° clockwise of the south arm, but the
    route must go 270° the other way round."""
    route = model.route(3, 2)
    angles = _polar_angles(route[:, :2])
    assert np.all(np.diff(angles) > 0)
    sweep = math.degrees(angles[-1] - angles[0])
    # both lanes sit beside the arms' axes: the entry lane on the counter-clockwise side
    assert 270.0 - 45.0 < sweep < 270.0
    assert math.atan2(route[0, 1], route[0, 0]) == pytest.approx(-math.pi / 2, abs=0.5)  # starts south
    assert math.atan2(route[-1, 1], route[-1, 0]) == pytest.approx(math.pi, abs=0.5)  # ends west


@pytest.mark.parametrize(("entry", "exit_"), ALL_ROUTES)
def test_route_shape(entry, exit_, model, cfg, layout):
    r_o, w, e, table = layout.r_o, layout.w, layout.e, layout.table
    route = model.route(entry, exit_)
    points, directions = route[:, :2], route[:, 2:4]
    assert not route.flags.writeable
    # counter-clockwise all the way, never more than one turn
    angles = _polar_angles(points)
    assert np.all(np.diff(angles) > 0)
    turn = ((exit_ - entry) % 4) * 90.0
    assert turn - 45.0 < math.degrees(angles[-1] - angles[0]) < turn
    # unit directions, each one counter-clockwise about the centre and along the route's order
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)
    tangential = (-points[:, 1] * directions[:, 0] + points[:, 0] * directions[:, 1]) / np.linalg.norm(
        points, axis=1
    )
    assert np.all(tangential > 0)
    steps = np.diff(points, axis=0)
    assert np.all(np.einsum("ij,ij->i", steps, directions[1:]) > 0)
    assert np.all(np.einsum("ij,ij->i", steps, directions[:-1]) > 0)
    # entry lane of the entry arm, then the ring, then the exit lane of the exit arm
    inside = np.max(np.abs(points), axis=1) < e - 1e-6
    located = [G.locate_point(x, y, table) for x, y in points[inside]]
    sequence = [located[0]] + [b for a, b in zip(located, located[1:]) if b != a]
    assert sequence == [(G.ENTRY_LANE, entry), (G.RING, -1), (G.EXIT_LANE, exit_)]
    # the objective: on the exit lane's centre line, exit_reference_distance beyond the ring,
    # with a gate only as wide as the exit lane
    u, n = G.arm_axes(exit_)
    np.testing.assert_allclose(points[-1], (r_o + cfg.exit_reference_distance) * u - n * w / 2, atol=1e-9)
    assert route[-1, 4] == pytest.approx(w / 2)
    # rest: the L1 length of the route from each point to the end
    legs = np.abs(steps).sum(axis=1)
    np.testing.assert_allclose(route[:, 5], np.append(np.cumsum(legs[::-1])[::-1], 0.0), atol=1e-9)


def _lowest_exit_reference(config):
    """The smallest exit_reference_distance a config accepts, found by asking it."""
    low, high = 1.0, config.arm_length
    for _ in range(40):
        mid = (low + high) / 2
        try:
            config.replace(exit_reference_distance=mid)
            high = mid
        except ValueError:
            low = mid
    return high


@pytest.mark.parametrize(
    "overrides",
    [
        {"turn_path_radius": 4.0},
        {"turn_path_radius": 14.0, "route_spacing": 1.0},
        {"ring_width": 7.0, "island_radius": 12.0},
        {"lane_width": 3.0, "flare_length": 3.0, "route_spacing": 5.0},
        {"exit_reference_distance": "lowest"},
    ],
)
def test_routes_of_other_layouts_go_forward(overrides, cfg):
    """Every valid config gives routes that go counter-clockwise and never double back."""
    config = cfg
    overrides = dict(overrides)
    if overrides.get("exit_reference_distance") == "lowest":
        overrides["exit_reference_distance"] = _lowest_exit_reference(cfg) + 1e-6
    config = cfg.replace(**overrides)
    model = RoundaboutModel(config)
    for entry, exit_ in ALL_ROUTES:
        route = model.route(entry, exit_)
        points, directions = route[:, :2], route[:, 2:4]
        assert np.all(np.diff(_polar_angles(points)) > 0)
        steps = np.diff(points, axis=0)
        assert np.all(np.einsum("ij,ij->i", steps, directions[1:]) > 0), (entry, exit_)
        u, n = G.arm_axes(exit_)
        np.testing.assert_allclose(
            points[-1],
            (config.outer_radius + config.exit_reference_distance) * u - n * config.lane_width / 2,
            atol=1e-9,
        )


@pytest.mark.parametrize(("entry", "exit_"), ALL_ROUTES)
def test_following_a_route_is_clean(entry, exit_, model, layout):
    """A car on any route point it can reach (its c-zone inside the map), heading along the
    route, is on the road and breaks no marking."""
    hl, hw, e, table = layout.hl, layout.hw, layout.e, layout.table
    route = model.route(entry, exit_)
    reachable = np.max(np.abs(route[:, :2]), axis=1) <= e - hl
    assert reachable.sum() >= len(route) - 2
    for x, y, dx, dy, _, _ in route[reachable]:
        heading = math.atan2(dy, dx)
        assert not G.box_off_road(x, y, heading, hl, hw, table), (x, y)
        assert not G.box_direction_violation(x, y, heading, hl, hw, exit_, table), (x, y)


@pytest.mark.parametrize(("entry", "exit_"), ALL_ROUTES)
def test_gates_advance_as_a_car_drives_through(entry, exit_, model):
    route = model.route(entry, exit_)
    points = route[:, :2]
    k_last = len(route)
    index = 0
    for k in range(len(route)):
        previous = points[k - 1] if k else points[0] - route[0, 2:4]
        step = (points[k] - previous) / np.linalg.norm(points[k] - previous)
        before = points[k] - 1e-3 * step
        # approaching point k along the route: the car has passed exactly the gates before it
        index = advance_route(before[0], before[1], route, index)
        assert index == k
        index = advance_route(points[k, 0], points[k, 1], route, index)
        assert index == k + 1
    assert index == k_last  # objective reached
    # walking the route in small steps never moves the index backwards
    index, seen = 0, []
    for a, b in zip(points[:-1], points[1:]):
        for t in np.linspace(0.0, 1.0, 8, endpoint=False):
            p = a + t * (b - a)
            index = advance_route(p[0], p[1], route, index)
            seen.append(index)
    assert seen == sorted(seen) and seen[-1] == k_last - 1


@pytest.mark.parametrize("exit_", range(4))
def test_objective_needs_the_exit_lane(exit_, model, layout):
    route = model.route((exit_ + 1) % 4, exit_)
    last = len(route) - 1
    u, n = G.arm_axes(exit_)
    goal = route[last, :2]
    assert advance_route(*(goal + 0.5 * u), route, last) == last + 1
    # beside the goal on the entry-lane side of the marking: not reached
    assert advance_route(*(goal + 0.5 * u + layout.w * n), route, last) == last
    # just short of it: not reached
    assert advance_route(*(goal - 0.5 * u), route, last) == last

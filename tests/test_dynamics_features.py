"""Eq. (1) with speed saturation, the features φ1..φ6 with hand-placed cars, and R = wᵀΦ in the env."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roundabout_env import Action, RoundaboutConfig, RoundaboutModel
from roundabout_env import geometry as G
from roundabout_env.dynamics import step_pose, wrap_angle
from roundabout_env.env import start_route_index
from roundabout_env.features import FEATURE_NAMES, car_features, stage_reward
from roundabout_env.routes import advance_route

CFG = RoundaboutConfig()
MODEL = RoundaboutModel(CFG)
HL, HW = CFG.czone_length / 2, CFG.czone_width / 2
SHL, SHW = CFG.szone_length / 2, CFG.szone_width / 2
R_I, R_O, W = CFG.island_radius, CFG.outer_radius, CFG.lane_width
E = MODEL.road.arm_end
RING_MID = R_I + CFG.ring_width / 2
COLLISION, OFF_ROAD, DISTANCE, SAFETY, MARKING, SPEED = range(6)


def on_arm(arm, along, lateral, heading_offset, speed=0.0):
    """A pose on an arm: ``along`` its outward axis, ``lateral`` to its counter-clockwise side
    (the entry-lane side), heading measured from the outward direction."""
    u, n = G.arm_axes(arm)
    x, y = along * u + lateral * n
    return np.array([x, y, wrap_angle(arm * math.pi / 2 + heading_offset), speed])


def on_ring(angle, radius=RING_MID, speed=0.0, heading_offset=0.0):
    """A pose on the ring at polar ``angle``, heading counter-clockwise (plus an offset)."""
    return np.array(
        [
            radius * math.cos(angle),
            radius * math.sin(angle),
            wrap_angle(angle + math.pi / 2 + heading_offset),
            speed,
        ]
    )


def relative(pose, ahead, left, heading_offset, speed=0.0):
    """The pose ``ahead`` and ``left`` of ``pose`` in its own frame, turned by heading_offset."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array(
        [
            pose[0] + ahead * c - left * s,
            pose[1] + ahead * s + left * c,
            wrap_angle(pose[2] + heading_offset),
            speed,
        ]
    )


def phi(pose, route=(0, 2), other=None, index=None):
    """Φ of a car at ``pose`` on ``route`` against ``other`` (None: no other car on the road)."""
    path = MODEL.route(*route)
    if index is None:
        index = start_route_index(pose, path)
    other_pose = np.zeros(4) if other is None else np.asarray(other, dtype=np.float64)
    return car_features(
        np.asarray(pose, dtype=np.float64),
        path,
        index,
        route[1],
        other_pose,
        other is not None,
        MODEL.table,
        MODEL.zones,
    )


LANE_START = float(np.dot(MODEL.table[G.ROW_MARKINGS, :2], (1.0, 0.0)) - MODEL.table[G.ROW_MARKINGS, 4])
MID_ARM = (LANE_START + E) / 2  # half-way along an arm's lanes, well clear of flares and ends


# -- dynamics -------------------------------------------------------------------------------------


@pytest.mark.parametrize("action", list(Action))
def test_eq1_by_hand(action):
    x, y, heading, speed = 3.0, -2.0, 0.7, 3.0
    a, omega = CFG.actions[action]
    dt = CFG.dt
    out = step_pose(x, y, heading, speed, a, omega, dt, CFG.v_max)
    expected = (
        x + speed * math.cos(heading) * dt,  # old speed and heading
        y + speed * math.sin(heading) * dt,
        heading + omega * dt,
        speed + a * dt,  # 3 ± 2.5·0.25 or 3 − 5·0.25 stays inside [0, v_max]
    )
    np.testing.assert_allclose(out, (expected[0], expected[1], expected[2], expected[3]), rtol=0, atol=1e-12)


def test_position_uses_the_old_speed_and_heading():
    a, omega = CFG.actions[Action.ACCELERATE]
    x, y, _, v = step_pose(0.0, 0.0, 0.0, 2.0, a, omega, CFG.dt, CFG.v_max)
    assert x == pytest.approx(2.0 * CFG.dt) and v == pytest.approx(2.0 + a * CFG.dt)
    assert x != pytest.approx(v * CFG.dt)
    _, omega = CFG.actions[Action.TURN_LEFT]
    x, y, heading, _ = step_pose(0.0, 0.0, 0.0, 2.0, 0.0, omega, CFG.dt, CFG.v_max)
    assert (x, y) == (pytest.approx(2.0 * CFG.dt), 0.0)  # moved along the old heading
    assert heading == pytest.approx(omega * CFG.dt)


@pytest.mark.parametrize(
    ("speed", "action", "expected"),
    [
        (0.0, Action.HARD_BRAKE, 0.0),
        (0.0, Action.DECELERATE, 0.0),
        (1.0, Action.HARD_BRAKE, 0.0),  # 1 − 5·0.25 < 0
        (CFG.v_max, Action.ACCELERATE, CFG.v_max),
        (CFG.v_max - 0.5, Action.ACCELERATE, CFG.v_max),  # 4.5 + 0.625 > 5
        (CFG.v_max, Action.MAINTAIN, CFG.v_max),
    ],
)
def test_speed_saturates(speed, action, expected):
    a, omega = CFG.actions[action]
    x, y, _, v = step_pose(1.0, 1.0, 0.3, speed, a, omega, CFG.dt, CFG.v_max)
    assert v == expected
    assert (x, y) == (
        pytest.approx(1.0 + speed * math.cos(0.3) * CFG.dt),
        pytest.approx(1.0 + speed * math.sin(0.3) * CFG.dt),
    )


def test_heading_wraps():
    turn = CFG.actions[Action.TURN_LEFT][1] * CFG.dt
    _, _, heading, _ = step_pose(
        0.0, 0.0, math.pi - 0.1, 1.0, 0.0, CFG.actions[Action.TURN_LEFT][1], CFG.dt, CFG.v_max
    )
    assert heading == pytest.approx(math.pi - 0.1 + turn - 2 * math.pi)
    _, _, heading, _ = step_pose(
        0.0, 0.0, -math.pi + 0.05, 1.0, 0.0, CFG.actions[Action.TURN_RIGHT][1], CFG.dt, CFG.v_max
    )
    assert heading == pytest.approx(-math.pi + 0.05 - turn + 2 * math.pi)
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(-math.pi)


@settings(max_examples=300, deadline=None)
@given(st.floats(-100.0, 100.0))
def test_wrap_angle_range(angle):
    wrapped = wrap_angle(angle)
    assert -math.pi <= wrapped < math.pi
    assert math.cos(wrapped) == pytest.approx(math.cos(angle), abs=1e-9)
    assert math.sin(wrapped) == pytest.approx(math.sin(angle), abs=1e-9)


def test_env_step_applies_eq1(placed_env):
    start = [on_arm(0, R_O + 20, W / 2, math.pi, 3.0), on_arm(2, R_O + 20, W / 2, math.pi, 4.0)]
    env, _, _ = placed_env(start, [(0, 2), (2, 1)])
    actions = {"car_0": int(Action.TURN_LEFT), "car_1": int(Action.ACCELERATE)}
    env.step(actions)
    for i, agent in enumerate(("car_0", "car_1")):
        x, y, heading, speed = start[i]
        a, omega = CFG.actions[actions[agent]]
        expected = [
            x + speed * math.cos(heading) * CFG.dt,
            y + speed * math.sin(heading) * CFG.dt,
            wrap_angle(heading + omega * CFG.dt),
            min(speed + a * CFG.dt, CFG.v_max),
        ]
        np.testing.assert_allclose(env.state()[i], expected, atol=1e-12)


# -- φ1 and φ4: c-zones and s-zones --------------------------------------------------------------

# (ahead, left, heading offset) of the other car in the own car's frame -> (φ1, φ4); the cases
# whose zones touch exactly are exact only in an axis-aligned frame, elsewhere they are moved
# apart by 1e-9 m against rounding.
PAIRS = [
    ((0.0, 2 * HW - 0.1, 0.0), (-1.0, -1.0)),  # side by side, c-zones overlap
    ((0.0, 2 * HW, 0.0), (0.0, -1.0)),  # side by side, c-zones touch: only the s-zones overlap
    ((0.0, 2 * SHW - 0.01, 0.0), (0.0, -1.0)),
    ((0.0, 2 * SHW, 0.0), (0.0, 0.0)),  # s-zones touch
    ((2 * HL - 0.1, 0.0, 0.0), (-1.0, -1.0)),  # in line
    ((2 * HL, 0.0, 0.0), (0.0, -1.0)),
    ((2 * SHL - 0.1, 0.0, 0.0), (0.0, -1.0)),
    ((2 * SHL, 0.0, 0.0), (0.0, 0.0)),
    ((-(2 * HL - 0.1), 0.0, math.pi), (-1.0, -1.0)),  # head-on from behind
    ((HL + HW - 0.05, 0.0, math.pi / 2), (-1.0, -1.0)),  # T-bone
    ((HL + HW, 0.0, math.pi / 2), (0.0, -1.0)),  # T-bone, touching c-zones
    ((SHL + SHW, 0.0, math.pi / 2), (0.0, 0.0)),  # T-bone, touching s-zones
    ((HL + HW + 0.05, 0.0, math.pi / 2), (0.0, -1.0)),
]


def _touching(placement):
    ahead, left, turn = placement
    if turn == 0.0 or turn == math.pi:
        return left in (2 * HW, 2 * SHW) or abs(ahead) in (2 * HL, 2 * SHL)
    return ahead in (HL + HW, SHL + SHW)


@pytest.mark.parametrize(("placement", "expected"), PAIRS)
@pytest.mark.parametrize("where", ["axis_aligned", "ring", "entry_lane"])
def test_zone_overlap_features(placement, expected, where):
    own = {
        "axis_aligned": np.array([MID_ARM, -W / 2, 0.0, 0.0]),  # east exit lane, heading east
        "ring": on_ring(math.radians(135)),
        "entry_lane": on_arm(1, MID_ARM, W / 2, math.pi),
    }[where]
    if where != "axis_aligned" and _touching(placement):
        ahead, left, turn = placement
        placement = (ahead + math.copysign(1e-9, ahead) * (ahead != 0), left + 1e-9 * (left != 0), turn)
    other = relative(own, *placement)
    f = phi(own, route=(1, 3) if where == "entry_lane" else (0, 2), other=other)
    assert (f[COLLISION], f[SAFETY]) == expected
    g = phi(other, route=(2, 0), other=own)  # symmetric
    assert (g[COLLISION], g[SAFETY]) == expected
    # a car that has left the road is no one's obstacle
    h = phi(own, route=(0, 2), other=None)
    assert (h[COLLISION], h[SAFETY]) == (0.0, 0.0)


def test_pair_features_leave_own_features_alone():
    own = on_ring(math.radians(135))
    alone = phi(own)
    crowded = phi(own, other=relative(own, 0.0, 0.5, 0.0))
    assert crowded[COLLISION] == -1.0 and crowded[SAFETY] == -1.0
    np.testing.assert_array_equal(
        alone[[OFF_ROAD, DISTANCE, MARKING, SPEED]], crowded[[OFF_ROAD, DISTANCE, MARKING, SPEED]]
    )


# -- φ2: off road -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("pose", "expected"),
    [
        (on_arm(0, MID_ARM, W / 2, math.pi), 0.0),  # entry lane centre
        (on_arm(0, MID_ARM, -W / 2, 0.0), 0.0),  # exit lane centre
        (on_ring(math.radians(45)), 0.0),  # ring centre line
        (on_ring(math.radians(45), radius=R_I + HW + 0.05), 0.0),  # inner side just clear of the island
        (on_ring(math.radians(45), radius=R_I + HW - 0.05), -1.0),  # across the island edge
        (np.array([0.0, 0.0, 0.0, 0.0]), -1.0),  # on the island
        (on_arm(0, MID_ARM, W - HW - 0.05, math.pi), 0.0),  # side of the c-zone just inside the arm
        (on_arm(0, MID_ARM, W - HW + 0.05, math.pi), -1.0),  # ... just over the arm's edge
        (on_arm(0, E - HL - 0.05, W / 2, math.pi), 0.0),  # rear just inside the arm's end
        (on_arm(0, E - HL + 0.05, W / 2, math.pi), -1.0),
        (on_ring(math.radians(45), radius=R_O + 3.0), -1.0),  # in a corner between two arms
    ],
)
def test_off_road_feature(pose, expected):
    assert phi(pose)[OFF_ROAD] == expected


def test_outer_edge_of_the_ring():
    """Tangent to the ring half-way between two arms, where the outer circle is the road's edge
    (the property tests of test_geometry.py cover the flares on either side): the middle of the
    c-zone's outer side leaves the road as soon as it passes R_o."""
    _, _, b = MODEL.road.flare_points
    assert math.degrees(math.atan2(b[1], b[0])) < 45.0  # the flares end before 45°
    assert phi(on_ring(math.radians(45), radius=R_O - HW + 0.02))[OFF_ROAD] == -1.0
    assert phi(on_ring(math.radians(45), radius=R_O - HW - 0.3))[OFF_ROAD] == 0.0


# -- φ5: markings, wrong exit lanes, wrong way ----------------------------------------------------------


@pytest.mark.parametrize(
    ("pose", "route", "expected"),
    [
        (on_arm(0, MID_ARM, W / 2, math.pi), (0, 2), 0.0),  # own entry lane, heading in
        (on_arm(0, MID_ARM, 0.0, math.pi), (0, 2), -1.0),  # straddling the marking
        (on_arm(0, MID_ARM, HW + 0.05, math.pi), (0, 2), 0.0),  # c-zone side just clear of it
        (on_arm(0, MID_ARM, HW - 0.05, math.pi), (0, 2), -1.0),  # ... just across it
        (on_arm(1, MID_ARM, -W / 2, 0.0), (0, 2), -1.0),  # in the north exit lane, bound west
        (on_arm(1, MID_ARM, -W / 2, 0.0), (0, 1), 0.0),  # ... bound north: its objective lane
        (on_arm(0, MID_ARM, -W / 2, 0.0), (0, 2), -1.0),  # back out of its own arm
        (on_ring(math.radians(100)), (0, 2), 0.0),  # counter-clockwise on the ring
        (on_ring(math.radians(100), heading_offset=math.pi), (0, 2), -1.0),  # clockwise
        (on_arm(0, MID_ARM, W / 2, 0.0), (0, 2), -1.0),  # out along an entry lane
        (on_arm(2, MID_ARM, -W / 2, math.pi), (0, 2), -1.0),  # in along its objective exit lane
    ],
)
def test_marking_feature(pose, route, expected):
    f = phi(pose, route=route)
    assert f[MARKING] == expected
    assert f[OFF_ROAD] == 0.0  # all of these are on the road


# -- φ3: distance to go along the route ------------------------------------------------------------


def _distance_to_go(pose, route, index):
    """Computed from the route's points alone: L1 to the current point, then L1 point to point;
    0 once the objective is reached."""
    points = route[:, :2]
    if index >= len(points):
        return 0.0
    k = index
    rest = sum(
        abs(points[j + 1, 0] - points[j, 0]) + abs(points[j + 1, 1] - points[j, 1])
        for j in range(k, len(points) - 1)
    )
    return abs(points[k, 0] - pose[0]) + abs(points[k, 1] - pose[1]) + rest


@pytest.mark.parametrize(
    ("pose", "route"),
    [
        (on_arm(3, R_O + 20.0, W / 2, math.pi), (3, 2)),  # south entry lane, bound west
        (on_arm(3, R_O + 3.0, W / 2, math.pi), (3, 2)),
        (on_ring(math.radians(-30)), (3, 2)),
        (on_ring(math.radians(60)), (3, 2)),
        (on_ring(math.radians(150)), (3, 2)),
        (on_arm(2, R_O + 4.0, -W / 2, 0.0), (3, 2)),  # west exit lane
        (on_arm(0, R_O + 15.0, W / 2, math.pi), (0, 1)),
    ],
)
def test_distance_feature(pose, route):
    path = MODEL.route(*route)
    index = start_route_index(pose, path)
    assert 0 <= index < len(path)
    # the current reference point is ahead of the car, the one before it behind
    assert np.dot(path[index, :2] - pose[:2], path[index, 2:4]) > 0
    if index > 0:
        assert np.dot(path[index - 1, :2] - pose[:2], path[index - 1, 2:4]) <= 0
    f = phi(pose, route=route, index=index)
    assert f[DISTANCE] == pytest.approx(-_distance_to_go(pose, path, index), abs=1e-9)


def test_distance_decreases_along_the_route():
    """Driving the route point to point, φ3 rises to minus zero at the objective."""
    path = MODEL.route(3, 2)
    values = []
    index = 0
    for x, y, dx, dy, _, _ in path:
        pose = np.array([x - 0.01 * dx, y - 0.01 * dy, math.atan2(dy, dx), 2.0])
        index = advance_route(pose[0], pose[1], path, index)
        values.append(phi(pose, route=(3, 2), index=index)[DISTANCE])
    assert np.all(np.diff(values) > 0)
    assert values[-1] == pytest.approx(-0.01 * (abs(path[-1, 2]) + abs(path[-1, 3])), abs=1e-9)
    # past the objective there is no distance left to go
    goal = path[-1]
    beyond = np.array([goal[0] + 3 * goal[2], goal[1] + 3 * goal[3], math.atan2(goal[3], goal[2]), 1.0])
    assert advance_route(beyond[0], beyond[1], path, len(path) - 1) == len(path)
    assert phi(beyond, route=(3, 2), index=len(path))[DISTANCE] == 0.0


# -- φ6 and the reward ------------------------------------------------------------------------------


@pytest.mark.parametrize("speed", [0.0, 1.3, CFG.v_max])
def test_speed_feature(speed):
    assert phi(on_ring(1.0, speed=speed))[SPEED] == speed


def test_feature_names_and_weights():
    assert FEATURE_NAMES == ("collision", "off_road", "distance", "safety", "marking", "speed")
    np.testing.assert_array_equal(MODEL.weights, CFG.weights)
    np.testing.assert_array_equal(MODEL.zones, [HL, HW, SHL, SHW])


def test_stage_reward_is_w_dot_phi():
    rng = np.random.default_rng(5)
    for _ in range(100):
        f = np.array(
            [
                -rng.integers(2),
                -rng.integers(2),
                -rng.uniform(0, 200),
                -rng.integers(2),
                -rng.integers(2),
                rng.uniform(0, 5),
            ],
            dtype=np.float64,
        )
        assert stage_reward(f, MODEL.weights) == pytest.approx(float(np.dot(MODEL.weights, f)), abs=1e-9)


# -- the env's features and reward: R = wᵀΦ of the state the actions lead to -----------------------


ENV_CASES = {
    "apart": (on_arm(0, MID_ARM, W / 2, math.pi), on_arm(2, MID_ARM, W / 2, math.pi)),
    "c-zones overlap": (
        on_ring(math.radians(135)),
        relative(on_ring(math.radians(135)), 2 * HL - 0.5, 0.0, 0.0),
    ),
    "c-zones touch": (on_ring(math.radians(135)), relative(on_ring(math.radians(135)), 2 * HL, 0.0, 0.0)),
    "s-zones only": (
        on_ring(math.radians(135)),
        relative(on_ring(math.radians(135)), 0.0, 2 * HW + 0.2, 0.0),
    ),
    "off the road": (on_arm(0, MID_ARM, W - HW + 0.3, math.pi), on_arm(2, MID_ARM, W / 2, math.pi)),
    "across the island edge": (
        on_ring(math.radians(45), radius=R_I + HW - 0.1),
        on_arm(2, MID_ARM, W / 2, math.pi),
    ),
    "across a marking": (on_arm(0, MID_ARM, 0.2, math.pi), on_arm(2, MID_ARM, W / 2, math.pi)),
    "wrong exit lane": (on_arm(3, MID_ARM, -W / 2, 0.0), on_arm(2, MID_ARM, W / 2, math.pi)),
}
ENV_ROUTES = [(0, 2), (2, 1)]


@pytest.mark.parametrize("case", list(ENV_CASES))
def test_env_features_and_reward_of_stationary_cars(case, placed_env):
    """One MAINTAIN step at v = 0 leaves the cars where they were placed: the env's features and
    rewards are those of the placement."""
    cars = ENV_CASES[case]
    env, _, infos = placed_env(
        cars, ENV_ROUTES, allow_invalid_start=True
    )  # some cases start in a collision or off the road
    np.testing.assert_array_equal(infos["car_0"]["features"], np.zeros(6))  # zeros at reset
    _, rewards, _, _, infos = env.step({"car_0": int(Action.MAINTAIN), "car_1": int(Action.MAINTAIN)})
    np.testing.assert_allclose(env.state(), np.array(cars), atol=1e-12)
    for i, agent in enumerate(("car_0", "car_1")):
        other = cars[1 - i]
        expected = phi(cars[i], route=ENV_ROUTES[i], other=other)
        np.testing.assert_array_equal(infos[agent]["features"], expected)
        assert rewards[agent] == pytest.approx(float(np.dot(CFG.weights, expected)), abs=1e-9)
    f0 = infos["car_0"]["features"]
    checks = {
        "apart": lambda: f0[COLLISION] == f0[SAFETY] == f0[OFF_ROAD] == f0[MARKING] == 0.0,
        "c-zones overlap": lambda: f0[COLLISION] == -1.0 and f0[SAFETY] == -1.0,
        "c-zones touch": lambda: f0[COLLISION] == 0.0 and f0[SAFETY] == -1.0,
        "s-zones only": lambda: f0[COLLISION] == 0.0 and f0[SAFETY] == -1.0,
        "off the road": lambda: f0[OFF_ROAD] == -1.0 and f0[MARKING] == 0.0,
        "across the island edge": lambda: f0[OFF_ROAD] == -1.0,
        "across a marking": lambda: f0[MARKING] == -1.0 and f0[OFF_ROAD] == 0.0,
        "wrong exit lane": lambda: f0[MARKING] == -1.0 and f0[OFF_ROAD] == 0.0,
    }
    assert checks[case]()
    assert f0[SPEED] == 0.0
    assert f0[DISTANCE] == pytest.approx(
        -_distance_to_go(
            cars[0], MODEL.route(*ENV_ROUTES[0]), infos["car_0"]["objective"]["car_0"]["route_index"]
        )
    )


def test_env_reward_is_of_the_state_after_the_step(placed_env):
    start = [on_arm(0, R_O + 6.0, W / 2, math.pi, 4.0), on_arm(1, R_O + 6.0, W / 2, math.pi, 5.0)]
    routes = [(0, 2), (1, 3)]
    env, _, _ = placed_env(start, routes)
    for actions in (
        {"car_0": int(Action.TURN_RIGHT), "car_1": int(Action.HARD_BRAKE)},
        {"car_0": int(Action.ACCELERATE), "car_1": int(Action.TURN_LEFT)},
    ):
        before = env.state()
        _, rewards, _, _, infos = env.step(actions)
        after = np.array(
            [
                step_pose(*before[i], *CFG.actions[actions[a]], CFG.dt, CFG.v_max)
                for i, a in enumerate(("car_0", "car_1"))
            ]
        )
        np.testing.assert_array_equal(env.state(), after)
        for i, agent in enumerate(("car_0", "car_1")):
            index = infos[agent]["objective"][agent]["route_index"]
            route = env.car_routes[i]
            expected = car_features(
                after[i], route, index, routes[i][1], after[1 - i], True, MODEL.table, MODEL.zones
            )
            np.testing.assert_array_equal(infos[agent]["features"], expected)
            assert rewards[agent] == pytest.approx(float(np.dot(CFG.weights, expected)), abs=1e-9)
            assert infos[agent]["features"][SPEED] == after[i, 3]

"""Eq. (1) with speed saturation, the features φ1..φ6 with hand-placed cars, and R = wᵀΦ in the env."""

from __future__ import annotations

import math

import numpy as np
import pytest
from deferred import Later, resolve
from hypothesis import given, settings
from hypothesis import strategies as st

from roundabout_env import Action
from roundabout_env import geometry as G
from roundabout_env.dynamics import step_pose, wrap_angle
from roundabout_env.env import start_route_index
from roundabout_env.features import FEATURE_NAMES, car_features, stage_reward
from roundabout_env.routes import advance_route

COLLISION, OFF_ROAD, DISTANCE, SAFETY, MARKING, SPEED = range(6)


def on_arm(arm, along, lateral, heading_offset, speed=0.0):
    """A pose on an arm: ``along`` its outward axis, ``lateral`` to its counter-clockwise side
    (the entry-lane side), heading measured from the outward direction."""
    u, n = G.arm_axes(arm)
    x, y = along * u + lateral * n
    return np.array([x, y, wrap_angle(arm * math.pi / 2 + heading_offset), speed])


def on_ring(angle, radius, speed=0.0, heading_offset=0.0):
    """A pose on the ring at polar ``angle``, ``radius`` from the centre, heading counter-clockwise
    (plus an offset)."""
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


class Sizes:
    """The default layout's sizes under the short names these tests use (the ``d`` of Later)."""

    def __init__(self, model):
        cfg = model.config
        self.hl, self.hw = cfg.czone_length / 2, cfg.czone_width / 2
        self.shl, self.shw = cfg.szone_length / 2, cfg.szone_width / 2
        self.r_i, self.r_o, self.w = cfg.island_radius, cfg.outer_radius, cfg.lane_width
        self.e = model.road.arm_end
        self.ring_mid = self.r_i + cfg.ring_width / 2
        table = model.table
        lane_start = float(np.dot(table[G.ROW_MARKINGS, :2], (1.0, 0.0)) - table[G.ROW_MARKINGS, 4])
        self.mid_arm = (lane_start + self.e) / 2  # half-way along an arm's lanes, clear of flares and ends

    def on_ring(self, angle, radius=None, speed=0.0, heading_offset=0.0):
        """on_ring, by default on the ring's centre line."""
        return on_ring(angle, self.ring_mid if radius is None else radius, speed, heading_offset)


@pytest.fixture(scope="module")
def sizes(model) -> Sizes:
    return Sizes(model)


@pytest.fixture(scope="module")
def phi(model):
    """phi(pose, route, other, index): Φ of a car at ``pose`` on ``route`` against ``other``
    (None: no other car on the road)."""

    def phi(pose, route=(0, 2), other=None, index=None):
        path = model.route(*route)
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
            model.table,
            model.zones,
        )

    return phi


# -- dynamics -------------------------------------------------------------------------------------


@pytest.mark.parametrize("action", list(Action))
def test_eq1_by_hand(action, cfg):
    x, y, heading, speed = 3.0, -2.0, 0.7, 3.0
    a, omega = cfg.actions[action]
    dt = cfg.dt
    out = step_pose(x, y, heading, speed, a, omega, dt, cfg.v_max)
    expected = (
        x + speed * math.cos(heading) * dt,  # old speed and heading
        y + speed * math.sin(heading) * dt,
        heading + omega * dt,
        speed + a * dt,  # 3 ± 2.5·0.25 or 3 − 5·0.25 stays inside [0, v_max]
    )
    np.testing.assert_allclose(out, (expected[0], expected[1], expected[2], expected[3]), rtol=0, atol=1e-12)


def test_position_uses_the_old_speed_and_heading(cfg):
    a, omega = cfg.actions[Action.ACCELERATE]
    x, y, _, v = step_pose(0.0, 0.0, 0.0, 2.0, a, omega, cfg.dt, cfg.v_max)
    assert x == pytest.approx(2.0 * cfg.dt) and v == pytest.approx(2.0 + a * cfg.dt)
    assert x != pytest.approx(v * cfg.dt)
    _, omega = cfg.actions[Action.TURN_LEFT]
    x, y, heading, _ = step_pose(0.0, 0.0, 0.0, 2.0, 0.0, omega, cfg.dt, cfg.v_max)
    assert (x, y) == (pytest.approx(2.0 * cfg.dt), 0.0)  # moved along the old heading
    assert heading == pytest.approx(omega * cfg.dt)


@pytest.mark.parametrize(
    ("speed", "action", "expected"),
    [
        (0.0, Action.HARD_BRAKE, 0.0),
        (0.0, Action.DECELERATE, 0.0),
        (1.0, Action.HARD_BRAKE, 0.0),  # 1 − 5·0.25 < 0
        pytest.param(
            Later(lambda cfg: cfg.v_max), Action.ACCELERATE, Later(lambda cfg: cfg.v_max), id="v_max-1-v_max"
        ),
        pytest.param(  # 4.5 + 0.625 > 5
            Later(lambda cfg: cfg.v_max - 0.5),
            Action.ACCELERATE,
            Later(lambda cfg: cfg.v_max),
            id="v_max-0.5-1-v_max",
        ),
        pytest.param(
            Later(lambda cfg: cfg.v_max), Action.MAINTAIN, Later(lambda cfg: cfg.v_max), id="v_max-0-v_max"
        ),
    ],
)
def test_speed_saturates(speed, action, expected, cfg):
    speed, expected = resolve(speed, cfg), resolve(expected, cfg)
    a, omega = cfg.actions[action]
    x, y, _, v = step_pose(1.0, 1.0, 0.3, speed, a, omega, cfg.dt, cfg.v_max)
    assert v == expected
    assert (x, y) == (
        pytest.approx(1.0 + speed * math.cos(0.3) * cfg.dt),
        pytest.approx(1.0 + speed * math.sin(0.3) * cfg.dt),
    )


def test_heading_wraps(cfg):
    turn = cfg.actions[Action.TURN_LEFT][1] * cfg.dt
    _, _, heading, _ = step_pose(
        0.0, 0.0, math.pi - 0.1, 1.0, 0.0, cfg.actions[Action.TURN_LEFT][1], cfg.dt, cfg.v_max
    )
    assert heading == pytest.approx(math.pi - 0.1 + turn - 2 * math.pi)
    _, _, heading, _ = step_pose(
        0.0, 0.0, -math.pi + 0.05, 1.0, 0.0, cfg.actions[Action.TURN_RIGHT][1], cfg.dt, cfg.v_max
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


def test_env_step_applies_eq1(cfg, sizes, placed_env):
    start = [
        on_arm(0, sizes.r_o + 20, sizes.w / 2, math.pi, 3.0),
        on_arm(2, sizes.r_o + 20, sizes.w / 2, math.pi, 4.0),
    ]
    env, _, _ = placed_env(start, [(0, 2), (2, 1)])
    actions = {"car_0": int(Action.TURN_LEFT), "car_1": int(Action.ACCELERATE)}
    env.step(actions)
    for i, agent in enumerate(("car_0", "car_1")):
        x, y, heading, speed = start[i]
        a, omega = cfg.actions[actions[agent]]
        expected = [
            x + speed * math.cos(heading) * cfg.dt,
            y + speed * math.sin(heading) * cfg.dt,
            wrap_angle(heading + omega * cfg.dt),
            min(speed + a * cfg.dt, cfg.v_max),
        ]
        np.testing.assert_allclose(env.state_array[i], expected, atol=1e-12)


# -- φ1 and φ4: c-zones and s-zones --------------------------------------------------------------

# (ahead, left, heading offset) of the other car in the own car's frame -> (φ1, φ4); the cases
# whose zones touch exactly are exact only in an axis-aligned frame, elsewhere they are moved
# apart by 1e-9 m against rounding.
PAIRS = [
    (Later(lambda d: (0.0, 2 * d.hw - 0.1, 0.0)), (-1.0, -1.0)),  # side by side, c-zones overlap
    (  # side by side, c-zones touch: only the s-zones overlap
        Later(lambda d: (0.0, 2 * d.hw, 0.0)),
        (0.0, -1.0),
    ),
    (Later(lambda d: (0.0, 2 * d.shw - 0.01, 0.0)), (0.0, -1.0)),
    (Later(lambda d: (0.0, 2 * d.shw, 0.0)), (0.0, 0.0)),  # s-zones touch
    (Later(lambda d: (2 * d.hl - 0.1, 0.0, 0.0)), (-1.0, -1.0)),  # in line
    (Later(lambda d: (2 * d.hl, 0.0, 0.0)), (0.0, -1.0)),
    (Later(lambda d: (2 * d.shl - 0.1, 0.0, 0.0)), (0.0, -1.0)),
    (Later(lambda d: (2 * d.shl, 0.0, 0.0)), (0.0, 0.0)),
    (Later(lambda d: (-(2 * d.hl - 0.1), 0.0, math.pi)), (-1.0, -1.0)),  # head-on from behind
    (Later(lambda d: (d.hl + d.hw - 0.05, 0.0, math.pi / 2)), (-1.0, -1.0)),  # T-bone
    (Later(lambda d: (d.hl + d.hw, 0.0, math.pi / 2)), (0.0, -1.0)),  # T-bone, touching c-zones
    (Later(lambda d: (d.shl + d.shw, 0.0, math.pi / 2)), (0.0, 0.0)),  # T-bone, touching s-zones
    (Later(lambda d: (d.hl + d.hw + 0.05, 0.0, math.pi / 2)), (0.0, -1.0)),
]


def _touching(d, placement):
    ahead, left, turn = placement
    if turn == 0.0 or turn == math.pi:
        return left in (2 * d.hw, 2 * d.shw) or abs(ahead) in (2 * d.hl, 2 * d.shl)
    return ahead in (d.hl + d.hw, d.shl + d.shw)


@pytest.mark.parametrize(("placement", "expected"), PAIRS)
@pytest.mark.parametrize("where", ["axis_aligned", "ring", "entry_lane"])
def test_zone_overlap_features(placement, expected, where, sizes, phi):
    placement = resolve(placement, sizes)
    own = {
        "axis_aligned": np.array([sizes.mid_arm, -sizes.w / 2, 0.0, 0.0]),  # east exit lane, heading east
        "ring": sizes.on_ring(math.radians(135)),
        "entry_lane": on_arm(1, sizes.mid_arm, sizes.w / 2, math.pi),
    }[where]
    if where != "axis_aligned" and _touching(sizes, placement):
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


def test_pair_features_leave_own_features_alone(sizes, phi):
    own = sizes.on_ring(math.radians(135))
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
        (Later(lambda d: on_arm(0, d.mid_arm, d.w / 2, math.pi)), 0.0),  # entry lane centre
        (Later(lambda d: on_arm(0, d.mid_arm, -d.w / 2, 0.0)), 0.0),  # exit lane centre
        (Later(lambda d: d.on_ring(math.radians(45))), 0.0),  # ring centre line
        (  # inner side just clear of the island
            Later(lambda d: d.on_ring(math.radians(45), radius=d.r_i + d.hw + 0.05)),
            0.0,
        ),
        (  # across the island edge
            Later(lambda d: d.on_ring(math.radians(45), radius=d.r_i + d.hw - 0.05)),
            -1.0,
        ),
        (Later(lambda d: np.array([0.0, 0.0, 0.0, 0.0])), -1.0),  # on the island
        (  # side of the c-zone just inside the arm
            Later(lambda d: on_arm(0, d.mid_arm, d.w - d.hw - 0.05, math.pi)),
            0.0,
        ),
        (  # ... just over the arm's edge
            Later(lambda d: on_arm(0, d.mid_arm, d.w - d.hw + 0.05, math.pi)),
            -1.0,
        ),
        (  # rear just inside the arm's end
            Later(lambda d: on_arm(0, d.e - d.hl - 0.05, d.w / 2, math.pi)),
            0.0,
        ),
        (Later(lambda d: on_arm(0, d.e - d.hl + 0.05, d.w / 2, math.pi)), -1.0),
        (  # in a corner between two arms
            Later(lambda d: d.on_ring(math.radians(45), radius=d.r_o + 3.0)),
            -1.0,
        ),
    ],
)
def test_off_road_feature(pose, expected, sizes, phi):
    assert phi(resolve(pose, sizes))[OFF_ROAD] == expected


def test_outer_edge_of_the_ring(model, sizes, phi):
    """Tangent to the ring half-way between two arms, where the outer circle is the road's edge
    (the property tests of test_geometry.py cover the flares on either side): the middle of the
    c-zone's outer side leaves the road as soon as it passes R_o."""
    _, _, b = model.road.flare_points
    assert math.degrees(math.atan2(b[1], b[0])) < 45.0  # the flares end before 45°
    assert phi(sizes.on_ring(math.radians(45), radius=sizes.r_o - sizes.hw + 0.02))[OFF_ROAD] == -1.0
    assert phi(sizes.on_ring(math.radians(45), radius=sizes.r_o - sizes.hw - 0.3))[OFF_ROAD] == 0.0


# -- φ5: markings, wrong exit lanes, wrong way ----------------------------------------------------------


@pytest.mark.parametrize(
    ("pose", "route", "expected"),
    [
        (Later(lambda d: on_arm(0, d.mid_arm, d.w / 2, math.pi)), (0, 2), 0.0),  # own entry lane, heading in
        (Later(lambda d: on_arm(0, d.mid_arm, 0.0, math.pi)), (0, 2), -1.0),  # straddling the marking
        (  # c-zone side just clear of it
            Later(lambda d: on_arm(0, d.mid_arm, d.hw + 0.05, math.pi)),
            (0, 2),
            0.0,
        ),
        (Later(lambda d: on_arm(0, d.mid_arm, d.hw - 0.05, math.pi)), (0, 2), -1.0),  # ... just across it
        (  # in the north exit lane, bound west
            Later(lambda d: on_arm(1, d.mid_arm, -d.w / 2, 0.0)),
            (0, 2),
            -1.0,
        ),
        (  # ... bound north: its objective lane
            Later(lambda d: on_arm(1, d.mid_arm, -d.w / 2, 0.0)),
            (0, 1),
            0.0,
        ),
        (Later(lambda d: on_arm(0, d.mid_arm, -d.w / 2, 0.0)), (0, 2), -1.0),  # back out of its own arm
        (Later(lambda d: d.on_ring(math.radians(100))), (0, 2), 0.0),  # counter-clockwise on the ring
        (Later(lambda d: d.on_ring(math.radians(100), heading_offset=math.pi)), (0, 2), -1.0),  # clockwise
        (Later(lambda d: on_arm(0, d.mid_arm, d.w / 2, 0.0)), (0, 2), -1.0),  # out along an entry lane
        (  # in along its objective exit lane
            Later(lambda d: on_arm(2, d.mid_arm, -d.w / 2, math.pi)),
            (0, 2),
            -1.0,
        ),
    ],
)
def test_marking_feature(pose, route, expected, sizes, phi):
    f = phi(resolve(pose, sizes), route=route)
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
        (Later(lambda d: on_arm(3, d.r_o + 20.0, d.w / 2, math.pi)), (3, 2)),  # south entry lane, bound west
        (Later(lambda d: on_arm(3, d.r_o + 3.0, d.w / 2, math.pi)), (3, 2)),
        (Later(lambda d: d.on_ring(math.radians(-30))), (3, 2)),
        (Later(lambda d: d.on_ring(math.radians(60))), (3, 2)),
        (Later(lambda d: d.on_ring(math.radians(150))), (3, 2)),
        (Later(lambda d: on_arm(2, d.r_o + 4.0, -d.w / 2, 0.0)), (3, 2)),  # west exit lane
        (Later(lambda d: on_arm(0, d.r_o + 15.0, d.w / 2, math.pi)), (0, 1)),
    ],
)
def test_distance_feature(pose, route, model, sizes, phi):
    pose = resolve(pose, sizes)
    path = model.route(*route)
    index = start_route_index(pose, path)
    assert 0 <= index < len(path)
    # the current reference point is ahead of the car, the one before it behind
    assert np.dot(path[index, :2] - pose[:2], path[index, 2:4]) > 0
    if index > 0:
        assert np.dot(path[index - 1, :2] - pose[:2], path[index - 1, 2:4]) <= 0
    f = phi(pose, route=route, index=index)
    assert f[DISTANCE] == pytest.approx(-_distance_to_go(pose, path, index), abs=1e-9)


def test_distance_decreases_along_the_route(model, phi):
    """Driving the route point to point, φ3 rises to minus zero at the objective."""
    path = model.route(3, 2)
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


@pytest.mark.parametrize("speed", [0.0, 1.3, pytest.param(Later(lambda cfg: cfg.v_max), id="v_max")])
def test_speed_feature(speed, cfg, sizes, phi):
    speed = resolve(speed, cfg)
    assert phi(sizes.on_ring(1.0, speed=speed))[SPEED] == speed


def test_feature_names_and_weights(model, cfg, sizes):
    assert FEATURE_NAMES == ("collision", "off_road", "distance", "safety", "marking", "speed")
    np.testing.assert_array_equal(model.weights, cfg.weights)
    np.testing.assert_array_equal(model.zones, [sizes.hl, sizes.hw, sizes.shl, sizes.shw])


def test_stage_reward_is_w_dot_phi(model):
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
        assert stage_reward(f, model.weights) == pytest.approx(float(np.dot(model.weights, f)), abs=1e-9)


# -- the env's features and reward: R = wᵀΦ of the state the actions lead to -----------------------


ENV_CASES = {
    "apart": lambda d: (on_arm(0, d.mid_arm, d.w / 2, math.pi), on_arm(2, d.mid_arm, d.w / 2, math.pi)),
    "c-zones overlap": lambda d: (
        d.on_ring(math.radians(135)),
        relative(d.on_ring(math.radians(135)), 2 * d.hl - 0.5, 0.0, 0.0),
    ),
    "c-zones touch": lambda d: (
        d.on_ring(math.radians(135)),
        relative(d.on_ring(math.radians(135)), 2 * d.hl, 0.0, 0.0),
    ),
    "s-zones only": lambda d: (
        d.on_ring(math.radians(135)),
        relative(d.on_ring(math.radians(135)), 0.0, 2 * d.hw + 0.2, 0.0),
    ),
    "off the road": lambda d: (
        on_arm(0, d.mid_arm, d.w - d.hw + 0.3, math.pi),
        on_arm(2, d.mid_arm, d.w / 2, math.pi),
    ),
    "across the island edge": lambda d: (
        d.on_ring(math.radians(45), radius=d.r_i + d.hw - 0.1),
        on_arm(2, d.mid_arm, d.w / 2, math.pi),
    ),
    "across a marking": lambda d: (
        on_arm(0, d.mid_arm, 0.2, math.pi),
        on_arm(2, d.mid_arm, d.w / 2, math.pi),
    ),
    "wrong exit lane": lambda d: (
        on_arm(3, d.mid_arm, -d.w / 2, 0.0),
        on_arm(2, d.mid_arm, d.w / 2, math.pi),
    ),
}
ENV_ROUTES = [(0, 2), (2, 1)]


@pytest.mark.parametrize("case", list(ENV_CASES))
def test_env_features_and_reward_of_stationary_cars(case, model, cfg, sizes, phi, placed_env):
    """One MAINTAIN step at v = 0 leaves the cars where they were placed: the env's features and
    rewards are those of the placement."""
    cars = ENV_CASES[case](sizes)
    env, _, infos = placed_env(
        cars, ENV_ROUTES, allow_invalid_start=True
    )  # some cases start in a collision or off the road
    np.testing.assert_array_equal(infos["car_0"]["features"], np.zeros(6))  # zeros at reset
    _, rewards, _, _, infos = env.step({"car_0": int(Action.MAINTAIN), "car_1": int(Action.MAINTAIN)})
    np.testing.assert_allclose(env.state_array, np.array(cars), atol=1e-12)
    for i, agent in enumerate(("car_0", "car_1")):
        other = cars[1 - i]
        expected = phi(cars[i], route=ENV_ROUTES[i], other=other)
        np.testing.assert_array_equal(infos[agent]["features"], expected)
        assert rewards[agent] == pytest.approx(float(np.dot(cfg.weights, expected)), abs=1e-9)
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
        -_distance_to_go(cars[0], model.route(*ENV_ROUTES[0]), infos["car_0"]["route_index"][0])
    )


def test_env_reward_is_of_the_state_after_the_step(model, cfg, sizes, placed_env):
    start = [
        on_arm(0, sizes.r_o + 6.0, sizes.w / 2, math.pi, 4.0),
        on_arm(1, sizes.r_o + 6.0, sizes.w / 2, math.pi, 5.0),
    ]
    routes = [(0, 2), (1, 3)]
    env, _, _ = placed_env(start, routes)
    for actions in (
        {"car_0": int(Action.TURN_RIGHT), "car_1": int(Action.HARD_BRAKE)},
        {"car_0": int(Action.ACCELERATE), "car_1": int(Action.TURN_LEFT)},
    ):
        before = env.state_array
        _, rewards, _, _, infos = env.step(actions)
        after = np.array(
            [
                step_pose(*before[i], *cfg.actions[actions[a]], cfg.dt, cfg.v_max)
                for i, a in enumerate(("car_0", "car_1"))
            ]
        )
        np.testing.assert_array_equal(env.state_array, after)
        for i, agent in enumerate(("car_0", "car_1")):
            index = infos[agent]["route_index"][i]
            route = env.car_routes[i]
            expected = car_features(
                after[i], route, index, routes[i][1], after[1 - i], True, model.table, model.zones
            )
            np.testing.assert_array_equal(infos[agent]["features"], expected)
            assert rewards[agent] == pytest.approx(float(np.dot(cfg.weights, expected)), abs=1e-9)
            assert infos[agent]["features"][SPEED] == after[i, 3]

"""The branch-and-bound search returns exactly what the exhaustive search returns (issue 9)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import roundabout_env
from agents import make_policy, run_episode
from agents.drivers.bounds import disc_l1_distance, distance_to_go_bound
from agents.drivers.branch_and_bound import NodeCache, search
from agents.drivers.level_k import GameSnapshot
from agents.drivers.tree_search import (
    CarProblem,
    best_response,
    expand_tree,
    first_action_values,
    search_model,
)
from roundabout_env.model import shared_model
from roundabout_env.routes import advance_route, distance_to_go


def random_problem(rng, model):
    """A search problem as the planners meet them, and harder: a pose on or near the road
    (mostly heading with the circulation), a random route and route index, and usually another
    car nearby driving a straight line."""
    cfg = model.config
    horizon = cfg.horizon
    radius = rng.uniform(cfg.island_radius - 1.0, model.road.lane_start + 12.0)
    angle = rng.uniform(-math.pi, math.pi)
    heading = (
        angle + math.pi / 2 + rng.normal(0.0, 0.6) if rng.random() < 0.7 else rng.uniform(-math.pi, math.pi)
    )
    pose = np.array(
        [radius * math.cos(angle), radius * math.sin(angle), heading, rng.uniform(0.0, cfg.v_max)]
    )
    entry = int(rng.integers(4))
    exit_arm = (entry + int(rng.integers(1, 4))) % 4
    route = model.route(entry, exit_arm)
    route_index = int(rng.integers(len(route) + 1))
    present = bool(rng.random() < 0.8)
    start = pose[:2] + rng.normal(0.0, 4.0, size=2)
    other_heading = rng.uniform(-math.pi, math.pi)
    steps = np.arange(1, horizon + 1)[:, None] * rng.uniform(0.0, 1.25)
    other = np.column_stack(
        [start + steps * [math.cos(other_heading), math.sin(other_heading)], np.full(horizon, other_heading)]
    )
    return pose, route, route_index, exit_arm, other, present, entry


def both_searches(model, problem):
    """(exhaustive leaf, value, per-first values), (pruned leaf, value, per-first values)."""
    cfg = model.config
    pose, route, route_index, exit_arm, other, present, entry = problem
    searched = search_model(model)
    car = CarProblem(pose, route, route_index, exit_arm, entry)
    poses, own = expand_tree(searched, car)
    leaf, value = best_response(searched, poses, own, other, present)
    values = first_action_values(searched, poses, own, other, present)
    pruned = []
    for per_first in (False, True):
        cache = NodeCache(cfg.n_actions, cfg.horizon)
        pruned.append(search(searched, car, cache.nodes, other, present, per_first))
        if not per_first:
            assert cache.computed <= poses.shape[0]
    return (leaf, value, values), (int(pruned[0][0][0]), float(pruned[0][1][0]), pruned[1][1])


@pytest.mark.slow
@pytest.mark.parametrize(
    "horizon, count, terminal_value",
    [
        (3, 3000, "none"),
        (4, 7000, "none"),
        (6, 150, "none"),
        (3, 1500, "lone_car"),
        (4, 1500, "lone_car"),
        (6, 60, "lone_car"),
    ],
)
def test_pruned_search_equals_exhaustive_on_random_states(horizon, count, terminal_value):
    """10,000 random problems at n = 3 and 4, 150 at n = 6: same leaf (tie-break included),
    bit-identical value, and bit-identical best value below every first action; and 3,060 with
    the lone car's terminal value at the leaves (the bound of the terminal term held too)."""
    model = shared_model(roundabout_env.RoundaboutConfig(horizon=horizon, terminal_value=terminal_value))
    rng = np.random.default_rng(horizon)
    for _ in range(count):
        problem = random_problem(rng, model)
        (leaf, value, values), (pruned_leaf, pruned_value, pruned_values) = both_searches(model, problem)
        assert pruned_leaf == leaf
        assert pruned_value == value  # bit-identical, not approximately
        np.testing.assert_array_equal(pruned_values, values)


def test_ties_go_to_the_smallest_sequence_as_in_the_exhaustive_search():
    """A lone car at rest far out on a lane: many sequences tie (e.g. turning in place both ways
    then back); the pruned search picks the same smallest one."""
    model = shared_model(roundabout_env.RoundaboutConfig(horizon=4))
    route = model.route(0, 2)
    pose = np.array([40.0, 2.0, math.pi, 0.0])
    problem = (pose, route, 0, 2, np.zeros((4, 3)), False, 0)
    (leaf, value, values), (pruned_leaf, pruned_value, pruned_values) = both_searches(model, problem)
    assert len(set(values.tolist())) < len(values)  # a real tie between first actions
    assert (pruned_leaf, pruned_value) == (leaf, value)
    np.testing.assert_array_equal(pruned_values, values)


@pytest.mark.slow
@pytest.mark.parametrize("horizon", [5, 6])
def test_pruned_and_exhaustive_drive_the_same_encounters(horizon):
    """Along closed-loop encounters every level-k and adaptive decision is the same."""
    config = roundabout_env.RoundaboutConfig(horizon=horizon)
    model = shared_model(config)
    env = roundabout_env.parallel_env(config=config)

    class Checked:
        """Adaptive driver that also asks the exhaustive search every question it asks."""

        def __init__(self):
            self.inner = make_policy("adaptive")
            self.name = "checked"
            self.decisions = 0

        def reset(self, agent, cfg, seed=None):
            self.inner.reset(agent, cfg, seed)

        def act(self, observation, info):
            pruned, exhaustive = GameSnapshot(model, info), GameSnapshot(model, info, exhaustive=True)
            for car in (0, 1):
                for k in (0, 1, 2):
                    assert pruned.level_leaf(car, k) == exhaustive.level_leaf(car, k)
            if info["active"][1]:
                predicted = pruned.trajectory(1, pruned.level_leaf(1, 2))
                np.testing.assert_array_equal(
                    predicted, exhaustive.trajectory(1, exhaustive.level_leaf(1, 2))
                )
                assert pruned.best_response(0, predicted) == exhaustive.best_response(0, predicted)
                np.testing.assert_array_equal(
                    pruned.first_action_values(0, predicted), exhaustive.first_action_values(0, predicted)
                )
            self.decisions += 1
            return self.inner.act(observation, info)

    checked = Checked()
    for seed in range(2 if horizon == 6 else 4):
        run_episode(env, {"car_0": checked, "car_1": make_policy("mixed")}, seed=seed)
    assert checked.decisions > 50


def test_disc_l1_distance_is_the_exact_minimum():
    """0 for a point inside the disc; outside it, the minimum over the circle (the L1 norm is
    convex, so the minimum over the disc lies on its rim), sampled densely."""
    rng = np.random.default_rng(0)
    angles = np.linspace(0, 2 * math.pi, 20001)
    inside = 0
    for _ in range(300):
        dx, dy, radius = rng.normal(0, 4), rng.normal(0, 4), rng.uniform(0, 6)
        exact = disc_l1_distance(dx, dy, radius)
        if math.hypot(dx, dy) <= radius:
            inside += 1
            assert exact == 0.0
            continue
        sampled = float((np.abs(dx - radius * np.cos(angles)) + np.abs(dy - radius * np.sin(angles))).min())
        assert exact <= sampled + 1e-12
        assert exact == pytest.approx(sampled, abs=3e-3)  # the rim sampled every 2 mm at most
    assert 0 < inside < 300


def test_distance_bound_holds_where_passing_a_gate_drops_the_distance():
    """The naive bound (distance falls at most by the distance driven) fails at a route gate: a
    short move through a gate drops the distance to go by the gap to the next point. The bound
    used here stays below the true distance to go for every position in the disc."""
    model = shared_model(roundabout_env.RoundaboutConfig())
    route = model.route(3, 1)
    rng = np.random.default_rng(1)
    naive_failures = 0
    for _ in range(3000):
        index = int(rng.integers(len(route)))
        gate = route[index, :2]
        centre = gate - route[index, 2:4] * rng.uniform(0.0, 1.0) + rng.normal(0, 0.5, size=2)
        radius = rng.uniform(0.0, 2.5)
        start_index = advance_route(centre[0], centre[1], route, index)
        bound, _ = distance_to_go_bound(centre[0], centre[1], radius, route, start_index)
        start_distance = distance_to_go(centre[0], centre[1], route, start_index)
        for angle in np.linspace(0, 2 * math.pi, 16, endpoint=False):
            for r in (radius / 2, radius):
                x, y = centre + r * np.array([math.cos(angle), math.sin(angle)])
                k = advance_route(x, y, route, start_index)
                truth = distance_to_go(x, y, route, k)
                assert bound <= truth + 1e-9
                naive_failures += truth < start_distance - math.sqrt(2) * r - 1e-9
    assert naive_failures > 0  # the trap is real in this sample


#: The limits of a compiled kernel in agents/drivers (issue 20 item 2).
KERNEL_LINES, KERNEL_PARAMETERS = 80, 8


def _compiled_functions(tree):
    """The functions of a module decorated with numba's njit (bare or called)."""
    import ast

    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef):
            for decorator in node.decorator_list:
                target = decorator.func if isinstance(decorator, ast.Call) else decorator
                name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
                if name == "njit":
                    yield node
                    break


def test_no_compiled_kernel_of_the_drivers_is_over_80_lines_or_8_parameters():
    import ast
    from pathlib import Path

    checked, over = 0, []
    for path in sorted((Path(__file__).parents[1] / "agents" / "drivers").glob("*.py")):
        for function in _compiled_functions(ast.parse(path.read_text())):
            checked += 1
            lines = function.end_lineno - function.lineno + 1
            parameters = len(function.args.args) + len(function.args.kwonlyargs)
            if lines > KERNEL_LINES or parameters > KERNEL_PARAMETERS:
                over.append(f"{path.name}:{function.name} ({lines} lines, {parameters} parameters)")
    assert checked >= 20  # the searches, the node builder, the game: the parse found them
    assert not over, over


def test_the_kernel_limit_check_sees_a_planted_long_kernel():
    import ast

    source = "@njit(cache=True)\ndef wide(a, b, c, d, e, f, g, h, i):\n    return a\n"
    (function,) = _compiled_functions(ast.parse(source))
    assert len(function.args.args) == 9


@pytest.mark.parametrize("name", ["level2", "adaptive", "quantal"])
def test_the_compiled_exhaustive_search_drives_as_branch_and_bound(name):
    """``exhaustive=True`` in the compiled game (every node, the reference) takes the same actions
    as the default branch and bound, along seeded encounters at n = 3."""
    env = roundabout_env.parallel_env(config={"horizon": 3, "max_steps": 30})
    for seed in (0, 1):
        pruned = run_episode(env, {"car_0": make_policy(name), "car_1": make_policy("mixed")}, seed=seed)
        exhaustive = run_episode(
            env, {"car_0": make_policy(name, exhaustive=True), "car_1": make_policy("mixed")}, seed=seed
        )
        assert pruned.actions == exhaustive.actions

"""The lone car's cost-to-go at the search leaves (RoundaboutConfig.terminal_value, issue 21):
built from the config alone, cached on disk and rebuilt when the file is bad, and what it is for:
a lone car that the paper's form leaves in a dead end of an arm's mouth drives out."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_branch_and_bound import random_problem

import roundabout_env
from agents import make_policy, run_episode
from agents.drivers.branch_and_bound import terminal_bound
from agents.drivers.cost_to_go import (
    ENUMERATED_ACTIONS,
    cache_path,
    cost_to_go,
    cost_to_go_tables,
    interpolated,
    terminal_value,
)
from agents.drivers.tree_search import CarProblem, expand_all, node_arrays, search_model
from agents.experiments.recovery import disturbed_start
from roundabout_env.dynamics import wrap_angle
from roundabout_env.model import RoundaboutModel, shared_model

LONE_CAR = roundabout_env.RoundaboutConfig(terminal_value="lone_car")


def test_the_paper_form_is_one_value_away_and_keeps_its_hash():
    paper = roundabout_env.RoundaboutConfig()
    assert paper.terminal_value == "none"
    assert LONE_CAR.replace(terminal_value="none") == paper
    assert LONE_CAR.config_hash() != paper.config_hash()
    # the shipped models carry the paper form's hash; the field left it as it was
    assert paper.config_hash() == roundabout_env.RoundaboutConfig(horizon=7).config_hash()


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"terminal_value": "cost"}, "terminal_value must be one of ('none', 'lone_car'), got 'cost'"),
        ({"terminal_value": "lone_car", "discount": 1.0}, "needs discount < 1"),
    ],
)
def test_bad_terminal_value_settings_are_refused(changes, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        roundabout_env.RoundaboutConfig(**changes)


def test_the_value_is_low_facing_a_kerb_and_high_along_the_route():
    """On the south arm's entry lane (x = 2 m, heading north, the route 3 → 1 straight across),
    a car at rest aligned with its lane can earn far more than one turned 90° towards the kerb,
    and a car nearer the objective more than one further back."""
    model = shared_model(LONE_CAR)
    terminal = cost_to_go(model)
    aligned = terminal_value(terminal, 3, 1, 2.0, -25.0, np.pi / 2, 0.0)
    nearer = terminal_value(terminal, 3, 1, 2.0, -20.0, np.pi / 2, 0.0)
    turned = terminal_value(terminal, 3, 1, 2.0, -25.0, 0.0, 0.0)
    assert nearer > aligned > turned + 200.0


def test_tables_are_rebuilt_from_a_corrupt_cache_file_to_the_same_values(tmp_path, monkeypatch):
    model = shared_model(LONE_CAR)
    expected = cost_to_go_tables(model)  # the shared cache's (built once per machine)
    monkeypatch.setenv("ROUNDABOUT_CACHE", str(tmp_path))
    path = cache_path(model)
    path.write_bytes(b"not an array")
    rebuilt = cost_to_go_tables(model)
    np.testing.assert_array_equal(rebuilt, expected)  # deterministic: the config alone makes it
    assert np.load(path).shape == expected.shape  # and the bad file was replaced
    other = RoundaboutModel(LONE_CAR.replace(arm_length=31.0))
    assert cache_path(other) != path  # another road, another file


def test_a_lone_car_at_rest_in_a_mouth_drives_out_with_the_terminal_value():
    """Disturbed start 100074 (benchmarks/recovery.py's at-rest sample): in the west arm's mouth,
    at rest; the paper's form at n = 7 sees no feature change within its horizon and deadlocks,
    the terminal value sees the way out."""
    results = {}
    for config in (roundabout_env.RoundaboutConfig(), LONE_CAR):
        env = roundabout_env.parallel_env(config=config)
        scenario = disturbed_start(env.config, 100074, True)
        policies = {"car_0": make_policy("level0"), "car_1": make_policy("level0")}
        episode = run_episode(env, policies, seed=0, scenario=scenario.reset_options())
        results[config.terminal_value] = episode.results["car_0"]
    assert results == {"none": "deadlock", "lone_car": "objective"}


def test_the_last_action_table_bounds_every_child_and_equals_the_best_at_grid_nodes():
    """The table of the largest V over one action (CostToGo.last_action), interpolated at a pose,
    is at least V of each of its six children before the position moves (same position, heading
    turned, speed changed and clipped): on 3,000 random poses, with speeds and headings on and off
    the slices; and at a grid node, heading and speed exactly the children's best."""
    model = shared_model(LONE_CAR)
    terminal, cfg = cost_to_go(model), model.config
    grid = terminal.grid
    rng = np.random.default_rng(3)
    on_node = 0
    for trial in range(3000):
        entry = int(rng.integers(4))
        exit_arm = (entry + int(rng.integers(1, 4))) % 4
        x, y = rng.uniform(-40.0, 40.0, size=2)
        heading, speed = rng.uniform(-math.pi, math.pi), rng.uniform(0.0, cfg.v_max)
        if trial % 3 == 0:  # a grid node, a heading slice, a speed slice
            x, y = (
                grid[0] + round((x - grid[0]) / grid[2]) * grid[2],
                grid[1] + round((y - grid[1]) / grid[2]) * grid[2],
            )
            heading = -math.pi + int(rng.integers(int(grid[5]))) * 2.0 * math.pi / grid[5]
            speed = int(rng.integers(int(grid[6]))) * grid[7]
        children = [
            terminal_value(
                terminal,
                entry,
                exit_arm,
                x,
                y,
                wrap_angle(heading + w * cfg.dt),
                min(max(speed + a * cfg.dt, 0.0), cfg.v_max),
            )
            for a, w in cfg.actions
        ]
        bound = interpolated(terminal.last_action, grid, entry, exit_arm, x, y, heading, speed)
        assert max(children) <= bound + 1e-9 * (1.0 + abs(bound))
        if trial % 3 == 0:
            assert bound == pytest.approx(max(children), rel=1e-12, abs=1e-9)
            on_node += 1
    assert on_node == 1000


def test_the_terminal_bound_holds_every_leaf_and_is_exact_one_action_from_them():
    """At n = 5, below every node of 30 random trees (tests/test_branch_and_bound.py's problems):
    λ^n times the largest terminal value of its leaves is at most the node's terminal bound, and
    equal to it one action from the leaves (each leaf evaluated); up to ENUMERATED_ACTIONS from
    them the bound is the last-action table at each of the leaves' parents."""
    model = shared_model(LONE_CAR.replace(horizon=5))
    searched, cfg = search_model(model), model.config
    n, n_actions, offsets = cfg.horizon, cfg.n_actions, searched.offsets
    factor = searched.powers[n - 1] * searched.discount
    rng = np.random.default_rng(5)
    tight, enumerated = 0, 0
    for _ in range(30):
        pose, route, route_index, exit_arm, _, _, entry = random_problem(rng, model)
        car = CarProblem(pose, route, route_index, exit_arm, entry)
        nodes = node_arrays(n_actions, n)
        expand_all(searched, car, nodes)
        leaf_poses = nodes.poses[offsets[n - 1] : offsets[n]]
        leaf_values = factor * np.array(
            [terminal_value(searched.terminal, entry, exit_arm, *p) for p in leaf_poses]
        )
        for level in range(n - 1):
            below = n_actions ** (n - 1 - level)
            for local in range(offsets[level + 1] - offsets[level]):
                x, y, heading, speed = nodes.poses[offsets[level] + local]
                next_x, next_y = (
                    x + speed * math.cos(heading) * cfg.dt,
                    y + speed * math.sin(heading) * cfg.dt,
                )
                bound = terminal_bound(searched, car, next_x, next_y, heading, speed, level)
                best = leaf_values[local * below : (local + 1) * below].max()
                assert best <= bound + 1e-9 * (1.0 + abs(best))
                if n - 1 - level == 1:
                    assert bound == pytest.approx(best, rel=1e-12, abs=1e-9)
                    tight += 1
                enumerated += n - 1 - level <= ENUMERATED_ACTIONS
    assert tight == 30 * n_actions ** (n - 1)  # the last inner level was all checked
    assert enumerated > 30 * n_actions ** (n - 2)

"""How much of a lone car's search tree the branch and bound computes, with and without the
terminal term (``RoundaboutConfig.terminal_value``): nodes per search by depth, and the time.

States: a lone car driven from the disturbed starts of :mod:`agents.experiments.recovery`
(moving starts at even indices, at-rest starts at odd ones), each step its own search's best
first action, up to ``--steps`` steps or the objective. At each state one search of the whole
tree (:func:`agents.drivers.branch_and_bound.search_against`, no other car), on a fresh node
cache, so every bound is computed in it (a level-k driver's later searches of the same state
reuse them). "Nodes" counts the nodes the search computed (leaves included); the search is
exact, so both forms decide as their exhaustive searches would.

    python benchmarks/search_nodes.py                          # both forms, 40 starts
    python benchmarks/search_nodes.py --terminal-values lone_car --starts 10
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import roundabout_env
from agents.drivers.branch_and_bound import NodeCache, search_against
from agents.drivers.tree_search import CarProblem, search_model
from agents.experiments.recovery import REST_SEED_OFFSET, disturbed_start
from roundabout_env.config import TERMINAL_VALUES
from roundabout_env.core import advance_car, start_route_index
from roundabout_env.model import shared_model


def measure(terminal_value: str, starts: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(nodes int64 (D, n): computed nodes per depth 1..n of each of the D searches, seconds
    float64 (D,) of each search)."""
    config = roundabout_env.RoundaboutConfig(terminal_value=terminal_value)
    model = shared_model(config)
    searched = search_model(model)
    n, n_actions, offsets = config.horizon, config.n_actions, searched.offsets
    cache = NodeCache(n_actions, n)
    others, present = np.zeros((1, n, 3)), np.zeros(1, dtype=np.bool_)
    nodes, seconds = [], []
    for start in range(starts):
        at_rest = start % 2 == 1
        scenario = disturbed_start(config, start + (REST_SEED_OFFSET if at_rest else 0), at_rest)
        x, y, heading, speed = (float(value) for value in scenario.poses[0])
        entry, exit_arm = scenario.routes[0]
        route = model.route(entry, exit_arm)
        gate = start_route_index((x, y), route)
        for _ in range(steps):
            if gate >= len(route):
                break
            cache.reset()
            car = CarProblem(np.array([x, y, heading, speed]), route, gate, exit_arm, entry)
            began = time.perf_counter()
            leaf, _ = search_against(searched, car, cache.nodes, others, present, False)
            seconds.append(time.perf_counter() - began)
            computed = cache.nodes.stamp == cache.generation
            nodes.append([int(computed[offsets[d] : offsets[d + 1]].sum()) for d in range(n)])
            accel, yaw_rate = model.controls[int(leaf[0]) // n_actions ** (n - 1)]
            x, y, heading, speed, gate = advance_car(
                x, y, heading, speed, accel, yaw_rate, route, gate, config.dt, config.v_max
            )
    return np.array(nodes, dtype=np.int64), np.array(seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--terminal-values", default=",".join(TERMINAL_VALUES), help="comma-separated forms")
    parser.add_argument("--starts", type=int, default=40, help="disturbed starts driven")
    parser.add_argument("--steps", type=int, default=30, help="most steps driven from each start")
    args = parser.parse_args()
    forms = [form for form in args.terminal_values.split(",") if form]
    for form in forms:
        if form not in TERMINAL_VALUES:
            parser.error(f"--terminal-values: {form!r} is not one of {TERMINAL_VALUES}")
    print("| terminal value | searches | median nodes | mean | p90 | mean by depth 1..n | median ms |")
    print("|---|---:|---:|---:|---:|---|---:|")
    for form in forms:
        measure(form, 1, 1)  # compile and build the tables outside the timing
        nodes, seconds = measure(form, args.starts, args.steps)
        total = nodes.sum(axis=1)
        depths = " / ".join(f"{value:.0f}" for value in nodes.mean(axis=0))
        print(
            f"| {form} | {len(total)} | {np.median(total):.0f} | {total.mean():.0f} | "
            f"{np.percentile(total, 90):.0f} | {depths} | {np.median(seconds) * 1e3:.3f} |"
        )


if __name__ == "__main__":
    main()

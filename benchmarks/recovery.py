"""How often a lone level-0 car recovers from a disturbed state on the ring or in an arm's mouth.

    python benchmarks/recovery.py                          # 300 moving + 150 at rest, default n = 7
    python benchmarks/recovery.py --horizon 4 --count 600 --png docs/recovery_failures.png

A disturbed state (:func:`roundabout_env.scenarios.disturbed_scenario`) is one car on the ring or
in an arm's mouth, heading within 60° of the counter-clockwise direction, at 0–2.5 m/s (a hard
stop takes under 1 m), its c-zone on the road and breaking no marking; the other car is parked
beyond its own objective and leaves at the first step. The car is driven by ``level0`` until its
episode ends; it recovers when its result is "objective". Prints a markdown table (all moving
states, states at rest, and failures by region and by result) and, with ``--png``, draws the
failing start states on the road (docs/road.md explains the road they are measured on).

Seeds: moving state i uses seed ``--seed + i``, at-rest state i seed ``--seed + 100000 + i``, the
same as tests/test_recovery.py, so a failure found here can be replayed there.
"""

from __future__ import annotations

import argparse
import os
from collections import Counter

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import numpy as np  # noqa: E402

import roundabout_env  # noqa: E402
from agents import make_policy, run_episode  # noqa: E402
from roundabout_env.scenarios import DISTURBED_SPEED_RANGE, disturbed_region, disturbed_scenario  # noqa: E402

#: Offset of the at-rest seeds from the moving ones, so the two samples are independent.
REST_SEED_OFFSET = 100_000


def disturbed_start(config, seed: int, at_rest: bool):
    """(region, Scenario) of the disturbed state with this seed, uniform over the circulating area."""
    speeds = (0.0, 0.0) if at_rest else DISTURBED_SPEED_RANGE
    scenario = disturbed_scenario(config, np.random.default_rng(seed), speed_range=speeds)
    return disturbed_region(config, *scenario.poses[0, :2]), scenario


def lone_car_result(env, scenario) -> str:
    """car_0's result (one of roundabout_env.CAR_RESULTS) driven by level-0 from a scenario."""
    policies = {"car_0": make_policy("level0"), "car_1": make_policy("level0")}
    return run_episode(env, policies, seed=0, scenario=scenario.reset_options()).results["car_0"]


def run_sample(env, count: int, seed: int, at_rest: bool) -> list[tuple[str, np.ndarray, str]]:
    """(region, car_0's start pose (4,), result) for ``count`` disturbed states."""
    rows = []
    for i in range(count):
        region, scenario = disturbed_start(env.config, seed + i + (REST_SEED_OFFSET if at_rest else 0), at_rest)
        rows.append((region, scenario.poses[0], lone_car_result(env, scenario)))
    return rows


def draw_failures(road, failures, path: str) -> None:
    """Draw the road and the c-zones of failing start states (coloured by result) into a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from roundabout_env.geometry import box_corners

    fig, ax = plt.subplots(figsize=(7, 7))
    ax.fill(*road.drivable_polygon.exterior.xy, color="0.75")
    ax.fill(*road.island_polygon.exterior.xy, color="0.45")
    for line in road.marking_lines:
        ax.plot(*line.xy, color="white", lw=1.5)
    colours = {"off_road": "tab:red", "deadlock": "tab:blue", "timeout": "tab:orange", "collision": "tab:purple"}
    cfg = road.config
    for result, (x, y, heading, speed) in failures:
        corners = box_corners(x, y, heading, cfg.czone_length / 2, cfg.czone_width / 2)
        ax.fill(corners[:, 0], corners[:, 1], fill=False, ec=colours.get(result, "k"), lw=1.2)
        ax.arrow(x, y, 1.5 * np.cos(heading), 1.5 * np.sin(heading), head_width=0.5, color=colours.get(result, "k"))
    for result, colour in colours.items():
        ax.plot([], [], color=colour, label=result)
    ax.legend(loc="upper right")
    reach = road.lane_start + 6.0
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.set_title(f"failing disturbed starts of a lone level-0 car ({len(failures)})")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--count", type=int, default=300, help="moving disturbed states (speed 0-2.5 m/s)")
    parser.add_argument("--rest-count", type=int, default=150, help="disturbed states at rest (v = 0)")
    parser.add_argument("--horizon", type=int, default=roundabout_env.RoundaboutConfig().horizon,
                        help="planning horizon n of the level-0 car")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first state")
    parser.add_argument("--png", default=None, help="draw the failing start states into this PNG")
    args = parser.parse_args()
    env = roundabout_env.parallel_env(config={"horizon": args.horizon})
    samples = {"moving (0-2.5 m/s)": run_sample(env, args.count, args.seed, at_rest=False),
               "at rest (v = 0)": run_sample(env, args.rest_count, args.seed, at_rest=True)}
    print(f"horizon n = {args.horizon}, level0, seeds from {args.seed}\n")
    print("| sample | states | recovered | rate | failures: ring | failures: mouth | failure results |")
    print("|---|---|---|---|---|---|---|")
    failures = []
    for name, rows in samples.items():
        failed = [(region, pose, result) for region, pose, result in rows if result != "objective"]
        failures += [(result, pose) for _, pose, result in failed]
        by_region = Counter(region for region, _, _ in failed)
        by_result = ", ".join(f"{result} {n}" for result, n in Counter(result for _, _, result in failed).most_common())
        rate = (len(rows) - len(failed)) / max(len(rows), 1)
        print(f"| {name} | {len(rows)} | {len(rows) - len(failed)} | {100 * rate:.1f} % | {by_region['ring']} | {by_region['mouth']} | {by_result or '-'} |")
    for result, pose in failures:
        print(f"failed ({result}): x={pose[0]:.2f} y={pose[1]:.2f} heading={pose[2]:.3f} v={pose[3]:.2f}")
    if args.png:
        draw_failures(env.model.road, failures, args.png)
        print(f"\nwrote {args.png}")


if __name__ == "__main__":
    main()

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

Seeds: those of :mod:`agents.experiments.recovery` (moving state i: ``--seed + i``; at rest:
``--seed + 100000 + i``), the same as tests/test_recovery.py, so a failure found here can be
replayed there.
"""

from __future__ import annotations

import argparse
import math
import os
from collections import Counter

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import roundabout_env  # noqa: E402
from agents.experiments.recovery import recovery_sample
from roundabout_env.config import TERMINAL_VALUES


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
    colours = {
        "off_road": "tab:red",
        "deadlock": "tab:blue",
        "timeout": "tab:orange",
        "collision": "tab:purple",
    }
    cfg = road.config
    for result, (x, y, heading, _speed) in failures:
        corners = box_corners(x, y, heading, cfg.czone_length / 2, cfg.czone_width / 2)
        ax.fill(corners[:, 0], corners[:, 1], fill=False, ec=colours.get(result, "k"), lw=1.2)
        ax.arrow(
            x,
            y,
            1.5 * math.cos(heading),
            1.5 * math.sin(heading),
            head_width=0.5,
            color=colours.get(result, "k"),
        )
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
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--count", type=int, default=300, help="moving disturbed states (speed 0-2.5 m/s)")
    parser.add_argument("--rest-count", type=int, default=150, help="disturbed states at rest (v = 0)")
    parser.add_argument(
        "--horizon",
        type=int,
        default=roundabout_env.RoundaboutConfig().horizon,
        help="planning horizon n of the level-0 car",
    )
    parser.add_argument(
        "--terminal-value",
        choices=TERMINAL_VALUES,
        default=roundabout_env.RoundaboutConfig().terminal_value,
        help="the search's terminal term (RoundaboutConfig.terminal_value; none: the paper's form)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the first state")
    parser.add_argument("--png", default=None, help="draw the failing start states into this PNG")
    args = parser.parse_args()
    env = roundabout_env.parallel_env(config={"horizon": args.horizon, "terminal_value": args.terminal_value})
    samples = {
        "moving (0-2.5 m/s)": recovery_sample(env, args.count, at_rest=False, first_seed=args.seed),
        "at rest (v = 0)": recovery_sample(env, args.rest_count, at_rest=True, first_seed=args.seed),
    }
    print(
        f"horizon n = {args.horizon}, terminal value {args.terminal_value}, level0, seeds from {args.seed}\n"
    )
    print("| sample | states | recovered | rate | failures: ring | failures: mouth | failure results |")
    print("|---|---|---|---|---|---|---|")
    failures = []
    for name, runs in samples.items():
        failed = [run for run in runs if not run.recovered]
        failures += [(run.result, run.start) for run in failed]
        by_region = Counter(run.region for run in failed)
        by_result = ", ".join(
            f"{result} {n}" for result, n in Counter(run.result for run in failed).most_common()
        )
        rate = (len(runs) - len(failed)) / max(len(runs), 1)
        print(
            f"| {name} | {len(runs)} | {len(runs) - len(failed)} | {100 * rate:.1f} % | {by_region['ring']} "
            f"| {by_region['mouth']} | {by_result or '-'} |"
        )
    for run in (run for runs in samples.values() for run in runs if not run.recovered):
        x, y, heading, speed = run.start
        print(
            f"failed ({run.result}): seed {run.seed}, x={x:.2f} y={y:.2f} heading={heading:.3f} v={speed:.2f}"
        )
    if args.png:
        draw_failures(env.model.road, failures, args.png)
        print(f"\nwrote {args.png}")


if __name__ == "__main__":
    main()

"""Grid search for the two hand-picked starts of tests/test_level_k.py, car_0 from the south
bound north, car_1 from the east bound west (they meet where car_1 enters the ring):

* ``fig3`` (the named scenario, ``roundabout_env.scenarios.fig3_scenario``): the adaptive
  controller as car_0 passes first against a type-1 opponent and yields to a type-2 one, the
  paper's Fig. 3 contrast, with the belief P2 ending on the right side of 0.5 in both;
* ``level2-first``: a level-2 driver goes first against a level-1 driver whichever car it drives.

Prints every start (car_0's distance before the ring [m] and speed [m/s], car_1's) that shows
the contrast, best margin (in steps) first.

    python benchmarks/scenario_search.py                       # fig3, the default config
    python benchmarks/scenario_search.py --contrast level2-first --workers 2
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

import roundabout_env
from agents import make_policy, run_episode
from agents.experiments.parallel import imap_ordered
from roundabout_env.scenarios import entry_pose

#: (entry arm, exit arm) of car_0 (south to north) and car_1 (east to west), as in Fig. 3.
ROUTES = [(3, 1), (0, 2)]


def _options(config, start) -> dict:
    d0, v0, d1, v1 = start
    return {
        "initial_state": [list(entry_pose(config, 3, d0, v0)), list(entry_pose(config, 0, d1, v1))],
        "routes": ROUTES,
    }


def level2_first(start: tuple[float, float, float, float]) -> dict | None:
    """Level-2 against level-1 from ``start``, each way round; a row if level-2 finishes first
    both times and both encounters succeed, else None."""
    env = roundabout_env.parallel_env()
    margins = []
    for aggressive in ("car_0", "car_1"):
        names = {agent: ("level2" if agent == aggressive else "level1") for agent in ("car_0", "car_1")}
        result = run_episode(
            env,
            {agent: make_policy(name) for agent, name in names.items()},
            seed=0,
            scenario=_options(env.config, start),
        )
        yielding = "car_1" if aggressive == "car_0" else "car_0"
        if result.outcome != "success" or result.finish_step[aggressive] >= result.finish_step[yielding]:
            return None
        margins.append(result.finish_step[yielding] - result.finish_step[aggressive])
    return {"start": start, "steps between the cars": margins, "margin": min(margins)}


def contrast(start: tuple[float, float, float, float]) -> dict | None:
    """Both fig3 encounters from ``start`` = (d0, v0, d1, v1); a row if it shows the contrast, else None."""
    env = roundabout_env.parallel_env()
    options = _options(env.config, start)
    results = {}
    for k in (1, 2):
        result = run_episode(
            env,
            {"car_0": make_policy("adaptive"), "car_1": make_policy(f"level{k}")},
            seed=0,
            scenario=options,
        )
        if result.outcome != "success":
            return None
        results[k] = result
    ego1, opp1 = results[1].finish_step["car_0"], results[1].finish_step["car_1"]
    ego2, opp2 = results[2].finish_step["car_0"], results[2].finish_step["car_1"]
    beliefs1, beliefs2 = results[1].beliefs["car_0"], results[2].beliefs["car_0"]
    if not (ego1 < opp1 and ego2 > opp2 and beliefs1[-1] < 0.5 and beliefs2[-1] >= 0.5):
        return None
    return {
        "start": start,
        "vs type-1": (ego1, opp1, beliefs1[-1]),
        "vs type-2": (ego2, opp2, beliefs2[-1]),
        "margin": min(opp1 - ego1, ego2 - opp2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--contrast", choices=("fig3", "level2-first"), default="fig3", help="which start to search for"
    )
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--show", type=int, default=10, help="rows to print")
    args = parser.parse_args()
    grid = (
        np.arange(4.0, 21.0, 4.0).tolist(),
        [2.0, 3.5, 5.0],
        np.arange(10.0, 25.5, 3.0).tolist(),
        [2.0, 3.5, 5.0],
    )
    starts = list(itertools.product(*grid))
    check = contrast if args.contrast == "fig3" else level2_first
    rows = [row for row in imap_ordered(check, starts, workers=args.workers, description="starts") if row]
    rows.sort(key=lambda row: -row["margin"])
    print(f"{len(rows)} of {len(starts)} starts show the {args.contrast} contrast (start = d0, v0, d1, v1)")
    for row in rows[: args.show]:
        print(row)


if __name__ == "__main__":
    main()

"""Grid search for the named scenario ``fig3``: one initial condition where the adaptive
controller (car_0, from the south, bound north) passes first against a type-1 opponent and yields
to a type-2 one (car_1, from the east, bound west), the paper's Fig. 3 contrast.

Prints every start (car_0's distance before the ring [m] and speed [m/s], car_1's) that shows
the contrast, with both encounters' finishing steps and final beliefs P2, best margin first. The
chosen start goes into ``roundabout_env.scenarios.fig3_scenario``; tests/test_level_k.py holds
it to the contrast.

    python benchmarks/scenario_search.py                # the default config
    python benchmarks/scenario_search.py --workers 2
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

import roundabout_env
from agents import make_policy, run_episode
from agents.parallel import imap_ordered
from roundabout_env.scenarios import entry_pose

#: (entry arm, exit arm) of car_0 (south to north) and car_1 (east to west), as in Fig. 3.
ROUTES = [(3, 1), (0, 2)]


def contrast(start: tuple[float, float, float, float]) -> dict | None:
    """Both encounters from ``start`` = (d0, v0, d1, v1); a row if it shows the contrast, else None."""
    d0, v0, d1, v1 = start
    env = roundabout_env.parallel_env()
    options = {"initial_state": [list(entry_pose(env.config, 3, d0, v0)), list(entry_pose(env.config, 0, d1, v1))], "routes": ROUTES}
    results = {}
    for k in (1, 2):
        result = run_episode(env, {"car_0": make_policy("adaptive"), "car_1": make_policy(f"level{k}")}, seed=0, scenario=options)
        if result.outcome != "success":
            return None
        results[k] = result
    ego1, opp1 = results[1].finish_step["car_0"], results[1].finish_step["car_1"]
    ego2, opp2 = results[2].finish_step["car_0"], results[2].finish_step["car_1"]
    beliefs1, beliefs2 = results[1].beliefs["car_0"], results[2].beliefs["car_0"]
    if not (ego1 < opp1 and ego2 > opp2 and beliefs1[-1] < 0.5 and beliefs2[-1] >= 0.5):
        return None
    return {"start": start, "vs type-1": (ego1, opp1, beliefs1[-1]), "vs type-2": (ego2, opp2, beliefs2[-1]),
            "margin": min(opp1 - ego1, ego2 - opp2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--show", type=int, default=10, help="rows to print")
    args = parser.parse_args()
    grid = (np.arange(4.0, 21.0, 4.0).tolist(), [2.0, 3.5, 5.0], np.arange(10.0, 25.5, 3.0).tolist(), [2.0, 3.5, 5.0])
    starts = list(itertools.product(*grid))
    rows = [row for row in imap_ordered(contrast, starts, workers=args.workers, description="starts") if row]
    rows.sort(key=lambda row: -row["margin"])
    print(f"{len(rows)} of {len(starts)} starts show the contrast (d0, v0, d1, v1: ego step, opponent step, final P2)")
    for row in rows[: args.show]:
        print(row["start"], "vs type-1", row["vs type-1"], "vs type-2", row["vs type-2"], "margin", row["margin"])


if __name__ == "__main__":
    main()

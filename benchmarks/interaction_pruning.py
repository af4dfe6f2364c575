"""Exact interaction pruning among N cars (agents.drivers.game.interacts): how many searches it
leaves out, what it saves per decision, and a check that every decision is bit-identical.

States: car_0's infos in seeded encounters (the adaptive controller against N − 1 mixed
opponents, default config). At each state every car on the road decides, once with pruning and
once without, with the level-1, level-2, quantal (k = 2) and adaptive drivers; actions and the
first-action values of the level-k search are compared bit for bit. Times are the process's CPU
time per step of all cars' decisions (steadier than wall time on a shared machine).

    python benchmarks/interaction_pruning.py                       # N = 2, 3, 4, 6, 8; 200 encounters
    python benchmarks/interaction_pruning.py --cars 4 --encounters 20
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import roundabout_env
from agents.drivers.adaptive import AdaptiveDriver
from agents.drivers.game import PlannerDriver, slot_pools
from agents.drivers.level_k import LevelKDriver
from agents.drivers.quantal import QuantalLevelKDriver
from agents.policy import empty_traffic, read_info

sys.path.insert(0, os.path.dirname(__file__))
from decision_latency import recorded_states  # noqa: E402

DRIVERS = {
    "level1": lambda: LevelKDriver(1),
    "level2": lambda: LevelKDriver(2),
    "quantal k=2": lambda: QuantalLevelKDriver(k=2),
    "adaptive": AdaptiveDriver,
}


def replay(make, config, episodes, prune: bool):
    """(actions, values, searches, CPU ms) per state of a fresh driver per episode, every car on
    the road deciding."""
    traffic = empty_traffic(config)
    out = np.full((1, config.n_cars), -1, dtype=np.int64)
    actions, values, searches, times = [], [], [], []
    for states in episodes:
        driver = make()
        driver.bind(1, config)
        driver.set_pruning(prune)
        driver.reset(0, tuple(range(config.n_cars)))
        for _, info in states:
            read_info(info, traffic, config)
            start = time.process_time()
            PlannerDriver.act(driver, traffic, traffic.active.copy(), out)
            times.append(1000 * (time.process_time() - start))
            actions.append(out.copy())
            values.append(driver._values.copy())
            searches.append(int((slot_pools(config, 0).leaves[0] >= 0).sum()))
    return np.array(actions), np.array(values), np.array(searches), np.array(times)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--cars", default="2,3,4,6,8", help="comma-separated N")
    parser.add_argument("--encounters", type=int, default=200, help="encounters per N")
    args = parser.parse_args()
    print(
        "| N | driver | states | identical | searches / state, pruned | unpruned | left out | "
        "CPU median ms, pruned | unpruned |"
    )
    print("|---:|---|---:|---|---:|---:|---:|---:|---:|")
    for n_cars in [int(n) for n in args.cars.split(",")]:
        config = roundabout_env.RoundaboutConfig(n_cars=n_cars)
        episodes = recorded_states(config, args.encounters, max_states=10**9)
        for name, make in DRIVERS.items():
            pruned = replay(make, config, episodes, prune=True)
            unpruned = replay(make, config, episodes, prune=False)
            identical = (
                np.array_equal(pruned[0], unpruned[0]) and pruned[1].tobytes() == unpruned[1].tobytes()
            )
            left_out = 1 - pruned[2].sum() / unpruned[2].sum()
            print(
                f"| {n_cars} | {name} | {len(pruned[2])} | {'yes' if identical else 'NO'} | "
                f"{pruned[2].mean():.2f} | {unpruned[2].mean():.2f} | {100 * left_out:.1f} % | "
                f"{np.median(pruned[3]):.2f} | {np.median(unpruned[3]):.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()

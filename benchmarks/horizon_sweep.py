"""Success of an ego against the paper's mixed opponent for several planning horizons n, on the
same seeded encounters (the figures behind the default n in docs/horizon.md).

Each horizon plays encounters 0..N−1 with every other setting at its default, so the rows are
paired: the last columns count the encounters won at this n but not at the first one listed, and
the reverse.

    python benchmarks/horizon_sweep.py                          # adaptive, n = 4..7, 200 encounters
    python benchmarks/horizon_sweep.py --ego level1 --horizons 5,6 --episodes 500 --workers 2
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path
from tempfile import TemporaryDirectory

from agents.binomial import wilson_interval
from agents.experiments.encounters import FAILURES, run_encounters
from roundabout_env import RoundaboutConfig


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--ego", default="adaptive", help="ego policy (car_0)")
    parser.add_argument("--horizons", default="4,5,6,7", help="comma-separated horizons n")
    parser.add_argument("--episodes", type=int, default=200, help="encounters (seeds 0..N-1)")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    seeds = list(range(args.episodes))
    print(
        f"| n | success | 95 % Wilson | {' | '.join(FAILURES)} | won only here | won only at the first n | "
        "seconds |"
    )
    print("|---:|---:|---|" + "---:|" * len(FAILURES) + "---:|---:|---:|")
    first = None
    with TemporaryDirectory() as folder:
        for horizon in [int(h) for h in args.horizons.split(",")]:
            start = time.perf_counter()
            config = RoundaboutConfig(horizon=horizon)
            records = run_encounters(
                args.ego, seeds, Path(folder) / f"n{horizon}.jsonl", workers=args.workers, config=config
            )
            won = {r["seed"] for r in records if r["outcome"] == "success"}
            first = won if first is None else first
            counts = Counter(r["outcome"] for r in records)
            low, high = wilson_interval(len(won), len(records))
            print(
                f"| {horizon} | {100 * len(won) / len(records):.1f} % | {100 * low:.1f}–{100 * high:.1f} % | "
                + " | ".join(str(counts[f]) for f in FAILURES)
                + f" | {len(won - first)} | {len(first - won)} | {time.perf_counter() - start:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()

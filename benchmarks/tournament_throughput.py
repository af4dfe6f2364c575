"""Measure tournament throughput: encounters per second for 1 and 2 workers (and on Ray).

    python benchmarks/tournament_throughput.py   # level0,level1,adaptive, 20 encounters per pairing
    python benchmarks/tournament_throughput.py --policies level1,level2,ppo --episodes 30 --workers 1,2 --ray

Each run plays the full tournament (every ordered pairing) into a fresh temporary directory and
reports encounters / wall time, including the start of the worker processes (and of a local Ray
with ``--ray``). It also checks that the outcome tables of all runs are identical (the timing
columns are left out of that comparison). Prints a markdown table. Expect noise from other work
on the machine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from agents.experiments.tournament import outcome_table, parse_specs, run_tournament


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--policies", default="level0,level1,adaptive", help="comma-separated policies")
    parser.add_argument("--episodes", type=int, default=20, help="encounters per pairing")
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts to measure")
    parser.add_argument("--chunk", type=int, default=10, help="encounters per job")
    parser.add_argument(
        "--ray",
        action="store_true",
        help="also measure the Ray backend (a local Ray) at the largest worker count",
    )
    parser.add_argument("--seed", type=int, default=0, help="first encounter seed")
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    counts = [int(n) for n in args.workers.split(",")]
    runs = [("local", n) for n in counts] + ([("ray", max(counts))] if args.ray else [])
    pairings = len(parse_specs(args.policies)) ** 2
    print(
        f"tournament {args.policies}: {pairings} pairings x {args.episodes} encounters = "
        f"{pairings * args.episodes} encounters; "
        f"{os.cpu_count()} cores\n"
    )
    print("| backend | workers | seconds | encounters/s |")
    print("|---|---|---|---|")
    tables = []
    for backend, workers in runs:
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            results = run_tournament(
                args.policies,
                args.episodes,
                out,
                workers=workers,
                chunk=args.chunk,
                seed=args.seed,
                backend=backend,
                progress=False,
            )
            elapsed = time.perf_counter() - start
        tables.append(outcome_table(results["rows"]))
        print(
            f"| {backend} | {workers} | {elapsed:.1f} | {results['encounters_played'] / elapsed:.2f} |",
            flush=True,
        )
    same = all(table == tables[0] for table in tables)
    print(f"\noutcome tables identical across runs: {same}")
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()

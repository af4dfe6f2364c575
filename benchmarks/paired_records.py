"""Pair two files of `roundabout reproduce` encounter records by seed and print the paired table:
for two runs that `reproduce` cannot pair itself, e.g. the same ego under two configs.

    python benchmarks/paired_records.py A/encounters_adaptive.jsonl B/encounters_adaptive.jsonl \
        --names "paper form" "lone_car"

Each file's complete records are read as they are (its settings line is not checked against a
config, so the two may differ in any setting); the encounters must be the same ones, which the
script checks by the opponent's type on every common seed. The table is
:func:`agents.experiments.encounters.paired_table`'s (all encounters, then by opponent type),
with the exact binomial p-value of the split.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def read_records(path: Path) -> list[dict]:
    """The complete encounter records of a JSON-lines file (lines without a seed and outcome,
    such as the settings line, are skipped)."""
    records = []
    for line in path.read_text().splitlines():
        record = json.loads(line) if line.strip() else {}
        if isinstance(record, dict) and "seed" in record and "outcome" in record:
            records.append(record)
    if not records:
        raise SystemExit(f"{path}: no encounter records")
    return records


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("first", type=Path)
    parser.add_argument("second", type=Path)
    parser.add_argument("--names", nargs=2, default=None, help="labels of the two runs (default: the paths)")
    args = parser.parse_args(argv)

    from agents.experiments.encounters import paired_comparisons, paired_table

    first, second = read_records(args.first), read_records(args.second)
    names = args.names or [str(args.first), str(args.second)]
    by_seed = {r["seed"]: r for r in second}
    differ = [
        r["seed"]
        for r in first
        if r["seed"] in by_seed and r["opponent_type"] != by_seed[r["seed"]]["opponent_type"]
    ]
    if differ:
        raise SystemExit(f"not the same encounters: the opponent's type differs at seeds {differ[:10]}")
    print(paired_table(paired_comparisons(names[0], first, names[1], second)))


if __name__ == "__main__":
    main()

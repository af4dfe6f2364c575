"""Continuous traffic's speed: TrafficSim steps per second with the cars on the road they carry.

    python benchmarks/traffic_speed.py                    # this checkout: steps/s, cars on the road
    python benchmarks/traffic_speed.py --base ../old      # and against another checkout, ABBA
    taskset -c 1 python benchmarks/traffic_speed.py --cases gap16 --steps 4800 --repeats 5

The cases (``--cases``, comma-separated):

* ``gap16``: gap-acceptance drivers only, 600 veh/h on every arm, at most 16 cars on the road:
  the road holds 15–16 cars most of the time (the issue's "16 cars alive, gap-acceptance only");
* ``gap24``: gap-acceptance drivers only, 400 veh/h/arm, the default capacity of 24 (about 18
  cars on the road, queues on the arms);
* ``gym16``: the Gymnasium view (``roundabout_env/RoundaboutTraffic-v0``) of ``gap16``, its ego
  random, the first car to arrive after two minutes: ``env.step`` calls (resets not timed);
* ``mix``: the default mix (level-1 40 %, level-2 30 %, adaptive 20 %, gap-acceptance 10 %) at
  100 veh/h/arm (a few cars on the road; ``--mix-steps`` steps, the level-k searches are slow).

Each figure times ``TrafficSim.step`` calls only (``env.step`` for ``gym16``), after the first two
simulated minutes of the run (untimed: the road fills) and an untimed first run that loads the
compiled functions (:func:`side_by_side.traffic_burst`). Alone, the figure is the median over
``--repeats`` runs (seeds 0, 1, ...) in this process. With ``--base``, each case runs in one
worker process per checkout in alternating bursts (:mod:`side_by_side`: ABBA, ``--repeats``
bursts each, the median of the per-pair ratios new / base and its middle half), so both see the
same noise of the moment. The process is not pinned to a core: run it under ``taskset``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import side_by_side  # noqa: E402

#: case name -> (side_by_side work item, description)
CASES = {
    "gap16": ("traffic:600:16:gap-acceptance", "gap-acceptance only, 600 veh/h/arm, capacity 16"),
    "gap24": ("traffic:400:24:gap-acceptance", "gap-acceptance only, 400 veh/h/arm, capacity 24"),
    "gym16": ("traffic-gym:600:16:gap-acceptance", "Gymnasium view of gap16 (ego random)"),
    "mix": ("traffic:100:24:default", "default mix, 100 veh/h/arm, capacity 24"),
}


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument(
        "--cases", default="gap16,gap24,gym16,mix", help=f"comma-separated, of {sorted(CASES)}"
    )
    parser.add_argument(
        "--steps", type=int, default=2400, help="timed steps per run of the gap-acceptance cases"
    )
    parser.add_argument("--mix-steps", type=int, default=480, help="timed steps per run of the mix case")
    parser.add_argument(
        "--repeats", type=int, default=3, help="runs per case (with --base: bursts per checkout)"
    )
    parser.add_argument(
        "--base", type=Path, help="another checkout to compare with (a folder with roundabout_env/)"
    )
    parser.add_argument(
        "--new",
        type=Path,
        default=Path(__file__).resolve().parents[1],
        help="the checkout compared with --base",
    )
    args = parser.parse_args(argv)
    args.cases = [case.strip() for case in args.cases.split(",") if case.strip()]
    unknown = [case for case in args.cases if case not in CASES]
    if unknown or not args.cases:
        parser.error(f"--cases: unknown {unknown}; give some of {sorted(CASES)}")
    for name in ("steps", "mix_steps", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    for name in ("base", "new"):
        tree = getattr(args, name)
        if tree is not None and not (tree / "roundabout_env").is_dir():
            parser.error(
                f"--{name} must be a checkout of this repository (with roundabout_env/), got {tree!s}"
            )
    return args


def alone(item: str, steps: int, repeats: int) -> tuple[float, float]:
    """(median steps/s over ``repeats`` runs, mean cars on the road) of a case in this process."""
    kind, _, spec = item.partition(":")
    arrivals = side_by_side.traffic_arrivals(spec)
    if kind == "traffic-gym":
        env = side_by_side.traffic_gym_env(arrivals)

        def burst(steps, seed):
            return side_by_side.traffic_gym_burst(env, steps, seed)
    else:

        def burst(steps, seed):
            return side_by_side.traffic_burst(arrivals, steps, seed)

    burst(20, 10**6)  # loads the compiled functions
    rates, alive = [], []
    for seed in range(repeats):
        seconds, cars = burst(steps, seed)
        rates.append(steps / seconds)
        alive.append(cars)
    return statistics.median(rates), statistics.mean(alive)


def main(argv=None) -> None:
    args = parse_args(argv)
    if args.base is None:
        print(f"checkout: {args.new.resolve()}; {args.repeats} runs per case, seeds 0..{args.repeats - 1}\n")
        print("| case | timed steps per run | cars on the road (mean) | steps/s (median) |")
        print("|---|---:|---:|---:|")
    else:
        print(f"base: {args.base.resolve()}; new: {args.new.resolve()}; {args.repeats} bursts each, ABBA\n")
        print("| case | timed steps per burst | base steps/s | new steps/s | new / base | middle half |")
        print("|---|---:|---:|---:|---:|---|")
    for case in args.cases:
        item, description = CASES[case]
        steps = args.mix_steps if case == "mix" else args.steps
        if args.base is None:
            rate, alive = alone(item, steps, args.repeats)
            print(f"| {description} | {steps} | {alive:.1f} | {rate:,.0f} |", flush=True)
        else:
            row = side_by_side.compare(args.base, args.new, item, args.repeats, steps, 20)
            print(
                f"| {description} | {steps} | {row['base']:,.0f} | {row['new']:,.0f} | {row['ratio']:.2f} "
                f"| {row['low']:.2f}–{row['high']:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()

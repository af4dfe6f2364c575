"""``roundabout capacity``: entry capacity at saturation against the circulating flow, beside the HCM."""

from __future__ import annotations

from agents.help_format import DefaultsHelpFormatter


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "capacity",
        help="measure the east entry's capacity against the circulating flow, beside the HCM model",
        description="One run per conflicting demand Q: the east arm's demand (--demand) keeps its queue "
        "from emptying, the west and south arms send Q veh/h each to the north exit; after the warm-up the "
        "east entry's flow into the ring (its capacity) and the circulating flow in front of it are counted. "
        "Writes OUT/results.md, OUT/capacity.png (beside the HCM 6th edition's single-lane "
        "c = 1380·exp(−1.02e-3·v_c)); each finished point is kept in OUT/capacity.jsonl and skipped when the "
        "command runs again with the same settings (--overwrite starts afresh). docs/traffic.md has the "
        "method.",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument(
        "--conflicting",
        default="0,150,300,450,600",
        help="comma-separated demands of the west and south arms [veh/h]",
    )
    parser.add_argument("--demand", type=float, default=1800.0, help="the east arm's demand [veh/h]")
    parser.add_argument("--minutes", type=float, default=10.0, help="simulated minutes per point")
    parser.add_argument("--warmup", type=float, default=60.0, help="seconds before the counting starts")
    parser.add_argument(
        "--mix",
        default="gap-acceptance",
        help="drivers and shares, NAME=SHARE,... (default: gap-acceptance alone)",
    )
    parser.add_argument("--seed", type=int, default=0, help="the runs' seed")
    parser.add_argument("--capacity", type=int, default=32, help="the most cars on the road at once")
    parser.add_argument(
        "--stuck-timeout",
        type=float,
        default=600.0,
        help="seconds without moving before a car is removed (long: the east queue's head waits for gaps)",
    )
    parser.add_argument("--out", default="runs/capacity", help="output folder")
    parser.add_argument("--overwrite", action="store_true", help="delete the finished points in OUT first")
    parser.add_argument("--no-progress-bar", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args) -> int:
    from agents.commands.traffic import parse_flows
    from agents.errors import UsageError, user_input
    from agents.experiments.capacity import TABLE, point_arrivals, run_capacity
    from agents.experiments.traffic_runs import markdown
    from agents.media.plots import plot_capacity
    from agents.outputs import folder_lock
    from roundabout_env.arrivals import ArrivalConfig, parse_mix
    from roundabout_env.traffic import TrafficSim

    conflicting = parse_flows(args.conflicting, "--conflicting")
    if not 0.0 <= args.warmup < args.minutes * 60.0:
        raise UsageError(f"--warmup must be in [0, MINUTES·60) s, got {args.warmup:g}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    with user_input():
        arrivals = ArrivalConfig(
            flow=(args.demand, 0.0, max(conflicting), max(conflicting)),
            duration=args.minutes * 60.0,
            mix=parse_mix(args.mix),
            capacity=args.capacity,
            stuck_timeout=args.stuck_timeout,
        )
        TrafficSim(
            point_arrivals(arrivals, max(conflicting)).replace(duration=1.0)
        )  # the mix's drivers, resolved before any run
    with folder_lock(args.out) as lock:
        out = lock.parent
        records = run_capacity(
            conflicting, arrivals, args.seed, args.warmup, out, args.overwrite, not args.no_progress_bar
        )
        table = markdown(records, TABLE)
        (out / "results.md").write_text(table + "\n")
        plot_capacity({f"{args.mix} (v ≤ 5 m/s, 10 m island)": records}, out / "capacity.png")
    print(table)
    print(f"wrote {args.out}/results.md, capacity.png, capacity.jsonl")
    return 0

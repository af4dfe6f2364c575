"""``roundabout traffic``: continuous traffic at given flows, and its measures."""

from __future__ import annotations

from agents.help_format import DefaultsHelpFormatter

DEFAULT_MIX = "level1=0.4,level2=0.3,adaptive=0.2,gap-acceptance=0.1"
#: The options of a run's arrivals and their defaults (destination: default), shared with
#: ``roundabout record --traffic`` (:func:`add_arrival_arguments`, :func:`run_arrivals`).
ARRIVAL_DEFAULTS = {
    "flow": "300",
    "minutes": 10.0,
    "mix": DEFAULT_MIX,
    "headway": "poisson",
    "capacity": 24,
    "stuck_timeout": 60.0,
}


def add_arrival_arguments(parser, flow_help: str, minutes: float = ARRIVAL_DEFAULTS["minutes"]) -> None:
    """The options of a run's arrivals (:data:`ARRIVAL_DEFAULTS`; ``minutes`` the default of
    --minutes) on ``parser`` (a parser or an argument group); :func:`run_arrivals` reads them."""
    defaults = ARRIVAL_DEFAULTS
    parser.add_argument("--flow", default=defaults["flow"], help=flow_help)
    parser.add_argument("--minutes", type=float, default=minutes, help="simulated minutes per run")
    parser.add_argument(
        "--mix",
        default=defaults["mix"],
        help=f"drivers and their shares, NAME=SHARE,... (policy names or specs; default: {DEFAULT_MIX})",
    )
    parser.add_argument(
        "--headway", choices=("poisson", "fixed"), default=defaults["headway"], help="headways"
    )
    parser.add_argument(
        "--capacity", type=int, default=defaults["capacity"], help="the most cars on the road at once"
    )
    parser.add_argument(
        "--stuck-timeout",
        type=float,
        default=defaults["stuck_timeout"],
        help="seconds without moving before a car is removed",
    )


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "traffic",
        help="run continuous traffic at given flows and write its measures (table, plots)",
        description="Cars arrive on every arm at FLOW veh/h (Poisson or fixed headways, seeded), each "
        "driven by a driver drawn from the mix, for MINUTES simulated minutes per flow. Writes "
        "OUT/results.md and results.csv (throughput, delay against the free-flow travel time, queues, "
        "collisions, off-road exits and stuck cars removed per 1000 vehicles, deadlock events), "
        "OUT/traffic.png, and the vehicles of each run in OUT/vehicles_FLOW.csv. Each finished flow is kept "
        "in OUT/runs.jsonl and skipped when the command runs again with the same settings; other settings "
        "stop the run (--overwrite starts afresh). docs/traffic.md defines the measures.",
        formatter_class=DefaultsHelpFormatter,
    )
    add_arrival_arguments(parser, "comma-separated flows per arm [veh/h], one run each")
    parser.add_argument("--seed", type=int, default=0, help="the runs' seed (arrivals, drivers)")
    parser.add_argument(
        "--config",
        default=None,
        metavar="JSON",
        help="the road's RoundaboutConfig overrides as a JSON object (not n_cars: the capacity sets it), "
        'e.g. \'{"terminal_value": "lone_car"}\'; every driver of the mix uses it',
    )
    parser.add_argument("--out", default="runs/traffic", help="output folder")
    parser.add_argument("--overwrite", action="store_true", help="delete the finished runs in OUT first")
    parser.add_argument("--no-progress-bar", action="store_true", help="no progress bar")
    parser.add_argument(
        "--events",
        type=int,
        default=0,
        metavar="STEPS",
        help="also write OUT/events_FLOW.jsonl: the last STEPS steps of the road (every car's pose and "
        "action) before each collision, off-road exit and stuck car removed (0: none; a flow already "
        "in OUT/runs.jsonl is not run again, so --overwrite to record it)",
    )
    parser.set_defaults(func=run)


def parse_flows(text: str, option: str = "--flow") -> list[float]:
    """Comma-separated flows [veh/h], different and non-negative, or a UsageError naming ``option``."""
    from agents.errors import UsageError

    try:
        flows = [float(item) for item in text.split(",") if item.strip()]
    except ValueError:
        raise UsageError(f"{option} {text!r}: give comma-separated numbers of veh/h, e.g. 200,400") from None
    if not flows or len(set(flows)) != len(flows) or min(flows) < 0:
        raise UsageError(f"{option} {text!r}: give one or more different flows >= 0")
    return flows


def run_arrivals(args, flows: list[float], road=None):
    """The :class:`~roundabout_env.arrivals.ArrivalConfig` of the options of
    :func:`add_arrival_arguments` at the largest of ``flows``, every flow checked, the mix's
    drivers resolved on ``road`` (RoundaboutConfig overrides, a dict, or None) and ``args.seed``
    (the runs' seed) checked, before any run; a UsageError naming what is wrong."""
    from agents.errors import UsageError, user_input
    from roundabout_env.arrivals import ArrivalConfig, parse_mix
    from roundabout_env.traffic import TrafficSim

    with user_input():
        arrivals = ArrivalConfig(
            flow=max(flows),
            headway=args.headway,
            duration=args.minutes * 60.0,
            mix=parse_mix(args.mix),
            capacity=args.capacity,
            stuck_timeout=args.stuck_timeout,
        )
        for flow in flows:
            arrivals.replace(flow=flow)
        TrafficSim(arrivals.replace(duration=1.0), road)  # the mix's drivers, resolved before any run
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    return arrivals


def run(args) -> int:
    from agents.config_option import config_overrides
    from agents.errors import UsageError, user_input
    from agents.experiments.traffic_runs import markdown, run_flows, write_tables
    from agents.media.plots import plot_traffic
    from agents.outputs import folder_lock

    flows = parse_flows(args.flow)
    with user_input():
        road = config_overrides(args.config)
    arrivals = run_arrivals(args, flows, road)
    if args.events < 0:
        raise UsageError(f"--events must be a number of steps >= 0 (0: none), got {args.events}")
    with folder_lock(args.out) as lock:
        out = lock.parent
        records = run_flows(
            flows,
            arrivals,
            args.seed,
            out,
            args.overwrite,
            not args.no_progress_bar,
            events=args.events,
            road=road,
        )
        write_tables(records, out)
        plot_traffic(records, out / "traffic.png")
    print(markdown(records))
    events = ", events_*.jsonl" if args.events else ""
    print(f"wrote {args.out}/results.md, results.csv, traffic.png, vehicles_*.csv{events}")
    return 0

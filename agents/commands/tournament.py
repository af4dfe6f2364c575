"""``roundabout tournament``: every ordered pairing of policies on the same seeded encounters."""

from __future__ import annotations

from agents.help_format import DefaultsHelpFormatter


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "tournament",
        help="play every ordered pairing of policies and write the results tables",
        description="Play every ordered pairing (A drives car_0, B drives car_1) of the given policies on "
        "the same "
        "seeded encounters (seeds SEED..SEED+EPISODES-1). Writes OUT/results.csv, results.json, results.md "
        "(markdown tables) and heatmap.png (success rate); finished pairings are kept in OUT/pairings.jsonl "
        "and "
        "skipped when the command is run again with the same settings (episodes, seed, scenario, config, "
        "package "
        "version, model files); pairings of other settings stop the run with an error (--overwrite starts "
        "afresh). Outcome columns are identical for any worker count and "
        "backend; the decision-time columns are wall-clock measurements. A policy is a name known to "
        "agents.make_policy, or sb3:PATH for a saved stable-baselines3 model.",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument(
        "--policies",
        default="level0,level1,level2,adaptive",
        help="comma-separated policies (car_0; also car_1 unless --opponents)",
    )
    parser.add_argument(
        "--opponents", default=None, help="comma-separated car_1 policies (default: the same as --policies)"
    )
    parser.add_argument("--episodes", type=int, default=100, help="encounters per pairing")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first encounter")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (or Ray tasks in flight)")
    parser.add_argument(
        "--chunk", type=int, default=10, help="encounters per job (does not change the results)"
    )
    parser.add_argument(
        "--scenario", default=None, help="a scenario name instead of seeded random encounters"
    )
    parser.add_argument("--backend", choices=("local", "ray"), default="local", help="where the jobs run")
    parser.add_argument(
        "--address", default=None, help="Ray cluster address for --backend ray (default: start a local Ray)"
    )
    parser.add_argument("--out", default="runs/tournament", help="output directory")
    parser.add_argument(
        "--overwrite", action="store_true", help="delete the finished pairings in OUT and start afresh"
    )
    parser.add_argument("--no-progress-bar", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args) -> int:
    from agents.experiments.tournament import run_tournament

    if args.address is not None and args.backend != "ray":
        raise ValueError("--address needs --backend ray")
    results = run_tournament(
        args.policies,
        args.episodes,
        args.out,
        opponents=args.opponents,
        workers=args.workers,
        seed=args.seed,
        chunk=args.chunk,
        scenario=args.scenario,
        backend=args.backend,
        address=args.address,
        progress=not args.no_progress_bar,
        overwrite=args.overwrite,
    )
    from agents.experiments.tournament import markdown

    print(markdown(results))
    if results["encounters_played"]:
        print(
            f"played {results['encounters_played']} encounters in {results['seconds']:.1f} s "
            f"({results['encounters_per_second']:.2f} encounters/s, {args.workers} worker(s), backend "
            f"{args.backend})"
        )
    if results["resumed_pairings"]:
        print(f"kept {results['resumed_pairings']} finished pairing(s) from {args.out}/pairings.jsonl")
    print(f"wrote {args.out}/results.csv, results.json, results.md, heatmap.png")
    return 0

"""``roundabout reproduce``: the paper's experiments (success rate over random encounters, the
Fig. 3 type-1/type-2 encounter and the Fig. 4 belief histories)."""

from __future__ import annotations

import json
from pathlib import Path

from agents.help_format import DefaultsHelpFormatter


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "reproduce",
        help="the paper's experiments: success rate over random encounters, Fig. 3 and Fig. 4",
        description="Run N seeded random encounters with each ego policy as car_0 against the paper's "
        "test opponent (a level-k driver of type 1 or 2, drawn from the seed), or against each --opponent, "
        "on the same encounters for every ego; print success rates with 95 % Wilson intervals and the "
        "failure breakdown; write a markdown table and JSON (with other opponents: one ego x opponent "
        "table, OUT/versus.md, with the share of encounters whose belief P2 crossed 0.5). Then play the "
        "named scenario 'fig3' with the adaptive controller against a type-1 and a type-2 opponent and plot "
        "its belief histories P2(t), and the Fig. 6 encounter against a switching opponent. Finished "
        "encounters are kept in OUT/encounters_EGO[_vs_OPPONENT].jsonl and skipped on a rerun with the same "
        "settings (ego, opponent and its parameters, config, package version); encounters of other "
        "settings stop the run with an error (--overwrite starts afresh).",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument(
        "--episodes", type=int, default=1000, help="number of random encounters (seeds 0..N-1)"
    )
    parser.add_argument(
        "--ego",
        default="adaptive,level1,level2",
        help="comma-separated ego policy names; each is paired on the same encounters with the adaptive "
        "ego, or without it with the first",
    )
    parser.add_argument(
        "--opponent",
        default="mixed",
        help="comma-separated opponent specs NAME[:key=value...] (car_1), e.g. "
        "mixed,quantal:k=1,quantal:k=2,noisy:epsilon=0.1,switching,gap-acceptance; the same seeded "
        "encounters against each, one ego x opponent table (default: the paper's mixed level-1/level-2 "
        "opponent only)",
    )
    parser.add_argument(
        "--cars",
        type=int,
        default=None,
        help="cars per encounter N (1 to 8; default: the config's, 2, the paper's table): the ego car_0 "
        "against N - 1 opponents of --opponent, each its own policy with its own seed (the mixed opponent "
        "draws each car's type); sets n_cars in the config, so the records carry its hash. Fig. 3 and Fig. 6 "
        "are two-car encounters and are skipped for N != 2",
    )
    parser.add_argument("--workers", type=int, default=1, help="worker processes")
    parser.add_argument("--out", default="reproduce_out", help="output folder")
    parser.add_argument(
        "--config",
        default=None,
        metavar="JSON",
        help="RoundaboutConfig overrides as a JSON object, e.g. '{\"meet_time_window\": null}' for "
        "independently drawn encounters (the fig3 encounter always uses the default config)",
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="delete the finished encounters of these egos in OUT and start afresh",
    )
    parser.add_argument("--skip-fig3", action="store_true", help="skip the Fig. 3 / Fig. 4 encounter")
    parser.add_argument(
        "--skip-fig6", action="store_true", help="skip the Fig. 6 encounter (a switching opponent)"
    )
    parser.set_defaults(func=run)


def _egos(text: str, config) -> list[str]:
    """The ego policy names of ``--ego``, each known to make_policy, able to drive car_0 of
    ``config`` and given once; a ValueError otherwise."""
    from agents.registry import make_policy

    egos = [name.strip() for name in text.split(",")]
    repeated = sorted({name for name in egos if egos.count(name) > 1})
    if not all(egos) or repeated:
        raise ValueError(
            f"--ego must name each ego policy once, separated by commas, got {text!r}"
            + (f" ({repeated} repeated)" if repeated else "")
        )
    for name in egos:
        make_policy(name).reset("car_0", config, seed=0)  # a bad name or parameter fails before any work
    return egos


def run(args) -> int:
    from agents.config_option import config_overrides
    from agents.errors import user_input
    from agents.experiments.opponents import parse_opponents
    from agents.outputs import folder_lock, output_folder
    from roundabout_env.config import coerce_config

    with user_input():
        for option, value in (("--episodes", args.episodes), ("--workers", args.workers)):
            if value < 1:
                raise ValueError(f"{option} must be >= 1, got {value}")
        overrides = config_overrides(args.config) or {}
        if args.cars is not None:
            if "n_cars" in overrides and overrides["n_cars"] != args.cars:
                raise ValueError(
                    f"--cars {args.cars} and --config n_cars = {overrides['n_cars']} disagree; give one"
                )
            overrides["n_cars"] = args.cars
        config = coerce_config(overrides or None)
        egos = _egos(args.ego, config)
        opponents = parse_opponents(args.opponent, config)
        out = output_folder(args.out)
    if config.n_cars != 2:
        args.skip_fig3 = args.skip_fig6 = True
    with folder_lock(out):
        _reproduce(args, out, config, egos, opponents)
    return 0


def _reproduce(args, out: Path, config, egos: list[str], opponents: list[str]) -> None:
    """The work of :func:`run` once its input is checked (``out`` held by this run)."""
    from agents.experiments.encounters import OPPONENT, load_records, run_encounters
    from agents.experiments.opponents import spec_slug

    def path_of(ego: str, opponent: str) -> Path:
        # both as file-name-safe slugs: an ego spec may hold a path (sb3:path=runs/x/model.zip)
        suffix = "" if opponent == OPPONENT else f"_vs_{spec_slug(opponent)}"
        return out / f"encounters_{spec_slug(ego)}{suffix}.jsonl"

    if not args.overwrite:
        for opponent in opponents:
            for ego in egos:  # records of other settings fail before any encounter is played
                load_records(path_of(ego, opponent), ego, config, opponent)
    seeds = list(range(args.episodes))
    by_opponent = {
        opponent: {
            ego: run_encounters(
                ego,
                seeds,
                path_of(ego, opponent),
                workers=args.workers,
                overwrite=args.overwrite,
                config=config,
                opponent=opponent,
            )
            for ego in egos
        }
        for opponent in opponents
    }
    if opponents == [OPPONENT]:
        _paper_table(out, config, egos, by_opponent[OPPONENT], path_of)
    else:
        _versus_table(out, config, egos, opponents, by_opponent, path_of)
    if not args.skip_fig3:
        reproduce_fig3(out)
    if not args.skip_fig6:
        reproduce_fig6(out)


def _interactive_seeds(records: dict, path: Path, config, opponent: str) -> set[int] | None:
    """The seeds of the encounters with a critical state of the adaptive ego (its records of this
    run, or else of an earlier run in ``path``), or None without such records."""
    from agents.experiments.encounters import load_records
    from agents.experiments.records import StaleResultsError

    adaptive = records.get("adaptive")
    if adaptive is None:
        try:
            adaptive = list(load_records(path, "adaptive", config, opponent).values())
        except StaleResultsError as error:
            print(f"not counting interactive encounters from the adaptive ego's old run: {error}")
    return {r["seed"] for r in adaptive if r["interactive"]} if adaptive else None


def _comparisons(egos: list[str], records: dict) -> list:
    """Each ego paired on the same encounters with the adaptive one, or without it with the first."""
    from agents.experiments.encounters import paired_comparisons

    reference = "adaptive" if "adaptive" in records else egos[0]
    return [
        c
        for ego in egos
        if ego != reference
        for c in paired_comparisons(reference, records[reference], ego, records[ego])
        if c.encounters
    ]


def _write_tables(out: Path, stem: str, table: str, comparisons: list, payload: dict) -> None:
    """Print the paired table after ``table`` and write both to ``OUT/STEM.md``, and ``payload``
    with the comparisons to ``OUT/STEM.json``."""
    from agents.experiments.encounters import paired_table

    if comparisons:
        paired = paired_table(comparisons)
        print("\npaired on the same encounters:\n" + paired)
        table += "\n\n" + paired
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{stem}.md").write_text(table + "\n")
    payload = {**payload, "paired": [c.to_dict() for c in comparisons]}
    (out / f"{stem}.json").write_text(json.dumps(payload, indent=2))
    print(f"wrote {out / f'{stem}.md'} and {out / f'{stem}.json'}")


def _paper_table(out: Path, config, egos, records: dict, path_of) -> None:
    """The table of every ego against the paper's mixed opponent (``results.md``/``.json``)."""
    from agents.experiments.encounters import OPPONENT, markdown_table, summarise

    interactive_seeds = _interactive_seeds(records, path_of("adaptive", OPPONENT), config, OPPONENT)
    summaries = [summarise(ego, records[ego], interactive_seeds) for ego in egos]
    table = markdown_table(summaries, cars=None if config.n_cars == 2 else config.n_cars)
    print(table)
    if interactive_seeds is None:
        print(
            "(interactive: counted from each ego's own critical states; "
            "run the adaptive ego to count them the paper's way)"
        )
    payload = {"config": config.to_dict(), "summaries": [s.to_dict() for s in summaries]}
    _write_tables(out, "results", table, _comparisons(egos, records), payload)


def _versus_table(out: Path, config, egos, opponents, by_opponent, path_of) -> None:
    """The ego x opponent table (``versus.md``/``.json``), with the pairs of :func:`_comparisons`
    against each opponent (split by the opponent's type for the mixed one only), and each ego
    against every other opponent paired with itself against the first one (the same encounters)."""
    from agents.experiments.encounters import (
        OPPONENT,
        crossing_share,
        paired_comparisons,
        summarise,
        versus_table,
    )

    rows, comparisons = [], []
    for opponent in opponents:
        records = by_opponent[opponent]
        interactive_seeds = _interactive_seeds(records, path_of("adaptive", opponent), config, opponent)
        for ego in egos:
            rows.append(
                (opponent, summarise(ego, records[ego], interactive_seeds), crossing_share(records[ego]))
            )
        for c in _comparisons(egos, records):
            if c.subset == "all" or opponent == OPPONENT:
                c.subset = f"{c.subset}, vs {opponent}"
                comparisons.append(c)
    first = opponents[0]
    for opponent in opponents[1:]:  # each ego against each opponent, paired with the first opponent
        for ego in egos:
            a, b = by_opponent[first][ego], by_opponent[opponent][ego]
            c = paired_comparisons(f"{ego} vs {first}", a, f"{ego} vs {opponent}", b)[0]  # all encounters
            c.subset = "same ego"
            comparisons.append(c)
    table = versus_table(rows)
    print(table)
    payload = {
        "config": config.to_dict(),
        "rows": [
            {"opponent": opponent, **s.to_dict(), "p2_crossed_share": crossed}
            for opponent, s, crossed in rows
        ],
    }
    _write_tables(out, "versus", table, comparisons, payload)


def reproduce_fig6(out: Path) -> None:
    """The Fig. 6 (d) encounter: the adaptive ego against a switching opponent (type-2, then type-1
    once the s-zones overlap), its belief history beside Fig. 4's and the frames as a filmstrip."""
    from agents.experiments.fig6 import run_fig6

    run_fig6(out)


def reproduce_fig3(out: Path) -> None:
    """The Fig. 3 encounter against a type-1 and a type-2 opponent, and the Fig. 4 beliefs."""
    import roundabout_env
    from agents.experiments.runner import run_episode
    from agents.registry import make_policy

    env = roundabout_env.parallel_env()
    histories = {}
    for k in (1, 2):
        result = run_episode(
            env,
            {"car_0": make_policy("adaptive"), "car_1": make_policy(f"level{k}")},
            seed=0,
            scenario="fig3",
        )
        ego, opponent = result.finish_step["car_0"], result.finish_step["car_1"]
        order = "ego first" if ego is not None and (opponent is None or ego < opponent) else "opponent first"
        print(
            f"fig3 vs type-{k}: outcome {result.outcome}; ego reaches its objective at step {ego}, "
            f"opponent at step {opponent} ({order}); final P2 = {result.beliefs['car_0'][-1]:.2f}"
        )
        histories[f"type-{k} opponent"] = result.beliefs["car_0"]
    (out / "fig4_beliefs.json").write_text(json.dumps(histories))
    try:
        from agents.media.plots import plot_beliefs
    except ImportError:
        print("agents.media.plots is not available; belief histories written as JSON only")
        return
    path = plot_beliefs(histories, out / "fig4_beliefs.png", dt=env.config.dt)
    print(f"wrote {path}")

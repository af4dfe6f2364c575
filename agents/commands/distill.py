"""``roundabout distill``: the explicit (neural-network) controller's data, training and checks.

roundabout distill dataset   --states N --out DIR        label states with the exact solver
roundabout distill dagger    --data DIR --model FILE --states N --round R
roundabout distill train     --data DIR --out FILE       train NN_A, NN_B, NN_C
roundabout distill level-k   --data DIR --out FILE       train NN_L (the distilled level-k drivers)
roundabout distill build     --data DIR --out FILE ...   all of the above, with DAgger rounds
roundabout distill agreement --episodes N [--model FILE] action agreement with the exact controller
                             [--level K]                 ... of explicit-levelK with the exact levelK
"""

from __future__ import annotations

import time
from pathlib import Path

from agents.dataclass_options import add_dataclass_arguments, dataclass_from_args
from agents.distill.settings import LabellingSettings, NetTrainSettings
from agents.errors import UsageError
from agents.help_format import DefaultsHelpFormatter
from agents.outputs import output_folder

#: The drivers whose own states a DAgger round labels: the explicit controller, or a distilled
#: level-k driver.
DAGGER_DRIVERS = ("explicit", "explicit-mixed", "explicit-level0", "explicit-level1", "explicit-level2")


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "distill",
        help="the explicit (distilled NN) controller: data sets, training, DAgger, agreement",
        description="Make the explicit controller of the paper (section IV-B): label traffic states with the "
        "exact "
        "solver, train NN_A, NN_B, NN_C, aggregate DAgger rounds, and measure how often it acts as the exact "
        "adaptive controller would.",
        formatter_class=DefaultsHelpFormatter,
    )
    sub = parser.add_subparsers(dest="distill_command", metavar="STEP")
    fmt = DefaultsHelpFormatter

    p = sub.add_parser(
        "dataset",
        help="label random and closed-loop states with the exact solver (sharded, resumable)",
        formatter_class=fmt,
        description="Label N traffic states with the exact solver: random states over the roadway and states "
        "visited in closed-loop encounters (adaptive vs mixed, mixed vs mixed; both cars' views). Written as "
        "shards with metadata in DIR; a rerun skips finished shards.",
    )
    p.add_argument(
        "--states", type=int, required=True, help="number of labelled records (states seen by one car)"
    )
    p.add_argument("--out", required=True, help="data set directory")
    p.add_argument(
        "--closed-loop-fraction",
        type=float,
        default=0.5,
        help="fraction of records from closed-loop encounters",
    )
    add_dataclass_arguments(p, LabellingSettings)
    p.set_defaults(func=run_dataset)

    p = sub.add_parser(
        "dagger",
        help="one DAgger round: roll out a trained controller, label what it visits",
        formatter_class=fmt,
        description="Roll out the explicit controller of FILE (car_0, against the mixed level-k opponent), "
        "label "
        "every state visited with the exact solver, and add the shards to DIR as round R.",
    )
    p.add_argument("--data", required=True, help="data set directory")
    p.add_argument("--model", required=True, help="weights file that drives")
    p.add_argument("--states", type=int, required=True, help="number of records to add")
    p.add_argument("--round", type=int, required=True, help="DAgger round number (1, 2, ...)")
    p.add_argument(
        "--driver",
        choices=DAGGER_DRIVERS,
        default="explicit",
        help="the distilled driver of car_0 whose states are labelled (--model: its weights; explicit-*: "
        "an NN_L file of `roundabout distill level-k`)",
    )
    add_dataclass_arguments(p, LabellingSettings)
    p.set_defaults(func=run_dagger)

    for name, help_text, description, func in (
        (
            "train",
            "train NN_A, NN_B, NN_C and save the weights",
            "Train the three nets (torch, CPU, seeded) on an 8:2 split of DIR and save FILE; prints the "
            "validation accuracies beside the paper's.",
            run_train,
        ),
        (
            "level-k",
            "train NN_L, the distilled level-0/1/2 drivers (explicit-level0 .. explicit-mixed)",
            "Train NN_L (torch, CPU, seeded) on an 8:2 split of DIR: the ego's level-0, level-1 and level-2 "
            "first actions of every record, the level one-hot as its extra input; save FILE (format "
            "roundabout-explicit-level-k/1) and print the validation accuracy per level.",
            run_level_k,
        ),
    ):
        p = sub.add_parser(name, help=help_text, formatter_class=fmt, description=description)
        p.add_argument("--data", required=True, help="data set directory")
        p.add_argument("--out", required=True, help="weights file to write (.pt)")
        add_dataclass_arguments(p, NetTrainSettings)
        p.set_defaults(func=func)

    p = sub.add_parser(
        "build",
        help="dataset, train, then DAgger rounds (dagger + train) in one go",
        formatter_class=fmt,
        description="The whole recipe of the shipped weights: label --states records, train, then for each "
        "DAgger round roll out the last weights, label --dagger-states more records and retrain on all. "
        "Resumable: finished shards are kept.",
    )
    p.add_argument("--data", required=True, help="data set directory")
    p.add_argument("--out", required=True, help="final weights file")
    p.add_argument("--states", type=int, required=True, help="records of the initial data set")
    p.add_argument(
        "--closed-loop-fraction",
        type=float,
        default=0.5,
        help="fraction of closed-loop records in the initial set",
    )
    p.add_argument("--dagger-rounds", type=int, default=2, help="DAgger rounds after the first training")
    p.add_argument("--dagger-states", type=int, default=50000, help="records added per DAgger round")
    add_dataclass_arguments(p, LabellingSettings, exclude=("seed",))  # --seed: the training's, for both
    add_dataclass_arguments(p, NetTrainSettings)
    p.set_defaults(func=run_build)

    p = sub.add_parser(
        "agreement",
        help="how often the explicit controller acts as the exact one would, along its own trajectories",
        formatter_class=fmt,
        description="Drive car_0 with the explicit controller against the mixed level-k opponent on "
        "encounters "
        "FIRST..FIRST+N-1 (the encounters of `roundabout reproduce`), ask the exact solver at every decision "
        "what "
        "the adaptive controller would do with the same belief, and print the agreement rates and outcomes.",
    )
    p.add_argument("--episodes", type=int, default=100, help="number of encounters")
    p.add_argument("--model", default=None, help="weights file (default: the shipped weights)")
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    p.add_argument("--first-seed", type=int, default=0, help="seed of the first encounter")
    p.add_argument(
        "--compare-exact",
        action="store_true",
        help="also run the exact adaptive controller on the same encounters",
    )
    p.add_argument(
        "--level",
        type=int,
        choices=(0, 1, 2),
        default=None,
        help="instead: drive car_0 with explicit-levelK (--model: its NN_L file) and count its agreement "
        "with the exact levelK driver",
    )
    p.set_defaults(func=run_agreement)
    parser.set_defaults(func=lambda args: parser.print_help() or 2)


def _dataset(out, states, fraction, labelling: LabellingSettings, command) -> dict:
    from agents.distill.dataset import plan_jobs, run_jobs, write_meta
    from roundabout_env import RoundaboutConfig

    if states < 1:
        raise UsageError(f"--states must be >= 1, got {states}")
    if not 0.0 <= fraction <= 1.0:
        raise UsageError(f"--closed-loop-fraction must be in [0, 1], got {fraction}")
    output_folder(out, "--out" if command == "dataset" else "--data")
    closed = round(states * fraction)
    jobs = plan_jobs(
        out, "random", states - closed, labelling.shard_size, labelling.seed, values=labelling.values
    ) + plan_jobs(out, "closed", closed, labelling.shard_size, labelling.seed, values=labelling.values)
    write_meta(
        out,
        RoundaboutConfig(),
        {
            "command": command,
            "states": states,
            "closed_loop_fraction": fraction,
            "shard_size": labelling.shard_size,
            "seed": labelling.seed,
            "values": labelling.values,
            "time": time.strftime("%Y-%m-%d %H:%M:%S"),
        },
    )
    start = time.perf_counter()
    summary = run_jobs(jobs, description="labelling shards", **labelling.pool())
    print(
        f"{out}: {summary['shards']} shards ({states - closed} random, {closed} closed-loop records); made "
        f"{summary['made']}, kept {summary['skipped']} finished; {time.perf_counter() - start:.0f} s"
    )
    return summary


def _dagger(data, model, states, round_, labelling: LabellingSettings, command, driver="explicit") -> dict:
    from agents.distill.dataset import plan_jobs, run_jobs, write_meta
    from agents.explicit import load_model
    from agents.explicit.model_file import LEVEL_K_FORMAT, MODEL_FORMAT
    from roundabout_env import RoundaboutConfig

    if round_ < 1:
        raise UsageError(f"--round must be >= 1, got {round_}")
    kind = MODEL_FORMAT if driver == "explicit" else LEVEL_K_FORMAT
    load_model(model, RoundaboutConfig(), kind=kind)  # fail early on a bad file
    jobs = plan_jobs(
        data,
        "dagger",
        states,
        labelling.shard_size,
        labelling.seed,
        round_,
        model_path=model,
        values=labelling.values,
        driver=driver,
    )
    write_meta(
        data,
        RoundaboutConfig(),
        {
            "command": command,
            "dagger_round": round_,
            "driver": driver,
            "model": str(model),
            "model_sha256": jobs[0].model_sha256 if jobs else None,
            "states": states,
            "seed": labelling.seed,
            "time": time.strftime("%Y-%m-%d %H:%M:%S"),
        },
    )
    start = time.perf_counter()
    summary = run_jobs(jobs, description=f"DAgger round {round_}", **labelling.pool())
    print(
        f"{data}: DAgger round {round_}: {summary['shards']} shards; made {summary['made']}, kept "
        f"{summary['skipped']}; {time.perf_counter() - start:.0f} s"
    )
    return summary


def _check_training(args) -> None:
    """The training options and the weights file ``--out``, checked before any data is read."""
    import math

    from agents.outputs import output_file

    for option, value, low in (("--epochs", args.epochs, 1), ("--batch-size", args.batch_size, 1)):
        if value < low:
            raise UsageError(f"{option} must be >= {low}, got {value}")
    if args.threads < 1:
        raise UsageError(f"--threads must be >= 1, got {args.threads}")
    for option, value, low_open in (
        ("--lr", args.lr, True),
        ("--weight-decay", args.weight_decay, False),
        ("--aux-weight", args.aux_weight, False),
    ):
        if not math.isfinite(value) or value < 0 or (low_open and value == 0):
            raise UsageError(f"{option} must be a finite number {'> 0' if low_open else '>= 0'}, got {value}")
    output_file(args.out, (".pt",))


def _train(data, out, args) -> dict:
    from agents.distill.train import train

    return train(data, out, dataclass_from_args(NetTrainSettings, args))


def run_dataset(args) -> int:
    _dataset(
        args.out,
        args.states,
        args.closed_loop_fraction,
        dataclass_from_args(LabellingSettings, args),
        "dataset",
    )
    return 0


def run_dagger(args) -> int:
    labelling = dataclass_from_args(LabellingSettings, args)
    _dagger(args.data, args.model, args.states, args.round, labelling, "dagger", args.driver)
    return 0


def run_train(args) -> int:
    _check_training(args)
    _train(args.data, args.out, args)
    return 0


def run_level_k(args) -> int:
    from agents.distill.train import train_level_k

    _check_training(args)
    train_level_k(args.data, args.out, dataclass_from_args(NetTrainSettings, args))
    return 0


def run_build(args) -> int:
    _check_training(args)
    out = Path(args.out)
    labelling = dataclass_from_args(LabellingSettings, args)  # its seed: the one --seed
    _dataset(args.data, args.states, args.closed_loop_fraction, labelling, "build")
    current = out if args.dagger_rounds == 0 else out.with_name(f"{out.stem}.round0{out.suffix}")
    print(f"training on the initial data set -> {current}")
    _train(args.data, current, args)
    for round_ in range(1, args.dagger_rounds + 1):
        _dagger(args.data, current, args.dagger_states, round_, labelling, "build")
        current = (
            out if round_ == args.dagger_rounds else out.with_name(f"{out.stem}.round{round_}{out.suffix}")
        )
        print(f"training on the data set with {round_} DAgger round(s) -> {current}")
        _train(args.data, current, args)
    return 0


def run_agreement(args) -> int:
    from agents.distill.agreement import agreement
    from agents.explicit import load_model
    from roundabout_env import RoundaboutConfig

    if args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    if args.level is not None:
        from agents.distill.agreement import level_agreement
        from agents.explicit.model_file import LEVEL_K_FORMAT

        if args.compare_exact:
            raise UsageError("--compare-exact compares the explicit controller; leave it out with --level")
        load_model(args.model, RoundaboutConfig(), kind=LEVEL_K_FORMAT)  # a bad file fails early
        summary = level_agreement(args.level, args.episodes, args.model, args.workers, args.first_seed)
        for line in summary.lines():
            print(line)
        return 0
    load_model(args.model, RoundaboutConfig())  # a bad file fails before the workers start
    summary = agreement(args.episodes, args.model, workers=args.workers, first_seed=args.first_seed)
    for line in summary.lines():
        print(line)
    if args.compare_exact:
        from agents.experiments.parallel import imap_ordered

        seeds = list(range(args.first_seed, args.first_seed + args.episodes))
        outcomes = {}
        for outcome in imap_ordered(
            _exact_outcome, seeds, workers=args.workers, description="exact adaptive"
        ):
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
        print(
            "closed-loop success of the exact adaptive controller on the same encounters: "
            f"{100 * outcomes.get('success', 0) / args.episodes:.1f} %  outcomes "
            f"{dict(sorted(outcomes.items()))}"
        )
    return 0


def _exact_outcome(seed: int) -> str:
    import roundabout_env
    from agents.experiments.runner import run_episode
    from agents.registry import make_policy

    env = roundabout_env.parallel_env()
    return run_episode(
        env, {"car_0": make_policy("adaptive"), "car_1": make_policy("mixed")}, seed=seed
    ).outcome

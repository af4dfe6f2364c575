"""``roundabout train-rl``: train a stable-baselines3 PPO or DQN agent as car_0 of an encounter, or
as the ego of the traffic view (``--env traffic``)."""

from __future__ import annotations

import shlex
import sys

from agents.dataclass_options import add_dataclass_arguments, dataclass_from_args
from agents.help_format import DefaultsHelpFormatter
from agents.rl.settings import TrainSettings


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "train-rl",
        help="train a stable-baselines3 PPO/DQN agent against a policy",
        description="Train a stable-baselines3 agent as car_0 of roundabout_env/Roundabout-v0 against an "
        "opponent policy, on the batched vector env by default (all --n-envs copies stepped together, the "
        "opponent deciding for all of them in one compiled call on --threads threads; --vec-env subproc for "
        "SB3 worker processes), one torch thread, a progress bar, checkpoints and an evaluation callback "
        "that logs the success rate. Writes OUT/model.zip (load it with agents.make_policy('sb3', "
        "path=...)), OUT/best_model.zip, OUT/checkpoints/, OUT/eval.csv and OUT/train.json. Trains on a "
        "shaped reward (agents.rl.training_env.TrainingReward). By default the network is first "
        "warm-started by imitating the level-1 driver with DAgger rounds (--demo-episodes 0 for pure RL, "
        "which in a few minutes only learns to stop). --env traffic trains the ego of "
        "roundabout_env/RoundaboutTraffic-v0 instead, among cars of --traffic-mix arriving at --traffic-flow "
        "veh/h per arm (five-minute runs, the ego the first car to arrive after 30 s), by pure RL on SB3's "
        "vector envs: pass --vec-env dummy or subproc and --demo-episodes 0 (--opponent and the warm-start "
        "flags are the encounter's). Needs the 'rl' extra.",
        formatter_class=DefaultsHelpFormatter,
    )
    add_dataclass_arguments(parser, TrainSettings)
    parser.add_argument("--out", default="runs/rl", help="output directory")
    parser.set_defaults(func=run)


def run(args) -> int:
    from agents.errors import user_input
    from agents.outputs import folder_lock, output_folder
    from agents.rl.model_file import import_sb3

    import_sb3()  # the install hint, before the training modules import it
    from agents.rl.training import train

    settings = dataclass_from_args(TrainSettings, args)
    with user_input():  # every setting and the output folder checked before the envs are built
        settings.validate()
        out = output_folder(args.out)
    command = (
        "roundabout " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        if sys.argv and sys.argv[0].endswith("roundabout")
        else None
    )
    with folder_lock(out):
        summary = train(settings, out, command=command)
    if summary["warm_start"]:
        warm = summary["warm_start"]
        print(
            f"warm start: {len(warm['rounds'])} round(s) of {warm['episodes_per_round']} "
            f"{warm['teacher']}-labelled episodes in "
            f"{warm['seconds']:.0f} s (teacher success {warm['teacher_success_rate']:.0%})"
        )
    print(
        f"trained {args.algo} for {summary['timesteps_done']} steps in {summary['train_seconds']:.1f} s "
        f"({summary['steps_per_second']:.0f} env steps/s, {args.n_envs} env(s), {args.vec_env})"
    )
    if summary["last_eval"]:
        best = max(summary["evaluations"], key=lambda e: e["success_rate"])
        print(
            f"last evaluation: success rate {summary['last_eval']['success_rate']:.0%}; best "
            f"{best['success_rate']:.0%} at {best['timesteps']} steps"
        )
    print(f"wrote {args.out}/model.zip, best_model.zip, eval.csv, train.json")
    return 0

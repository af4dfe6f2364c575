"""``roundabout train-rl``: train a stable-baselines3 PPO or DQN agent as car_0."""

from __future__ import annotations

import argparse
import shlex
import sys

from agents.cli import DefaultsHelpFormatter

ALGOS = ("ppo", "dqn")  # as agents.rl.ALGOS, repeated so that --help does not import torch
OPPONENTS = ("mixed", "level0", "level1", "level2", "adaptive", "random")
VEC_ENVS = ("batched", "subproc", "dummy")  # as agents.rl.settings.VEC_ENVS


def _layers(text: str) -> tuple[int, ...]:
    try:
        layers = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--net-arch must be comma-separated layer sizes such as 64,64, got {text!r}"
        ) from None
    if not layers or min(layers) < 1:
        raise argparse.ArgumentTypeError(f"--net-arch layer sizes must be >= 1, got {text!r}")
    return layers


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
        "shaped reward (agents.rl.TrainingReward). By default the network is first warm-started by "
        "imitating the level-1 driver with DAgger rounds (--demo-episodes 0 for pure RL, which in a few "
        "minutes only learns to stop). Needs the 'rl' extra.",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument("--algo", choices=ALGOS, default="ppo", help="stable-baselines3 algorithm")
    parser.add_argument("--timesteps", type=int, default=100_000, help="environment steps to train for")
    parser.add_argument("--opponent", choices=OPPONENTS, default="mixed", help="policy driving car_1")
    parser.add_argument("--seed", type=int, default=0, help="seed of the algorithm and of the training envs")
    parser.add_argument("--out", default="runs/rl", help="output directory")
    parser.add_argument(
        "--n-envs",
        type=int,
        default=64,
        help="parallel envs: copies of the batched vector env, or worker processes (subproc)",
    )
    parser.add_argument(
        "--vec-env",
        choices=VEC_ENVS,
        default="batched",
        help="batched: all copies in one process, stepped together (roundabout_env.vector_env) with a "
        "batched opponent; subproc: SB3 SubprocVecEnv workers; dummy: SB3 DummyVecEnv",
    )
    parser.add_argument(
        "--threads", type=int, default=2, help="numba threads of the batched opponent (--vec-env batched)"
    )
    parser.add_argument(
        "--eval-freq", type=int, default=10_000, help="evaluate every this many steps (0: never)"
    )
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=20,
        help="episodes per evaluation: the same encounters at "
        "every evaluation, derived from --seed and apart from the training ones",
    )
    parser.add_argument(
        "--checkpoint-freq",
        type=int,
        default=50_000,
        help="save a checkpoint every this many steps (0: never)",
    )
    parser.add_argument("--learning-rate", type=float, default=1e-4, help="optimiser learning rate")
    parser.add_argument("--gamma", type=float, default=0.99, help="discount factor")
    parser.add_argument(
        "--net-arch", type=_layers, default=(256, 256), help="hidden layer sizes, e.g. 256,256"
    )
    parser.add_argument(
        "--objective-bonus",
        type=float,
        default=500.0,
        help="training reward: bonus for reaching the objective (paper units)",
    )
    parser.add_argument(
        "--failure-penalty",
        type=float,
        default=1000.0,
        help="training reward: penalty when car_0 ends without reaching its objective (paper units)",
    )
    parser.add_argument(
        "--reward-scale", type=float, default=0.01, help="training reward: scale applied to the shaped reward"
    )
    parser.add_argument(
        "--paper-reward",
        action="store_true",
        help="train on the paper's reward R = wᵀΦ (times --reward-scale, plus the bonus) instead of the "
        "progress form",
    )
    parser.add_argument(
        "--demo-episodes",
        type=int,
        default=100,
        help="warm start: episodes of --teacher driving car_0 per round (0: no warm start, pure RL)",
    )
    parser.add_argument(
        "--teacher", choices=OPPONENTS, default="level1", help="warm start: the demonstrating policy"
    )
    parser.add_argument(
        "--demo-epochs",
        type=int,
        default=30,
        help="warm start: passes over the demonstrations (behaviour cloning for PPO, DQfD-style for DQN)",
    )
    parser.add_argument(
        "--dagger-rounds",
        type=int,
        default=3,
        help="warm start: rounds in which the network drives and the teacher labels the states it visits",
    )
    parser.add_argument(
        "--no-progress-bar", action="store_true", help="no progress bar (evaluations are printed)"
    )
    parser.set_defaults(func=run)


def run(args) -> int:
    from agents.errors import user_input
    from agents.outputs import folder_lock, output_folder
    from agents.rl.settings import TrainSettings
    from agents.rl.training import train

    settings = TrainSettings(
        algo=args.algo,
        timesteps=args.timesteps,
        opponent=args.opponent,
        seed=args.seed,
        n_envs=args.n_envs,
        vec_env=args.vec_env,
        threads=args.threads,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq,
        learning_rate=args.learning_rate,
        gamma=args.gamma,
        net_arch=tuple(args.net_arch),
        objective_bonus=args.objective_bonus,
        failure_penalty=args.failure_penalty,
        reward_scale=args.reward_scale,
        progress_reward=not args.paper_reward,
        demo_episodes=args.demo_episodes,
        teacher=args.teacher,
        demo_epochs=args.demo_epochs,
        dagger_rounds=args.dagger_rounds,
        progress_bar=not args.no_progress_bar,
    )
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

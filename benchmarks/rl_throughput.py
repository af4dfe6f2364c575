"""Measure RL training throughput: environment steps per second during PPO (or DQN) training.

    python benchmarks/rl_throughput.py                        # PPO, 8192 steps, 1 and 2 envs, vs mixed
    python benchmarks/rl_throughput.py --algo dqn --steps 8192 --n-envs 1,2 --opponent level1
    python benchmarks/rl_throughput.py --vec-env batched --n-envs 64,256 --threads 2   # the vector env
    python benchmarks/rl_throughput.py --vec-env batched --n-envs 64 --init shipped   # a trained car_0

For each env count, a fresh agent (the settings of ``roundabout train-rl``: the training reward
wrapper, the roundabout input layer, torch held to one thread per process) learns ``--steps``
steps with no evaluation, checkpoint or progress-bar callback; the figure is steps / wall time of
``learn()``, so it includes the policy updates and, for n_envs > 1, the SubprocVecEnv traffic,
but not the start of the worker processes. ``--vec-env batched`` trains on the vector env instead
(``train-rl``'s default: all copies in one process, the batched opponent on ``--threads`` numba
threads). The opponent's tree search is most of the cost, and it depends on how car_0 drives:
``--init`` starts the agent from the weights of a saved model of the same algorithm (``shipped``:
the shipped one; or a path, e.g. a run's ``warm_start.zip``), as ``train-rl``'s warm start does,
instead of a fresh network that drives at random.
Prints a markdown table. Expect noise from other work on the machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import time


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--algo", choices=("ppo", "dqn"), default="ppo", help="algorithm")
    parser.add_argument("--steps", type=int, default=8192, help="timed training steps per env count")
    parser.add_argument("--n-envs", default="1,2", help="comma-separated env counts to measure")
    parser.add_argument("--opponent", default="mixed", help="policy driving car_1")
    parser.add_argument("--seed", type=int, default=0, help="seed of the agent and the envs")
    parser.add_argument(
        "--vec-env", choices=("subproc", "batched"), default="subproc", help="SB3 workers or the vector env"
    )
    parser.add_argument("--threads", type=int, default=2, help="numba threads of the batched opponent")
    parser.add_argument(
        "--init",
        default=None,
        help="start from a saved model's weights: 'shipped' or a path (default: fresh)",
    )
    args = parser.parse_args()
    if args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    return args


def measure(
    algo: str, steps: int, n_envs: int, opponent: str, seed: int, vec_env: str, threads: int, init: str | None
) -> float:
    import stable_baselines3
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    from agents.rl.settings import TrainSettings
    from agents.rl.training import algo_kwargs
    from agents.rl.training_env import make_training_env
    from agents.rl.vec_env import make_batched_training_env
    from agents.torch_threads import set_torch_threads

    set_torch_threads(1)
    settings = TrainSettings(algo=algo, timesteps=steps, opponent=opponent, seed=seed, n_envs=n_envs)
    if vec_env == "batched":
        env = VecMonitor(make_batched_training_env(n_envs, opponent, threads))
        env.seed(seed)
    else:
        env = make_vec_env(
            make_training_env,
            n_envs=n_envs,
            seed=seed,
            vec_env_cls=SubprocVecEnv if n_envs > 1 else DummyVecEnv,
            env_kwargs={"opponent": opponent},
        )
    try:
        algo_class = {"ppo": stable_baselines3.PPO, "dqn": stable_baselines3.DQN}[algo]
        model = algo_class("MlpPolicy", env, **algo_kwargs(settings))
        if init is not None:
            from agents.rl.model_file import load_model, shipped_model_path

            saved = load_model(shipped_model_path(algo) if init == "shipped" else init, algo=algo)
            model.set_parameters(saved.get_parameters())
        env.reset()  # workers up and compiled functions loaded before the clock starts
        start = time.perf_counter()
        model.learn(total_timesteps=steps)
        elapsed = time.perf_counter() - start
        return model.num_timesteps / elapsed
    finally:
        env.close()


def main() -> None:
    args = parse_args()
    counts = [int(n) for n in args.n_envs.split(",")]
    print(
        f"{args.algo.upper()} training vs {args.opponent}, {args.steps} steps per run; "
        f"{platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, torch threads 1 per process, {args.vec_env}"
        + (f" ({args.threads} opponent threads)" if args.vec_env == "batched" else "")
        + (f"; from the weights of {args.init}" if args.init else "; from scratch")
        + "\n"
    )
    print("| n_envs | env steps/s |")
    print("|---|---|")
    for n_envs in counts:
        rate = measure(
            args.algo, args.steps, n_envs, args.opponent, args.seed, args.vec_env, args.threads, args.init
        )
        print(f"| {n_envs} | {rate:.0f} |", flush=True)


if __name__ == "__main__":
    main()

"""Env steps per second of the vector env (roundabout_env/vector_env.py) beside the single
Gymnasium view, car_0 taking uniformly random actions.

    python benchmarks/vector_env.py                          # random and level1 opponents, B = 256
    python benchmarks/vector_env.py --opponents level1 --num-envs 64,256 --threads 1,2 --repeats 5

For each opponent, the single view (``gymnasium.make``, one env, for about ``--seconds``) and
the vector env (B copies, the batched opponent on ``--threads`` threads, for ``--batch-steps``
steps from ``reset(seed=0)``) are stepped alternately ``--repeats`` times; each figure is the
median over the repeats of (copies × steps) / wall time, resets included (autoresets for the
vector env, ``env.reset()`` for the single one). The compile time of the first call is not
timed. Expect noise from other work on the machine.

The vector env runs a fixed number of steps, not a fixed time, so that every thread count does
the same work: the searches' cost changes along an encounter, and a faster run of fixed time
reaches later, costlier steps (timed runs of 3 s put two threads at 1.2× one; the same 12 steps,
at 1.7×).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import gymnasium as gym
import numpy as np

import roundabout_env
from agents.registry import make_driver
from roundabout_env.vector_env import RoundaboutVectorEnv


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--opponents", default="random,level1", help="comma-separated opponents")
    parser.add_argument("--num-envs", default="256", help="comma-separated copy counts B")
    parser.add_argument("--threads", default="1", help="comma-separated numba thread counts")
    parser.add_argument("--seconds", type=float, default=3.0, help="about this long per timed run")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per figure (median)")
    parser.add_argument(
        "--batch-steps",
        type=int,
        default=12,
        help="vector env steps per timed run (the same work at any thread count)",
    )
    args = parser.parse_args()
    if args.seconds <= 0 or args.repeats < 1 or args.batch_steps < 1:
        parser.error("--seconds must be > 0, --repeats >= 1 and --batch-steps >= 1")
    return args


def time_single(opponent: str, seconds: float) -> float:
    env = gym.make(roundabout_env.ENV_ID, opponent=opponent)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    env.step(0)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, terminated, truncated, _ = env.step(int(rng.integers(6)))
        steps += 1
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def time_vector(opponent: str, num_envs: int, threads: int, batch_steps: int) -> float:
    env = RoundaboutVectorEnv(num_envs=num_envs, opponent=make_driver(opponent, threads=threads))
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    env.step(np.zeros(num_envs, dtype=np.int64))  # compiled functions loaded
    start = time.perf_counter()
    for _ in range(batch_steps):
        env.step(rng.integers(0, 6, size=num_envs))
    return batch_steps * num_envs / (time.perf_counter() - start)


def main() -> None:
    args = parse_args()
    print(
        f"car_0 random; {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"medians of {args.repeats} runs of ~{args.seconds:g} s\n"
    )
    print("| opponent | env | B | threads | env steps/s |")
    print("|---|---|---:|---:|---:|")
    for opponent in args.opponents.split(","):
        for num_envs in (int(n) for n in args.num_envs.split(",")):
            for threads in (int(t) for t in args.threads.split(",")):
                single, vector = [], []
                for _ in range(args.repeats):
                    single.append(time_single(opponent, args.seconds))
                    vector.append(time_vector(opponent, num_envs, threads, args.batch_steps))
                print(f"| {opponent} | single (gymnasium.make) | 1 | 1 | {statistics.median(single):,.0f} |")
                print(
                    f"| {opponent} | vector | {num_envs} | {threads} | {statistics.median(vector):,.0f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()

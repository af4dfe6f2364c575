"""Measure the environment's speed: steps per second, render frame time and reset time.

    python benchmarks/env_step.py                     # defaults: --steps 20000 --seed 0 --cars 2,4,8
    python benchmarks/env_step.py --steps 50000 --frames 500 --resets 500 --cars 2
    python benchmarks/env_step.py --steps 2000 --frames 50 --resets 1000 --reset-passes 5   # resets

Prints a markdown table:

* parallel env: ``RoundaboutParallelEnv.step`` per second, every car random, no rendering, for
  each number of cars in ``--cars`` (``config={"n_cars": N}``; N = 2 is the paper's game);
* Gymnasium view: ``gymnasium.make("roundabout_env/Roundabout-v0", opponent="random")`` steps
  per second (with Gymnasium's default wrappers, and the opponent policy's ``act`` included);
* render: median and 90th percentile of ``render()`` in "rgb_array" mode at 600×600 [ms], and the
  first call, which also draws the static road;
* reset: median ``reset(seed=...)`` time of the parallel env [ms] and its quartiles, for each
  N: ``--reset-passes`` passes over seeds seed .. seed + ``--resets`` − 1, after ``--warmup``
  untimed resets of other seeds (they compute the meeting points the sampler needs once per
  config, milliseconds each, and load the compiled functions); over every timed reset, and over
  each seed's fastest pass (a reset is the same work every pass, so its fastest is the one least
  disturbed by other work on the machine).

The Gymnasium view and the render figures are for the default two cars.

Only the timed calls are counted (the random actions are drawn beforehand, resets between
episodes are not in the step figures). Everything runs in this one process, after a warm-up that
loads the compiled (numba) functions; the process is not pinned to a core (there is no portable
way to do that from Python), so expect some noise from other work on the machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # rgb_array needs no display; never open one
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import roundabout_env  # noqa: E402


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument(
        "--steps", type=int, default=20000, help="timed steps for each of the two step-rate figures"
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the first episode (later episodes use seed+1, seed+2, ...) and of the random actions",
    )
    parser.add_argument(
        "--cars", default="2,4,8", help="comma-separated numbers of cars (1..8) for the parallel-env figures"
    )
    parser.add_argument("--frames", type=int, default=300, help="timed render() calls")
    parser.add_argument("--resets", type=int, default=200, help="seeds of the timed reset() calls")
    parser.add_argument("--reset-passes", type=int, default=3, help="timed passes over those seeds")
    parser.add_argument(
        "--warmup",
        type=int,
        default=200,
        help="untimed steps (parallel with rendering, and Gymnasium) run once first, to load the "
        "compiled functions, and untimed resets before each N's timed ones",
    )
    args = parser.parse_args()
    for name in ("steps", "frames", "resets", "reset_passes"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.warmup < 0:
        parser.error(f"--warmup must be >= 0, got {args.warmup}")
    try:
        args.cars = [int(n) for n in args.cars.split(",")]
    except ValueError:
        parser.error(f"--cars must be comma-separated integers, got {args.cars!r}")
    if not args.cars or any(not 1 <= n <= 8 for n in args.cars):
        parser.error(f"--cars must be numbers of cars in 1..8, got {args.cars}")
    return args


def parallel_steps(steps: int, seed: int, render: bool = False, n_cars: int = 2) -> tuple[float, list[float]]:
    """Run ``steps`` parallel steps of ``n_cars`` cars with random actions, resetting as episodes end.

    Returns (total seconds spent in step(), per-call render() seconds if ``render``)."""
    env = roundabout_env.parallel_env(render_mode="rgb_array" if render else None, config={"n_cars": n_cars})
    index = {agent: k for k, agent in enumerate(env.possible_agents)}
    actions = np.random.default_rng(seed).integers(env.config.n_actions, size=(steps, n_cars))
    episode = 0
    env.reset(seed=seed)
    step_time, render_times = 0.0, []
    for k in range(steps):
        if not env.agents:
            episode += 1
            env.reset(seed=seed + episode)
        chosen = {agent: int(actions[k, index[agent]]) for agent in env.agents}
        start = time.perf_counter()
        env.step(chosen)
        step_time += time.perf_counter() - start
        if render:
            start = time.perf_counter()
            env.render()
            render_times.append(time.perf_counter() - start)
    env.close()
    return step_time, render_times


def gym_steps(steps: int, seed: int) -> float:
    """Seconds spent in ``step()`` of the Gymnasium view over ``steps`` random ego actions."""
    env = gym.make(roundabout_env.ENV_ID, opponent="random")
    actions = np.random.default_rng(seed).integers(env.action_space.n, size=steps)
    episode = 0
    env.reset(seed=seed)
    total = 0.0
    for k in range(steps):
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(int(actions[k]))
        total += time.perf_counter() - start
        if terminated or truncated:
            episode += 1
            env.reset(seed=seed + episode)
    env.close()
    return total


def first_render(seed: int) -> float:
    """Seconds of the first render() of a fresh env: it builds the renderer and draws the road."""
    env = roundabout_env.parallel_env(render_mode="rgb_array")
    env.reset(seed=seed)
    start = time.perf_counter()
    env.render()
    elapsed = time.perf_counter() - start
    env.close()
    return elapsed


def reset_times(resets: int, seed: int, n_cars: int = 2, warmup: int = 0, passes: int = 1) -> np.ndarray:
    """Seconds of the timed ``reset(seed=seed + k)`` calls of the parallel env of ``n_cars``
    cars, float64 (passes, resets): ``passes`` passes over k = 0 .. resets − 1, after ``warmup``
    untimed resets of seeds 10⁹, 10⁹ + 1, ..."""
    env = roundabout_env.parallel_env(config={"n_cars": n_cars})
    for k in range(warmup):
        env.reset(seed=10**9 + k)
    times = np.empty((passes, resets))
    for row in times:
        for k in range(resets):
            start = time.perf_counter()
            env.reset(seed=seed + k)
            row[k] = time.perf_counter() - start
    return times


def main() -> None:
    args = parse_args()
    if args.warmup:
        parallel_steps(args.warmup, args.seed, render=True)
        gym_steps(args.warmup, args.seed)

    step_seconds = {n: parallel_steps(args.steps, args.seed, n_cars=n)[0] for n in args.cars}
    gym_seconds = gym_steps(args.steps, args.seed)
    first_frame = first_render(args.seed)
    _, frames = parallel_steps(args.frames, args.seed, render=True)
    frames_ms = np.array(frames) * 1e3
    passes = args.reset_passes
    resets_ms = {n: reset_times(args.resets, args.seed, n, args.warmup, passes) * 1e3 for n in args.cars}

    print(
        f"roundabout-env {roundabout_env.__version__}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, {platform.machine()}; single process, not pinned to a core; "
        f"seed {args.seed}"
    )
    print()
    print("| measure | value | calls |")
    print("|---|---:|---:|")
    for n in args.cars:
        what = "both cars" if n == 2 else f"N = {n} cars, all"
        rate = args.steps / step_seconds[n]
        print(f"| parallel env steps/s ({what} random, no render) | {rate:,.0f} | {args.steps} |")
    print(f'| Gymnasium view steps/s (opponent="random") | {args.steps / gym_seconds:,.0f} | {args.steps} |')
    print(f"| render() rgb_array 600×600, median [ms] | {np.median(frames_ms):.3f} | {len(frames_ms)} |")
    print(f"| render() rgb_array 600×600, p90 [ms] | {np.percentile(frames_ms, 90):.3f} | {len(frames_ms)} |")
    print(f"| first render() incl. drawing the road [ms] | {first_frame * 1e3:.1f} | 1 |")
    for n in args.cars:
        what = "" if n == 2 else f", N = {n}"
        for times, which, calls in (
            (resets_ms[n], "", resets_ms[n].size),
            (resets_ms[n].min(axis=0), f", each seed's fastest of {args.reset_passes}", args.resets),
        ):
            low, median, high = np.percentile(times, [25, 50, 75])
            print(
                f"| reset(seed=...) median{what}{which} [ms] (quartiles) | {median:.3f} "
                f"({low:.3f}–{high:.3f}) | {calls} |"
            )


if __name__ == "__main__":
    main()

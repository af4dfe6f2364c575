"""Where the time of a torchrl rollout of the raw env goes: our env's step and reset against
torchrl's ``PettingZooWrapper`` and tensordict around them, by cProfile.

    python benchmarks/torchrl_overhead.py --cars 2 --steps 5000
    python benchmarks/torchrl_overhead.py --cars 4 --steps 5000

The env is ``roundabout_env.parallel_env(reward="training")`` wrapped as the README shows
(``use_mask=True, done_on_any=False, return_state=True``); ``env.rollout`` takes ``--steps``
steps with random actions (torchrl's own, from the action spec) and resets whenever an encounter
ends (``break_when_any_done=False``), twice: once without a profiler, with our env's ``step`` and
``reset`` timed on the env object the wrapper calls (everything our env does, its observations,
infos and ``state()`` included), and once under cProfile (cumulative times of the same two
methods). The rest is the wrapper, tensordict and the random actions. cProfile adds a cost per
Python call, more to the wrapper's many small calls than to our compiled step, so its shares put
more on the wrapper than the timed run does. The steps/s depend on the machine's load.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--cars", type=int, default=2, help="cars per encounter")
    parser.add_argument("--steps", type=int, default=5000, help="env steps of the rollout")
    parser.add_argument("--seed", type=int, default=0, help="seed of the env and torch")
    parser.add_argument("--top", type=int, default=0, help="also print the N costliest functions")
    args = parser.parse_args()
    if args.steps < 1 or not 2 <= args.cars <= 8:
        parser.error("--steps must be >= 1 and --cars 2 to 8")

    import torch
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    import roundabout_env
    from agents.torch_threads import import_torch

    import_torch()
    torch.manual_seed(args.seed)
    raw = roundabout_env.parallel_env(reward="training", config={"n_cars": args.cars})
    env = PettingZooWrapper(raw, use_mask=True, done_on_any=False, return_state=True, seed=args.seed)
    env.rollout(50, break_when_any_done=False)  # compiled code and caches warm

    # 1. without the profiler: the wall time of the rollout, and of our step and reset inside it
    # (timed on the env object the wrapper calls)
    spent = {"step": 0.0, "reset": 0.0}

    def timed(name):
        method = getattr(raw, name)

        def call(*args, **kwargs):
            start = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - start

        return call

    raw.step, raw.reset = timed("step"), timed("reset")
    start = time.perf_counter()
    env.rollout(args.steps, break_when_any_done=False)
    wall = time.perf_counter() - start
    del raw.step, raw.reset  # the class's methods again

    # 2. under cProfile: where the rest goes
    profile = cProfile.Profile()
    profile.enable()
    data = env.rollout(args.steps, break_when_any_done=False)
    profile.disable()
    stats = pstats.Stats(profile)
    ours = {"step": 0.0, "reset": 0.0}
    for (filename, _, name), (_, _, _, cumulative, _) in stats.stats.items():
        if filename.endswith("roundabout_env/env.py") and name in ours:
            ours[name] += cumulative
    profiled = stats.total_tt
    episodes = int(data["next", "done"].sum())
    print(f"torchrl rollout, {args.cars} cars, {args.steps} env steps ({episodes} encounters ended)")
    print()
    print("| part | timed, s | share | cProfile, s | share |")
    print("|---|---:|---:|---:|---:|")
    rows = (
        ("RoundaboutParallelEnv.step", spent["step"], ours["step"]),
        ("RoundaboutParallelEnv.reset", spent["reset"], ours["reset"]),
        (
            "torchrl wrapper, tensordict, random actions",
            wall - spent["step"] - spent["reset"],
            profiled - ours["step"] - ours["reset"],
        ),
        ("whole rollout", wall, profiled),
    )
    for label, seconds, under_profile in rows:
        print(
            f"| {label} | {seconds:.2f} | {seconds / wall:.1%} | {under_profile:.2f} | "
            f"{under_profile / profiled:.1%} |"
        )
    print()
    print(f"{args.steps / wall:.0f} env steps/s without the profiler, {args.steps / profiled:.0f} under it")
    if args.top:
        stats.sort_stats("tottime").print_stats(args.top)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

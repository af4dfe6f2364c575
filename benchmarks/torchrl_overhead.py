"""Where the time of a torchrl rollout of the raw env goes: our env's step and reset against
torchrl's ``PettingZooWrapper`` and tensordict around them, by cProfile.

    python benchmarks/torchrl_overhead.py --cars 2 --steps 5000
    python benchmarks/torchrl_overhead.py --cars 4 --steps 5000

The env is ``roundabout_env.parallel_env(reward="training")`` wrapped as the README shows
(``use_mask=True, done_on_any=False, return_state=True``); ``env.rollout`` takes ``--steps``
steps with random actions (torchrl's own, from the action spec) and resets whenever an encounter
ends (``break_when_any_done=False``), timed and profiled as ``benchmarks/rollout_overhead.py``
says. The rest is the wrapper, tensordict and the random actions. The steps/s depend on the
machine's load.
"""

from __future__ import annotations

import argparse

from rollout_overhead import print_table, profiled_rollout, timed_rollout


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

    def rollout():
        return env.rollout(args.steps, break_when_any_done=False)

    wall, spent, _ = timed_rollout(raw, rollout)
    profiled, ours, stats, data = profiled_rollout(rollout)
    episodes = int(data["next", "done"].sum())
    print(f"torchrl rollout, {args.cars} cars, {args.steps} env steps ({episodes} encounters ended)")
    print()
    print_table("torchrl wrapper, tensordict, random actions", args.steps, wall, spent, profiled, ours)
    if args.top:
        stats.sort_stats("tottime").print_stats(args.top)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

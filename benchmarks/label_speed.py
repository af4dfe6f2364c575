"""Records per second of the exact labeller (agents.distill.labels.RecordBuffer), with and without
the values per first action, on one and on two threads, on the same random and closed-loop states.

    python benchmarks/label_speed.py                  # 400 random + the states of 4 encounters
    python benchmarks/label_speed.py --states 1000 --threads 1,2

A state gives one record per car that decides in it (random states: one; closed-loop states of
two cars on the road: two); the figure is records per second of wall time, so with two threads it
is for both cores. Against the labeller before the batched one (the same random states, with
values): ``python benchmarks/side_by_side.py --base OLD --work labels:random --steps 200``.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--states", type=int, default=400, help="random states")
    parser.add_argument("--episodes", type=int, default=4, help="closed-loop encounters (adaptive vs mixed)")
    parser.add_argument("--threads", default="1,2", help="thread counts, comma separated")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    import numpy as np

    import roundabout_env
    from agents.distill.labels import RecordBuffer, random_state, visit_states
    from agents.registry import make_policy
    from roundabout_env import RoundaboutConfig
    from roundabout_env.model import shared_model

    model = shared_model(RoundaboutConfig())
    rng = np.random.default_rng(args.seed)
    sources = {"random": [random_state(model, rng) for _ in range(args.states)], "closed-loop": []}
    # the ego of a random record as random_records draws it; both cars of a closed-loop state
    ego_lists = {
        "random": [[0] if not state[3][1] else [1] for state in sources["random"]],
        "closed-loop": [],
    }
    records = {"random": args.states, "closed-loop": 0}
    env = roundabout_env.parallel_env()
    for episode in range(args.episodes):
        policies = {"car_0": make_policy("adaptive"), "car_1": make_policy("mixed")}
        for poses, arms, index, active, egos in visit_states(env, policies, 10**6 + args.seed + episode):
            sources["closed-loop"].append((poses, arms, index, active))
            ego_lists["closed-loop"].append(egos)
            records["closed-loop"] += len(egos)
    threads = [int(t) for t in args.threads.split(",")]
    print(
        f"states: {args.states} random, {len(sources['closed-loop'])} closed-loop "
        f"({records['closed-loop']} records)"
    )
    print("| source | values | threads | records/s | ms per record (per thread) |")
    print("|---|---|---:|---:|---:|")
    for name, states in sources.items():
        for with_values in (True, False):
            for count in threads:
                buffer = RecordBuffer(model, threads=count, with_values=with_values)
                for state, egos in zip(states[:4], ego_lists[name][:4]):  # compile, warm the trees
                    buffer.add_state(*state, egos=egos)
                buffer.arrays()
                buffer = RecordBuffer(model, threads=count, with_values=with_values)
                for state, egos in zip(states, ego_lists[name]):
                    buffer.add_state(*state, egos=egos)
                begin = time.perf_counter()
                buffer.arrays()
                seconds = time.perf_counter() - begin
                rate = records[name] / seconds
                print(
                    f"| {name} | {'yes' if with_values else 'no'} | {count} | {rate:,.0f} | "
                    f"{1000 * count / rate:.2f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()

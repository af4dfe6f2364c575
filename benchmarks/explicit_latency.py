"""Decision time of the explicit (NN) controller beside the exact adaptive controller.

    python benchmarks/explicit_latency.py                      # defaults: --episodes 20
    python benchmarks/explicit_latency.py --episodes 50 --model agents/models/explicit.pt

What is timed: ``policy.act(observation, info)`` of car_0, batch 1, one state at a time, with
``time.perf_counter`` around the call, in the seeded random encounters 0..N-1 against the mixed
level-k opponent, the decisions exactly as ``agents.run_episode`` makes them. For the explicit
controller that is the input checks, the feature vector, the belief update (NN_C when the previous
state was critical), NN_B and NN_A; for the exact one the tree searches (level-0/1/2 of both cars
and the best response). Both run in this process on CPU with ``torch.set_num_threads(1)``; the
process is pinned to one core with ``os.sched_setaffinity`` where the OS has it.

Also printed: the forward pass of one net alone, batch 1, in the controller's numpy path and in
torch (``torch.inference_mode``), to show why the controller does not call torch per decision.
Prints a markdown table (median and 90th percentile, ms).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--episodes", type=int, default=20, help="encounters per controller (seeds 0..N-1)")
    parser.add_argument("--model", default=None, help="weights file (default: the shipped weights)")
    parser.add_argument("--forward-calls", type=int, default=5000, help="timed calls of the forward-pass-only figures")
    parser.add_argument("--no-pin", action="store_true", help="do not pin the process to one core")
    return parser.parse_args()


def decision_times(policy_factory, episodes: int) -> np.ndarray:
    import roundabout_env
    from agents import make_policy, run_episode

    env = roundabout_env.parallel_env()
    times = []
    run_episode(env, {"car_0": policy_factory(), "car_1": make_policy("mixed")}, seed=10**6)  # warm-up: compiled code, caches
    for seed in range(episodes):
        result = run_episode(env, {"car_0": policy_factory(), "car_1": make_policy("mixed")}, seed=seed)
        times.extend(result.decision_times["car_0"])
    return np.array(times) * 1e3


def forward_times(model_path, calls: int) -> dict:
    import torch

    from agents.explicit import load_model
    from agents.explicit.nets import EXTRA_SIZE, N_CLASSES, build_torch_net

    model = load_model(model_path)
    rng = np.random.default_rng(0)
    x = rng.normal(size=model.mean.shape).astype(np.float32)
    out = {}
    entry = model.payload["nets"]["A"]
    net = build_torch_net("A", entry["arch"], entry["hyper"], aux=True)
    net.load_state_dict(entry["state_dict"])
    net.eval()
    state = torch.from_numpy(x)[None]
    extra = torch.zeros((1, EXTRA_SIZE["A"]))
    extra[0, 0] = 1.0
    with torch.inference_mode():
        for _ in range(200):
            net(state, extra)
        samples = []
        for _ in range(calls):
            start = time.perf_counter()
            net(state, extra)[0, : N_CLASSES["A"]].argmax()
            samples.append(time.perf_counter() - start)
    out["NN_A forward, torch (inference_mode)"] = np.array(samples) * 1e3
    samples = []
    for _ in range(200):
        model.action(x, 1)
    for _ in range(calls):
        start = time.perf_counter()
        model.action(x, 1)
        samples.append(time.perf_counter() - start)
    out["NN_A forward, numpy (the controller's path)"] = np.array(samples) * 1e3
    return out


def main() -> None:
    args = parse_args()
    pinned = False
    if not args.no_pin and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        pinned = True
    import torch

    torch.set_num_threads(1)
    from agents import make_policy
    from agents.explicit import load_model

    model = load_model(args.model)
    rows = {
        "explicit controller, act() (NN_B + NN_A, NN_C on updates)": decision_times(lambda: make_policy("explicit", path=args.model), args.episodes),
        "exact adaptive controller, act() (tree searches)": decision_times(lambda: make_policy("adaptive"), args.episodes),
    }
    rows.update(forward_times(args.model, args.forward_calls))
    print(f"weights: {model.path}")
    print(f"{platform.processor() or platform.machine()}, Python {platform.python_version()}, torch {torch.__version__}, "
          f"torch threads {torch.get_num_threads()}, {'pinned to one core' if pinned else 'not pinned'}, {args.episodes} encounters")
    print()
    print("| what | calls | median [ms] | p90 [ms] | mean [ms] |")
    print("|---|---|---|---|---|")
    for name, values in rows.items():
        print(f"| {name} | {len(values)} | {np.median(values):.4f} | {np.percentile(values, 90):.4f} | {values.mean():.4f} |")
    explicit, exact = (np.median(v) for v in list(rows.values())[:2])
    print()
    print(f"speed-up of the median decision: {exact / explicit:.0f}x (the paper's NN controller: 34.1 ms on a laptop GPU)")


if __name__ == "__main__":
    main()

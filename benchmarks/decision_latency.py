"""Milliseconds per decision of the exact level-k drivers and the adaptive controller, with the
branch-and-bound search (the default) and the exhaustive search (the reference) side by side.

States come from real encounters at each horizon (the adaptive controller against the mixed
opponent); every policy then decides on the same recorded states of car_0, one episode at a time
(so the adaptive controller's belief evolves as in play). The exhaustive search visits all
Σ 6^d nodes, so it is timed on the first states only (``--exhaustive-states``, fewer for n ≥ 7).
The process is pinned to one core where the OS allows (``--no-pin``: left on every core, as a
user's process is, numba's threads too).

    python benchmarks/decision_latency.py                      # n = 4 .. 8
    python benchmarks/decision_latency.py --horizons 6 --episodes 20
    python benchmarks/decision_latency.py --opponents-only     # the drivers that are not level-k
    python benchmarks/decision_latency.py --nets-only          # the explicit controller, PPO, DQN
    python benchmarks/decision_latency.py --nets-only --no-pin # the same on every core
    python benchmarks/decision_latency.py --cars 2,3,4,6        # adaptive among N cars, n = 7
    python benchmarks/decision_latency.py --horizons 7 --terminal-values none,lone_car
    python benchmarks/decision_latency.py --horizons 7 --terminal-values none,lone_car --cpu

With several ``--terminal-values`` (``RoundaboutConfig.terminal_value``) every form decides on the
same states (recorded with the first), one after the other in this run, and a last column gives
each median over the first form's.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import roundabout_env
from agents import make_policy, run_episode

POLICIES = ("level0", "level1", "level2", "adaptive")


class RecordingPolicy:
    """Drives like ``inner`` and keeps every (observation, info) it was asked about."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.seen: list[tuple[np.ndarray, dict]] = []

    def reset(self, agent, config, seed=None):
        self.inner.reset(agent, config, seed)

    def act(self, observation, info):
        self.seen.append((observation, info))
        return self.inner.act(observation, info)


def recorded_states(config, episodes: int, max_states: int) -> list[list[tuple[np.ndarray, dict]]]:
    """Per episode, the (observation, info) pairs car_0 saw in seeded encounters (the adaptive
    controller against ``config.n_cars`` − 1 mixed opponents), capped in total."""
    env = roundabout_env.parallel_env(config=config)
    episodes_states, count = [], 0
    for seed in range(episodes):
        recorder = RecordingPolicy(make_policy("adaptive"))
        opponents = {agent: make_policy("mixed") for agent in env.possible_agents[1:]}
        run_episode(env, {"car_0": recorder, **opponents}, seed=seed)
        episodes_states.append(recorder.seen[: max(0, max_states - count)])
        count += len(episodes_states[-1])
    return [states for states in episodes_states if states]


def capped(episodes_states, cap: int):
    """The first ``cap`` states, keeping the episode grouping."""
    out, count = [], 0
    for states in episodes_states:
        if count >= cap:
            break
        out.append(states[: cap - count])
        count += len(out[-1])
    return out


def time_policy(name: str, config, episodes_states, clock=time.perf_counter, **kwargs) -> np.ndarray:
    """Seconds per decision of a fresh policy over the recorded states (``clock``: wall time by
    default; ``time.process_time`` for the process's CPU time)."""
    times = []
    for states in episodes_states:
        policy = make_policy(name, **kwargs)
        policy.reset("car_0", config, seed=0)
        for observation, info in states:
            start = clock()
            policy.act(observation, info)
            times.append(clock() - start)
    return np.array(times)


def searches_per_decision(name: str, config, episodes_states) -> float:
    """Searches per decision of a fresh level-k or adaptive policy over the recorded states: the
    (car, level) sequences its compiled game computed (agents.drivers.game's memo of the one-copy
    slot), plus the adaptive controller's own best response."""
    from agents.drivers.game import slot_pools

    count, decisions = 0, 0
    for states in episodes_states:
        policy = make_policy(name)
        policy.reset("car_0", config, seed=0)
        for observation, info in states:
            policy.act(observation, info)
            count += int((slot_pools(config, 0).leaves[0] >= 0).sum()) + (name == "adaptive")
            decisions += 1
    return count / decisions


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--horizons", default="4,5,6,7,8", help="comma-separated horizons n")
    parser.add_argument("--episodes", type=int, default=10, help="encounters whose states are replayed")
    parser.add_argument("--max-states", type=int, default=600, help="cap on recorded states per horizon")
    parser.add_argument(
        "--exhaustive-states",
        type=int,
        default=150,
        help="states the exhaustive search is timed on at n <= 6 (n = 7: a fifth, n = 8: a fortieth)",
    )
    parser.add_argument(
        "--terminal-values",
        default="none",
        help="comma-separated terminal_value forms, timed on the same states (the first records them)",
    )
    parser.add_argument(
        "--opponents-only", action="store_true", help="only the table of the drivers that are not level-k"
    )
    parser.add_argument(
        "--nets-only",
        action="store_true",
        help="only the table of the explicit controller (with and without its safety check), PPO and DQN",
    )
    parser.add_argument(
        "--cpu",
        action="store_true",
        help="the main table in the process's CPU time (steadier than wall time on a shared core)",
    )
    parser.add_argument(
        "--cars",
        default=None,
        help="comma-separated N: only the table of the adaptive controller among N cars at the default n",
    )
    parser.add_argument(
        "--no-pin",
        action="store_true",
        help="leave the process on every core (numba's threads too) instead of pinning it to one",
    )
    args = parser.parse_args()
    if not args.no_pin and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
        print("pinned to one core")
    if args.opponents_only or args.nets_only:
        return
    if args.cars:
        cars_section([int(n) for n in args.cars.split(",")], args.episodes, args.max_states)
        return
    forms = args.terminal_values.split(",")
    for form in forms:
        roundabout_env.RoundaboutConfig(terminal_value=form)  # a bad name fails before any work
    columns = ["policy", "n", "terminal value", "search", "decisions", "median ms", "p90 ms", "max ms"]
    print("| " + " | ".join([*columns, "median / first form's"]) + " |")
    print("|---|---:|---|---|---:|---:|---:|---:|---:|")
    for horizon in [int(h) for h in args.horizons.split(",")]:
        states = recorded_states(
            roundabout_env.RoundaboutConfig(horizon=horizon, terminal_value=forms[0]),
            args.episodes,
            args.max_states,
        )
        exhaustive_cap = max(
            1,
            {7: args.exhaustive_states // 5, 8: args.exhaustive_states // 40}.get(
                horizon, args.exhaustive_states
            ),
        )
        for name in POLICIES:
            for search, subset in (("pruned", states), ("exhaustive", capped(states, exhaustive_cap))):
                first = None
                for form in forms:
                    config = roundabout_env.RoundaboutConfig(horizon=horizon, terminal_value=form)
                    kwargs = {"exhaustive": search == "exhaustive"}
                    time_policy(name, config, [states[0][:2]], **kwargs)  # compile and warm up
                    clock = time.process_time if args.cpu else time.perf_counter
                    seconds = 1000 * time_policy(name, config, subset, clock=clock, **kwargs)
                    median = np.median(seconds)
                    first = median if first is None else first
                    print(
                        f"| {name} | {horizon} | {form} | {search} | {len(seconds)} | {median:.3f} | "
                        f"{np.percentile(seconds, 90):.3f} | {seconds.max():.2f} | {median / first:.2f} |",
                        flush=True,
                    )


def cars_section(cars: list[int], episodes: int, max_states: int) -> None:
    """The adaptive controller (and level-1, level-2) among N cars, default config: car_0's states
    of seeded encounters against N − 1 mixed opponents, replayed through fresh policies; wall
    time and the process's CPU time (on a shared machine the CPU time is the steadier)."""
    print(
        "| policy | cars N | decisions | median ms | p90 ms | max ms | CPU median ms | CPU p90 ms | "
        "searches / decision |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n_cars in cars:
        config = roundabout_env.RoundaboutConfig(n_cars=n_cars)
        states = recorded_states(config, episodes, max_states)
        for name in ("level1", "level2", "adaptive"):
            time_policy(name, config, [states[0][:2]])  # compile and warm up
            seconds = 1000 * time_policy(name, config, states)
            cpu = 1000 * time_policy(name, config, states, clock=time.process_time)
            searches = searches_per_decision(name, config, states)
            print(
                f"| {name} | {n_cars} | {len(seconds)} | {np.median(seconds):.3f} | "
                f"{np.percentile(seconds, 90):.3f} | {seconds.max():.2f} | {np.median(cpu):.3f} | "
                f"{np.percentile(cpu, 90):.3f} | {searches:.1f} |",
                flush=True,
            )


# -------------------------------------------------------------------------------------------------
# The nets: the explicit (distilled neural-network) controller (agents/explicit) and the shipped
# PPO and DQN baselines (agents/rl), beside the exact adaptive controller
#
# Same method as above, at the default config (the config of the shipped models): car_0's
# recorded states, replayed one episode at a time through a fresh policy, act() timed with
# time.perf_counter (batch 1). The torch thread count is the package's own (agents.torch_threads
# sets one thread when a policy loads a net; printed in the header): the rows show what a user's
# in-process run gets. Also the forward pass of NN_A alone, numpy (the controller's path) and torch.
# -------------------------------------------------------------------------------------------------
def explicit_section() -> None:
    import sys

    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--max-states", type=int, default=400)
    args, _ = parser.parse_known_args(sys.argv[1:])
    try:
        import torch

        from agents.explicit import load_model
        from agents.explicit.nets import EXTRA_SIZE, N_CLASSES, build_torch_net

        model = load_model()
    except Exception as error:  # noqa: BLE001 - no torch or no weights: say so and skip the section
        print(f"explicit controller: skipped ({error})")
        return
    config = roundabout_env.RoundaboutConfig()
    states = recorded_states(config, args.episodes, args.max_states)
    print()
    print(
        f"explicit controller ({model.path}) and the shipped PPO and DQN, default config "
        f"(n = {config.horizon}), the same recorded states; "
        f"torch threads {torch.get_num_threads()}"
    )
    print("| what | calls | median ms | p90 ms |")
    print("|---|---:|---:|---:|")
    for name in ("adaptive", "explicit", "explicit:safety_check=true", "ppo", "dqn"):
        time_policy(name, config, [states[0][:3]])
        seconds = time_policy(name, config, states)
        print(
            f"| {name} act() | {len(seconds)} | {1000 * np.median(seconds):.4f} | "
            f"{1000 * np.percentile(seconds, 90):.4f} |",
            flush=True,
        )
    x = np.random.default_rng(0).normal(size=model.mean.shape).astype(np.float32)
    entry = model.payload["nets"]["A"]
    net = build_torch_net("A", entry["arch"], entry["hyper"])
    net.load_state_dict(entry["state_dict"])
    net.eval()
    state, extra = torch.from_numpy(x)[None], torch.zeros((1, EXTRA_SIZE["A"]))
    extra[0, 0] = 1.0
    forward = {"NN_A forward, numpy": lambda: model.action(x, 1)}
    with torch.inference_mode():
        forward["NN_A forward, torch inference_mode"] = lambda: net(state, extra)[
            0, : N_CLASSES["A"]
        ].argmax()
        for name, call in forward.items():
            for _ in range(200):
                call()
            seconds = []
            for _ in range(5000):
                start = time.perf_counter()
                call()
                seconds.append(time.perf_counter() - start)
            print(
                f"| {name} | 5000 | {1000 * np.median(seconds):.4f} | "
                f"{1000 * np.percentile(seconds, 90):.4f} |"
            )


# -------------------------------------------------------------------------------------------------
# The opponents that are not level-k (agents/drivers), beside the level-k driver of the same k:
# default config, the same recorded states of car_0, each replayed through a fresh policy.
# -------------------------------------------------------------------------------------------------
OPPONENTS = (
    ("level1", {}, None),
    ("level2", {}, None),
    ("quantal", {"k": 1, "temperature": 1.0}, "level1"),
    ("quantal", {"k": 2, "temperature": 1.0}, "level2"),
    ("noisy", {"k": 1, "epsilon": 0.1}, "level1"),
    ("noisy", {"k": 2, "epsilon": 0.1}, "level2"),
    ("switching", {"at": 3.0}, "level2"),
    ("switching", {"when": "close"}, "level2"),
    ("gap-acceptance", {}, None),
)


def opponents_section() -> None:
    import sys

    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--max-states", type=int, default=600)
    args, _ = parser.parse_known_args(sys.argv[1:])
    config = roundabout_env.RoundaboutConfig()
    states = recorded_states(config, args.episodes, args.max_states)
    print()
    print(f"drivers that are not level-k, default config (n = {config.horizon}), the same recorded states")
    print("| policy | decisions | median ms | p90 ms | mean ms | mean / level-k's |")
    print("|---|---:|---:|---:|---:|---:|")
    means = {}
    for name, kwargs, reference in OPPONENTS:
        time_policy(name, config, [states[0][:3]], **kwargs)  # compile and warm up
        seconds = 1000 * time_policy(name, config, states, **kwargs)
        label = name + "".join(f" {key}={value}" for key, value in kwargs.items())
        means[label if reference else name] = seconds.mean()
        ratio = f"{seconds.mean() / means[reference]:.2f}" if reference else "–"
        print(
            f"| {label} | {len(seconds)} | {np.median(seconds):.4f} | {np.percentile(seconds, 90):.4f} | "
            f"{seconds.mean():.4f} | {ratio} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
    if any(arg.startswith("--cars") for arg in sys.argv):
        sys.exit(0)
    if "--opponents-only" not in sys.argv:
        explicit_section()
    if "--nets-only" not in sys.argv:
        opponents_section()

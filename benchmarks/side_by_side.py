"""Time the same work in this checkout and in another one, in alternating bursts, and print the ratio.

    python benchmarks/side_by_side.py --base ../roundabout-env-old --work gym:random   # new: this checkout
    python benchmarks/side_by_side.py --base ../old --work gym:adaptive --work parallel:2 --bursts 30

Two runs of a benchmark a minute apart differ by up to about 10 % on a shared virtual machine,
which hides a 5 % change. Here one worker process per checkout (its own ``PYTHONPATH``) does the
same burst of work in turn, ABBA order, so that both see the same noise of the moment; the figure
is the median over bursts of the per-pair ratio (new / base, > 1: new faster), with the
spread of the middle half of the pairs.

A work item (``--work``, repeatable) uses only the public API both checkouts share:

* ``gym:NAME``: ``gymnasium.make("roundabout_env/Roundabout-v0", opponent=NAME)``, car_0 random;
  the time of ``env.step`` calls only (resets are not counted), steps per second;
* ``parallel:N``: ``roundabout_env.parallel_env(config={"n_cars": N})``, every car random;
  ``step`` calls only;
* ``reset:N``: the same env's ``reset(seed=...)``, a new seed each call (``--steps`` resets a
  burst);
* ``traffic:FLOW:CAPACITY:MIX``: continuous traffic (``roundabout_env.traffic.TrafficSim``) at
  FLOW veh/h on every arm with at most CAPACITY cars on the road, drivers of MIX (the
  ``roundabout traffic --mix`` form, e.g. ``gap-acceptance`` or ``level1=0.5,level2=0.5``;
  ``default``: the default mix); each burst is run ``start`` from its start, the first
  TRAFFIC_WARMUP simulated seconds untimed (the road fills), then ``--steps`` timed steps
  (:func:`traffic_burst`);
* ``traffic-gym:FLOW:CAPACITY:MIX``: the Gymnasium view of that traffic
  (``roundabout_env/RoundaboutTraffic-v0``, the ego the first car to arrive after
  TRAFFIC_WARMUP, its actions random); ``env.step`` calls only, the resets (which run the
  traffic up to the ego's arrival) not counted (:func:`traffic_gym_burst`);
* ``vector:NAME:B``: the vector env (``roundabout_env.vector_env.RoundaboutVectorEnv``) of B
  copies against the batched driver NAME (``agents.registry.make_driver``, one thread), car_0
  random; ``step`` calls only (autoresets included), vector steps per second (B env steps each);
* ``labels:random``: ``agents.distill.labels.random_records(model, steps, seed)``, the explicit
  controller's labelled random states with their values (``--steps`` records a burst; records
  per second): the same states in both checkouts, whichever labeller each has.

Each burst steps the same episodes in both checkouts (the same seeds and random actions), so the
work is identical as long as the two behave the same. Workers run on one thread each, one at a
time (never side by side); the process is not pinned to a core.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--base", type=Path, help="the other checkout (a folder with roundabout_env/)")
    parser.add_argument(
        "--new",
        type=Path,
        default=Path(__file__).resolve().parents[1],
        help="the checkout compared with --base",
    )
    parser.add_argument(
        "--work",
        action="append",
        help="a work item, gym:NAME, parallel:N, reset:N, traffic:FLOW:CAPACITY:MIX, "
        "traffic-gym:FLOW:CAPACITY:MIX, vector:NAME:B or labels:random (repeatable; default gym:random)",
    )
    parser.add_argument("--bursts", type=int, default=20, help="timed bursts of each checkout per work item")
    parser.add_argument("--steps", type=int, default=3000, help="env steps per burst")
    parser.add_argument("--warmup", type=int, default=2000, help="untimed steps before the first burst")
    parser.add_argument("--worker", help=argparse.SUPPRESS)  # internal: run as a worker on this item
    args = parser.parse_args(argv)
    if args.worker is None:
        for name in ("base", "new"):
            tree = getattr(args, name)
            if tree is None or not (tree / "roundabout_env").is_dir():
                parser.error(
                    f"--{name} must be a checkout of this repository (with roundabout_env/), got {tree!s}"
                )
        for item in args.work or ["gym:random"]:
            kind, _, value = item.partition(":")
            known = ("gym", "parallel", "reset", "traffic", "traffic-gym", "vector", "labels")
            if kind not in known or not value or (kind == "vector" and not _vector_spec_ok(value)):
                parser.error(
                    "--work must be gym:NAME, parallel:N, reset:N, traffic:FLOW:CAPACITY:MIX, "
                    f"traffic-gym:FLOW:CAPACITY:MIX, vector:NAME:B or labels:random, got {item!r}"
                )
            if kind in ("traffic", "traffic-gym"):
                try:
                    traffic_arrivals(value)
                except ValueError as error:
                    parser.error(f"--work {item!r}: {error}")
        for name in ("bursts", "steps"):
            if getattr(args, name) < 1:
                parser.error(f"--{name} must be at least 1, got {getattr(args, name)}")
    return args


# -- the worker: one checkout, one work item ---------------------------------------------------


def gym_stepper(opponent: str):
    """A function (steps, start) -> seconds of ``env.step`` calls for ``steps`` steps of the
    Gymnasium view; episodes are reset with seeds start, start + 1, ... (not timed)."""
    import gymnasium as gym
    import numpy as np

    import roundabout_env  # noqa: F401  (registers the env ids)

    env = gym.make("roundabout_env/Roundabout-v0", opponent=opponent)

    def run(steps: int, start: int) -> float:
        actions = np.random.default_rng(start).integers(6, size=steps).tolist()
        seed = start
        env.reset(seed=seed)
        elapsed = 0.0
        for action in actions:
            begin = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(action)
            elapsed += time.perf_counter() - begin
            if terminated or truncated:
                seed += 1
                env.reset(seed=seed)
        return elapsed

    return run


def parallel_stepper(n_cars: int):
    """As :func:`gym_stepper` for the parallel env of ``n_cars`` cars, every car random."""
    import numpy as np

    import roundabout_env

    env = roundabout_env.parallel_env(config={"n_cars": n_cars})

    def run(steps: int, start: int) -> float:
        draws = np.random.default_rng(start).integers(6, size=(steps, n_cars)).tolist()
        seed = start
        env.reset(seed=seed)
        elapsed = 0.0
        for row in draws:
            actions = {agent: row[k] for k, agent in enumerate(env.possible_agents) if agent in env.agents}
            begin = time.perf_counter()
            env.step(actions)
            elapsed += time.perf_counter() - begin
            if not env.agents:
                seed += 1
                env.reset(seed=seed)
        return elapsed

    return run


def _vector_spec_ok(spec: str) -> bool:
    """Whether ``NAME:B`` names a driver and a positive copy count."""
    name, _, copies = spec.rpartition(":")
    return bool(name) and copies.isdigit() and int(copies) > 0


def vector_stepper(spec: str):
    """A function (steps, start) -> seconds of ``steps`` calls of the vector env's ``step`` with B
    copies against the batched driver NAME (``spec`` = NAME:B), car_0 random, from
    ``reset(seed=start)``."""
    import numpy as np

    from agents.registry import make_driver
    from roundabout_env.vector_env import RoundaboutVectorEnv

    name, _, copies = spec.rpartition(":")
    env = RoundaboutVectorEnv(num_envs=int(copies), opponent=make_driver(name, threads=1))

    def run(steps: int, start: int) -> float:
        draws = np.random.default_rng(start).integers(0, 6, size=(steps, int(copies)))
        env.reset(seed=start)
        begin = time.perf_counter()
        for actions in draws:
            env.step(actions)
        return time.perf_counter() - begin

    return run


def resetter(n_cars: int):
    """A function (resets, start) -> seconds of ``reset(seed=start + i)`` calls of the parallel env
    of ``n_cars`` cars."""
    import roundabout_env

    env = roundabout_env.parallel_env(config={"n_cars": n_cars})

    def run(resets: int, start: int) -> float:
        begin = time.perf_counter()
        for seed in range(start, start + resets):
            env.reset(seed=seed)
        return time.perf_counter() - begin

    return run


#: Simulated seconds of a traffic burst before its timed steps [s].
TRAFFIC_WARMUP = 120.0


def traffic_arrivals(spec: str) -> dict:
    """The ArrivalConfig overrides of ``FLOW:CAPACITY:MIX`` (a ValueError naming what is wrong)."""
    from roundabout_env.arrivals import parse_mix

    parts = spec.split(":", 2)
    if len(parts) != 3:
        raise ValueError(f"give FLOW:CAPACITY:MIX, e.g. 600:16:gap-acceptance, got {spec!r}")
    flow, capacity, mix = parts
    try:
        arrivals = {"flow": float(flow), "capacity": int(capacity)}
    except ValueError:
        raise ValueError(
            f"FLOW must be a number [veh/h] and CAPACITY an int, got {flow!r} and {capacity!r}"
        ) from None
    if mix != "default":
        arrivals["mix"] = parse_mix(mix)
    return arrivals


def traffic_burst(arrivals: dict, steps: int, seed: int) -> tuple[float, float]:
    """(seconds of ``steps`` timed ``TrafficSim.step`` calls, the mean number of cars on the road
    in them) of run ``seed`` of ``arrivals`` after TRAFFIC_WARMUP simulated seconds."""
    from roundabout_env.traffic import TrafficSim

    probe = TrafficSim({**arrivals, "duration": 1.0})
    warmup = int(round(TRAFFIC_WARMUP / probe.config.dt))
    sim = TrafficSim({**arrivals, "duration": (warmup + steps) * probe.config.dt})
    sim.reset(seed)
    for _ in range(warmup):
        sim.step()
    active = sim.traffic.active[0]
    alive = 0
    elapsed = 0.0
    for _ in range(steps):
        begin = time.perf_counter()
        sim.step()
        elapsed += time.perf_counter() - begin
        alive += int(active.sum())
    return elapsed, alive / steps


def traffic_gym_burst(env, steps: int, start: int) -> tuple[float, float]:
    """(seconds of ``steps`` timed ``env.step`` calls, the mean number of cars on the road in them)
    of the Gymnasium traffic view ``env`` (:func:`traffic_gym_env`), its ego's actions random
    (seeded by ``start``), runs ``start``, ``start + 1``, ... (their resets not timed)."""
    import numpy as np

    actions = np.random.default_rng(start).integers(6, size=steps).tolist()
    seed = start
    env.reset(seed=seed)
    active = env.unwrapped.sim.traffic.active[0]
    elapsed, alive = 0.0, 0
    for action in actions:
        begin = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - begin
        alive += int(active.sum())
        if terminated or truncated:
            seed += 1
            env.reset(seed=seed)
    return elapsed, alive / steps


def traffic_gym_env(arrivals: dict):
    """``roundabout_env/RoundaboutTraffic-v0`` of ``arrivals`` for ten simulated minutes, the ego the
    first car to arrive after TRAFFIC_WARMUP."""
    import gymnasium as gym

    import roundabout_env

    return gym.make(
        roundabout_env.TRAFFIC_ENV_ID, arrivals={**arrivals, "duration": 600.0}, warmup=TRAFFIC_WARMUP
    )


def traffic_stepper(spec: str):
    """A function (steps, start) -> seconds of a traffic burst (:func:`traffic_burst`)."""
    arrivals = traffic_arrivals(spec)
    return lambda steps, start: traffic_burst(arrivals, steps, start)[0]


def traffic_gym_stepper(spec: str):
    """A function (steps, start) -> seconds of a burst of the Gymnasium traffic view."""
    env = traffic_gym_env(traffic_arrivals(spec))
    return lambda steps, start: traffic_gym_burst(env, steps, start)[0]


def labeller(source: str):
    """A function (records, start) -> seconds of labelling ``records`` random states drawn from
    seed ``start`` (:func:`agents.distill.labels.random_records`)."""
    if source != "random":
        raise ValueError(f"labels:{source}: only labels:random is known")
    from agents.distill.labels import random_records
    from roundabout_env import RoundaboutConfig
    from roundabout_env.model import shared_model

    model = shared_model(RoundaboutConfig())

    def run(records: int, start: int) -> float:
        begin = time.perf_counter()
        random_records(model, records, start)
        return time.perf_counter() - begin

    return run


def worker(item: str, warmup: int) -> None:
    """Serve bursts on stdin/stdout: a line "steps start" in, the burst's seconds out."""
    kind, _, value = item.partition(":")
    makers = {
        "gym": gym_stepper,
        "parallel": lambda cars: parallel_stepper(int(cars)),
        "reset": lambda cars: resetter(int(cars)),
        "traffic": traffic_stepper,
        "traffic-gym": traffic_gym_stepper,
        "vector": vector_stepper,
        "labels": labeller,
    }
    run = makers[kind](value)
    run(warmup, 10**6)
    for line in sys.stdin:
        steps, start = (int(word) for word in line.split())
        print(run(steps, start), flush=True)


# -- the driver ----------------------------------------------------------------------------------


def start_worker(tree: Path, item: str, warmup: int) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(tree.resolve()), OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    return subprocess.Popen(
        [sys.executable, str(Path(__file__).resolve()), "--worker", item, "--warmup", str(warmup)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tree,
    )


def burst(process: subprocess.Popen, steps: int, start: int) -> float:
    process.stdin.write(f"{steps} {start}\n")
    process.stdin.flush()
    answer = process.stdout.readline()
    if not answer:
        code = process.wait()
        raise RuntimeError(f"a worker ended early (exit code {code}); run it alone to see its error")
    return float(answer)


def compare(base: Path, new: Path, item: str, bursts: int, steps: int, warmup: int) -> dict:
    """Alternate bursts (ABBA) of the same work in both checkouts; the per-pair ratios."""
    workers = {"base": start_worker(base, item, warmup), "new": start_worker(new, item, warmup)}
    rates = {"base": [], "new": []}
    try:
        for k in range(bursts):
            order = ("base", "new") if k % 2 == 0 else ("new", "base")
            for name in order:
                rates[name].append(steps / burst(workers[name], steps, 1000 * k))
            print(f"  {item} burst {k + 1}/{bursts}", file=sys.stderr, flush=True)
    finally:
        for process in workers.values():
            process.stdin.close()
            process.wait()
    ratios = sorted(new / old for new, old in zip(rates["new"], rates["base"]))
    quartiles = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else [ratios[0]] * 3
    return {
        "base": statistics.median(rates["base"]),
        "new": statistics.median(rates["new"]),
        "ratio": statistics.median(ratios),
        "low": quartiles[0],
        "high": quartiles[2],
    }


def main(argv=None) -> None:
    args = parse_args(argv)
    if args.worker is not None:
        worker(args.worker, args.warmup)
        return
    print(f"base: {args.base.resolve()}; new: {args.new.resolve()}")
    print(f"{args.bursts} bursts of {args.steps} steps each, ABBA\n")
    print("| work | base steps/s (median) | new | ratio new/base (median) | middle half of the pairs |")
    print("|---|---:|---:|---:|---|")
    for item in args.work or ["gym:random"]:
        row = compare(args.base, args.new, item, args.bursts, args.steps, args.warmup)
        print(
            f"| {item} | {row['base']:,.0f} | {row['new']:,.0f} | {row['ratio']:.3f} "
            f"| {row['low']:.3f}–{row['high']:.3f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()

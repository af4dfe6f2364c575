"""Where the time of an RLlib rollout of the raw env goes: our env's step and reset against
RLlib's ``ParallelPettingZooEnv``, its env runner, connectors and RLModule around them.

    python benchmarks/rllib_overhead.py --cars 2 --steps 5000
    python benchmarks/rllib_overhead.py --cars 4 --steps 5000
    python benchmarks/rllib_overhead.py --cars 2 --steps 5000 --random-actions

RLlib (ray[rllib] 2.61) pins gymnasium 1.2.2, so this runs in a venv of its own (docs/marl.md,
"The clients in venvs of their own"). The env is ``ParallelPettingZooEnv(roundabout_env.parallel_env(
reward="training"))`` as the README shows, in a PPO config with one policy shared by every car
(RLlib's default RLModule, an MLP of 256, 256) and the local env runner (``num_env_runners=0``,
one env): ``MultiAgentEnvRunner.sample(num_timesteps=--steps)``, the collection step of every
PPO iteration, with the RLModule's exploration actions (or RLlib's random actions,
``--random-actions``, as ``benchmarks/torchrl_overhead.py`` takes torchrl's). It is timed and
profiled as ``benchmarks/rollout_overhead.py`` says; the steps/s depend on the machine's load.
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
    parser.add_argument("--seed", type=int, default=0, help="seed of the env runner")
    parser.add_argument("--random-actions", action="store_true", help="RLlib's random actions, no RLModule")
    parser.add_argument("--top", type=int, default=0, help="also print the N costliest functions")
    args = parser.parse_args()
    if args.steps < 1 or not 2 <= args.cars <= 8:
        parser.error("--steps must be >= 1 and --cars 2 to 8")

    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    import roundabout_env

    register_env("roundabout", lambda config: ParallelPettingZooEnv(roundabout_env.parallel_env(**config)))
    ray.init(num_cpus=1, include_dashboard=False)
    try:
        config = (
            PPOConfig()
            .environment("roundabout", env_config={"reward": "training", "config": {"n_cars": args.cars}})
            .env_runners(num_env_runners=0, num_envs_per_env_runner=1)
            .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *args, **kwargs: "shared")
            .debugging(seed=args.seed)
        )
        algo = config.build_algo()
        runner = algo.env_runner
        raw = runner.env.envs[0].unwrapped.par_env  # the RoundaboutParallelEnv the wrapper steps

        def rollout():
            episodes = runner.sample(num_timesteps=args.steps, random_actions=args.random_actions)
            return sum(episode.env_steps() for episode in episodes), len(episodes)

        rollout()  # compiled code, torch and RLlib's connectors warm
        wall, spent, (steps, _) = timed_rollout(raw, rollout)
        profiled, ours, stats, (profiled_steps, episodes) = profiled_rollout(rollout)
        actions = "random actions" if args.random_actions else "the RLModule's exploration actions"
        print(
            f"RLlib rollout, {args.cars} cars, {steps} env steps timed, {profiled_steps} profiled "
            f"({episodes} episode chunks), {actions}"
        )
        print()
        library = "RLlib env runner, connectors, " + ("random actions" if args.random_actions else "RLModule")
        print_table(library, steps, wall, spent, profiled, ours)
        if args.top:
            stats.sort_stats("tottime").print_stats(args.top)
        algo.stop()
    finally:
        ray.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

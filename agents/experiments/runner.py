"""Run one encounter with a policy per car and keep everything that happened."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from agents.episode import EpisodeResult
from roundabout_env import Action, RoundaboutParallelEnv
from roundabout_env.env import validate_action
from roundabout_env.episode_rules import RESULT_OBJECTIVE
from roundabout_env.seeds import encounter_seeds


def _label(policy, action: int | None) -> str:
    text = getattr(policy, "name", type(policy).__name__)
    if action is not None:
        text += f": {Action(action).name.lower()}"
    if hasattr(policy, "beliefs") and policy.beliefs:
        text += f"  P2={policy.beliefs[-1]:.2f}"
    return text


def _checked_action(action, policy, agent: str, n_actions: int) -> int:
    """A policy's action as an int, checked as the env checks it (an integer 0..n_actions-1, so
    2.7 is an error, not 2), or the env's error prefixed with the policy's name."""
    try:
        return validate_action(action, agent, n_actions)
    except (TypeError, ValueError) as error:
        name = getattr(policy, "name", type(policy).__name__)
        raise type(error)(f"policy {name!r} returned a bad action: {error}") from None


def run_episode(
    env: RoundaboutParallelEnv,
    policies: dict,
    seed: int | None,
    scenario=None,
    record: bool = False,
    on_step: Callable[[Callable[[], EpisodeResult]], bool] | None = None,
) -> EpisodeResult:
    """Play one encounter to its end.

    Args:
        env: a ``roundabout_env.parallel_env`` (render_mode="rgb_array" when ``record``), of any
            number of cars.
        policies: agent -> policy object (``reset(agent, config, seed)``, ``act(obs, info)``), one
            for each of the env's ``possible_agents``.
        seed: the encounter seed: the env's reset seed, and each policy is reset with the seed
            :func:`roundabout_env.seeds.encounter_seeds` derives from it (the Gymnasium view
            plays the same encounter for the same seed).
        scenario: None (a random encounter), a scenario name, or a dict of reset options.
        record: keep a rendered frame of every step in ``frames``.
        on_step: called after the reset and after every step with a function that builds the
            result so far (for live display); returning True ends the episode there, and the
            result's ``stopped`` is then True.
    """
    agents = tuple(env.possible_agents)
    unknown = set(policies) - set(agents)
    missing = set(agents) - set(policies)
    if unknown or missing:
        raise ValueError(
            f"policies must map exactly {list(agents)} to policies; unknown {sorted(unknown)}, missing "
            f"{sorted(missing)}"
        )
    if record and env.render_mode != "rgb_array":
        raise ValueError(
            f"record=True needs an env made with render_mode='rgb_array', got {env.render_mode!r}"
        )
    options = {"scenario": scenario} if isinstance(scenario, str) else scenario
    observations, infos = env.reset(seed=seed, options=options)
    for agent, policy_seed in zip(agents, encounter_seeds(seed, len(agents)).policies):
        policies[agent].reset(agent, env.config, seed=policy_seed)
    log = _EpisodeLog(env, policies, seed)
    if record:
        log.frames.append(env.render(labels={a: _label(policies[a], None) for a in agents}))
    stopped = bool(on_step and on_step(log.result))
    while env.agents and not stopped:
        chosen = {}
        for agent in env.agents:
            start = time.perf_counter()
            action = policies[agent].act(observations[agent], infos[agent])
            log.times[agent].append(time.perf_counter() - start)
            chosen[agent] = _checked_action(action, policies[agent], agent, env.config.n_actions)
            log.actions[agent].append(chosen[agent])
        observations, step_rewards, terminations, _, infos = env.step(chosen)
        log.add_step(step_rewards, terminations, infos)
        if record:
            log.frames.append(env.render(labels={a: _label(policies[a], chosen.get(a)) for a in agents}))
        stopped = bool(on_step and on_step(log.result))
    result = log.result()
    result.stopped = stopped
    return result


class _EpisodeLog:
    """What an episode has produced so far; ``result()`` packs it as an EpisodeResult."""

    def __init__(self, env: RoundaboutParallelEnv, policies: dict, seed: int | None):
        self.env, self.policies, self.seed = env, policies, seed
        self.trajectory = [env.state_array]
        self.active = [env.active]
        agents = env.possible_agents
        self.actions = {agent: [] for agent in agents}
        self.rewards = {agent: [] for agent in agents}
        self.times = {agent: [] for agent in agents}
        self.finish_step = {agent: None for agent in agents}
        self.frames: list = []

    def add_step(self, step_rewards: dict, terminations: dict, infos: dict) -> None:
        for agent, reward in step_rewards.items():
            self.rewards[agent].append(reward)
            if terminations[agent] and infos[agent]["result"] == RESULT_OBJECTIVE:
                self.finish_step[agent] = self.env.step_count
        self.trajectory.append(self.env.state_array)
        self.active.append(self.env.active)

    def result(self) -> EpisodeResult:
        policies = self.policies
        return EpisodeResult(
            outcome=self.env.outcome,
            results=self.env.results,
            finish_step=dict(self.finish_step),
            trajectory=np.array(self.trajectory),
            active=np.array(self.active),
            actions={agent: list(actions) for agent, actions in self.actions.items()},
            rewards={agent: list(rewards) for agent, rewards in self.rewards.items()},
            beliefs={a: list(p.beliefs) for a, p in policies.items() if hasattr(p, "beliefs")},
            car_beliefs={
                a: {other: list(values) for other, values in p.car_beliefs.items()}
                for a, p in policies.items()
                if hasattr(p, "car_beliefs")
            },
            critical={a: list(p.critical) for a, p in policies.items() if hasattr(p, "critical")},
            decision_times={agent: list(times) for agent, times in self.times.items()},
            seed=self.seed,
            frames=self.frames,
            names={
                agent: getattr(policy, "name", type(policy).__name__) for agent, policy in policies.items()
            },
        )

"""Run one encounter with a policy per car and keep everything that happened."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from roundabout_env import AGENTS, Action, RoundaboutParallelEnv


@dataclass
class EpisodeResult:
    """What one encounter produced.

    Attributes:
        outcome: the env's episode outcome (success, collision, off_road, marking, deadlock, timeout).
        results: agent -> the car's own result (objective, collision, off_road, deadlock, timeout).
        finish_step: agent -> step at which it reached its objective, or None.
        trajectory: float64 (T+1, 2, 4), (x, y, θ, v) of both cars at steps 0..T.
        active: bool (T+1, 2), which cars were on the road.
        actions: agent -> list of the actions it applied, one per step it was on the road.
        rewards: agent -> list of its stage rewards.
        beliefs: agent -> P2 history, for adaptive cars (policies with a ``beliefs`` list).
        critical: agent -> per-decision critical-state flags, for adaptive cars.
        decision_times: agent -> seconds per decision.
        frames: H×W×3 uint8 frames at steps 0..T when recorded, else empty.
        seed: the reset seed.
    """

    outcome: str
    results: dict
    finish_step: dict
    trajectory: np.ndarray
    active: np.ndarray
    actions: dict
    rewards: dict
    beliefs: dict
    critical: dict
    decision_times: dict
    seed: int | None
    frames: list = field(default_factory=list)

    @property
    def steps(self) -> int:
        return len(self.trajectory) - 1

    @property
    def interactive(self) -> bool:
        """At least one critical state seen by an adaptive car."""
        return any(any(flags) for flags in self.critical.values())


def policy_seeds(seed: int | None, count: int) -> list[int | None]:
    """Independent seeds for each car's policy, derived from the episode seed."""
    if seed is None:
        return [None] * count
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(count)]


def _label(policy, action: int | None) -> str:
    text = getattr(policy, "name", type(policy).__name__)
    if action is not None:
        text += f": {Action(action).name.lower()}"
    if hasattr(policy, "beliefs") and policy.beliefs:
        text += f"  P2={policy.beliefs[-1]:.2f}"
    return text


def run_episode(env: RoundaboutParallelEnv, policies: dict, seed: int | None, scenario=None, record: bool = False) -> EpisodeResult:
    """Play one encounter to its end.

    Args:
        env: a ``roundabout_env.parallel_env`` (render_mode="rgb_array" when ``record``).
        policies: agent -> policy object (``reset(agent, config, seed)``, ``act(obs, info)``).
        seed: the reset seed; each policy is reset with a seed derived from it.
        scenario: None (a random encounter), a scenario name, or a dict of reset options.
        record: keep a rendered frame of every step in ``frames``.
    """
    unknown = set(policies) - set(AGENTS)
    missing = set(AGENTS) - set(policies)
    if unknown or missing:
        raise ValueError(f"policies must map exactly {list(AGENTS)} to policies; unknown {sorted(unknown)}, missing {sorted(missing)}")
    if record and env.render_mode != "rgb_array":
        raise ValueError(f"record=True needs an env made with render_mode='rgb_array', got {env.render_mode!r}")
    options = {"scenario": scenario} if isinstance(scenario, str) else scenario
    observations, infos = env.reset(seed=seed, options=options)
    for agent, policy_seed in zip(AGENTS, policy_seeds(seed, len(AGENTS))):
        policies[agent].reset(agent, env.config, seed=policy_seed)
    trajectory = [env.state()]
    active = [env.active]
    actions = {agent: [] for agent in AGENTS}
    rewards = {agent: [] for agent in AGENTS}
    times = {agent: [] for agent in AGENTS}
    finish_step = {agent: None for agent in AGENTS}
    frames = [env.render(labels={a: _label(policies[a], None) for a in AGENTS})] if record else []
    while env.agents:
        chosen = {}
        for agent in env.agents:
            start = time.perf_counter()
            chosen[agent] = policies[agent].act(observations[agent], infos[agent])
            times[agent].append(time.perf_counter() - start)
            actions[agent].append(int(chosen[agent]))
        observations, step_rewards, terminations, _, infos = env.step(chosen)
        for agent, reward in step_rewards.items():
            rewards[agent].append(reward)
            if terminations[agent] and infos[agent].get("result") == "objective":
                finish_step[agent] = env.step_count
        trajectory.append(env.state())
        active.append(env.active)
        if record:
            frames.append(env.render(labels={a: _label(policies[a], chosen.get(a)) for a in AGENTS}))
    beliefs = {a: list(p.beliefs) for a, p in policies.items() if hasattr(p, "beliefs")}
    critical = {a: list(p.critical) for a, p in policies.items() if hasattr(p, "critical")}
    return EpisodeResult(
        outcome=env.outcome,
        results=env.results,
        finish_step=finish_step,
        trajectory=np.array(trajectory),
        active=np.array(active),
        actions=actions,
        rewards=rewards,
        beliefs=beliefs,
        critical=critical,
        decision_times=times,
        seed=seed,
        frames=frames,
    )

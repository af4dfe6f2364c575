"""Drivers for roundabout-env and what runs them: level-k, adaptive, episode runner, CLI.

    from agents import make_policy, run_episode
    policy = make_policy("adaptive")

Subpackages, one concern each (docs/design.md section 3): :mod:`agents.drivers` (tree search,
level-k, adaptive, keyboard), :mod:`agents.explicit` (the distilled controller at run time),
:mod:`agents.distill` (its data sets and training), :mod:`agents.rl` (SB3 baselines: the policy
adapter apart from training), :mod:`agents.experiments` (episode runner, parallel map, the paper's
experiment, tournaments), :mod:`agents.media` (videos, plots, saved episodes and play sessions) and
:mod:`agents.commands` (the ``roundabout`` CLI). Policies import neither experiments nor training.

The names here are the policies and the episode's result; :func:`run_episode` is the one name
from :mod:`agents.experiments`, resolved on first use (PEP 562), so that importing a driver
(``import agents.drivers.level_k``, which runs this file first) loads no experiments module.
"""

from agents.drivers.adaptive import AdaptivePolicy
from agents.drivers.level_k import GameSnapshot, LevelKPolicy, MixedLevelKPolicy
from agents.episode import EpisodeResult
from agents.policy import Policy, RandomPolicy
from agents.registry import make_policy, policy_names, register_policy

__all__ = [
    "AdaptivePolicy",
    "GameSnapshot",
    "LevelKPolicy",
    "MixedLevelKPolicy",
    "Policy",
    "RandomPolicy",
    "EpisodeResult",
    "run_episode",
    "make_policy",
    "policy_names",
    "register_policy",
]


def __getattr__(name: str):
    if name == "run_episode":
        from agents.experiments.runner import run_episode

        return run_episode
    raise AttributeError(f"module 'agents' has no attribute {name!r}")

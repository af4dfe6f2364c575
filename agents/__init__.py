"""Drivers for roundabout-env and what runs them: level-k, adaptive, episode runner, CLI.

    from agents import make_policy, run_episode
    policy = make_policy("adaptive")

Subpackages, one concern each (docs/design.md section 3): :mod:`agents.drivers` (tree search,
level-k, adaptive), :mod:`agents.explicit` (the distilled controller at run time),
:mod:`agents.distill` (its data sets and training), :mod:`agents.rl` (SB3 baselines: the policy
adapter apart from training), :mod:`agents.experiments` (episode runner, parallel map, the paper's
experiment, tournaments), :mod:`agents.media` (videos, plots, play sessions, keyboard) and
:mod:`agents.commands` (the ``roundabout`` CLI). Policies import neither experiments nor training.
"""

from agents import moved
from agents.drivers.adaptive import AdaptivePolicy
from agents.drivers.level_k import GameSnapshot, LevelKPolicy, MixedLevelKPolicy
from agents.experiments.runner import EpisodeResult, run_episode
from agents.policy import Policy, RandomPolicy
from agents.registry import make_policy, policy_names, register_policy

moved.install()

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

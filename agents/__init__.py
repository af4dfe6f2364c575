"""Drivers for roundabout-env and what runs them: level-k, adaptive, episode runner, CLI.

from agents import make_policy, run_episode
policy = make_policy("adaptive")
"""

from .adaptive import AdaptivePolicy
from .level_k import GameSnapshot, LevelKPolicy, MixedLevelKPolicy
from .policy import Policy, RandomPolicy
from .registry import make_policy, policy_names, register_policy
from .runner import EpisodeResult, run_episode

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

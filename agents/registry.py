"""Policies by name: ``make_policy(name, **kwargs)``."""

from __future__ import annotations

import inspect
import re
from collections.abc import Callable

from .adaptive import AdaptivePolicy
from .level_k import LevelKPolicy, MixedLevelKPolicy
from .policy import RandomPolicy


def _rl():
    """agents.rl, imported on first use (it imports torch and stable-baselines3)."""
    from . import rl

    return rl


_FACTORIES: dict[str, Callable[..., object]] = {
    "random": RandomPolicy,
    "level0": lambda exhaustive=False: LevelKPolicy(0, exhaustive),
    "level1": lambda exhaustive=False: LevelKPolicy(1, exhaustive),
    "level2": lambda exhaustive=False: LevelKPolicy(2, exhaustive),
    "level-k": lambda k=1, exhaustive=False: LevelKPolicy(k, exhaustive),
    "mixed": MixedLevelKPolicy,
    "adaptive": AdaptivePolicy,
    "keyboard": lambda **kwargs: __import__("agents.keyboard", fromlist=["KeyboardPolicy"]).KeyboardPolicy(
        **kwargs
    ),
    "sb3": lambda **kwargs: _rl().SB3Policy(**kwargs),
    "ppo": lambda **kwargs: _rl().shipped_policy("ppo", **kwargs),
    "dqn": lambda **kwargs: _rl().shipped_policy("dqn", **kwargs),
    "explicit": lambda **kwargs: __import__(
        "agents.explicit.policy", fromlist=["ExplicitPolicy"]
    ).ExplicitPolicy(**kwargs),
    "distilled": lambda **kwargs: __import__(
        "agents.explicit.policy", fromlist=["ExplicitPolicy"]
    ).ExplicitPolicy(**kwargs),
    "quantal": lambda **kwargs: __import__(
        "agents.drivers.quantal", fromlist=["QuantalLevelKPolicy"]
    ).QuantalLevelKPolicy(**kwargs),
    "noisy": lambda **kwargs: __import__(
        "agents.drivers.noisy", fromlist=["NoisyLevelKPolicy"]
    ).NoisyLevelKPolicy(**kwargs),
    "switching": lambda **kwargs: __import__(
        "agents.drivers.switching", fromlist=["SwitchingPolicy"]
    ).SwitchingPolicy(**kwargs),
    "gap-acceptance": lambda **kwargs: __import__(
        "agents.drivers.gap_acceptance", fromlist=["GapAcceptancePolicy"]
    ).GapAcceptancePolicy(**kwargs),
}


def policy_names() -> list[str]:
    """The known policy names."""
    return sorted(_FACTORIES)


def register_policy(name: str, factory: Callable[..., object]) -> None:
    """Add a policy name (for the explicit and RL policies, and for users' own)."""
    _FACTORIES[name] = factory


def make_policy(name: str, **kwargs):
    """A fresh policy object by name; ``"level-k"`` takes ``k=`` (any k >= 0), and ``"levelK"``
    for any K is the same as ``"level-k"`` with k=K."""
    if not isinstance(name, str):
        raise TypeError(f"policy name must be a string, got {name!r}; known: {policy_names()}")
    match = re.fullmatch(r"level(\d+)", name)
    if match and name not in _FACTORIES:
        return make_policy("level-k", k=int(match.group(1)), **kwargs)
    if name not in _FACTORIES:
        raise ValueError(
            f"unknown policy {name!r}; known policies: {policy_names()} (and 'levelK' for any K >= 0)"
        )
    factory = _FACTORIES[name]
    try:
        inspect.signature(factory).bind(**kwargs)
    except TypeError as error:
        raise TypeError(f"policy {name!r} does not take {sorted(kwargs)}: {error}") from None
    return factory(**kwargs)

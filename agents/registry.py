"""Policies by name: ``make_policy(name, **kwargs)``, and their batched forms, ``make_driver(name)``.

One row per name gives both: the factory makes the scalar policy, a view of a driver
(:class:`agents.policy.DriverPolicy`), whose ``driver`` is the batched form
(:class:`agents.policy.Driver`) that the vector env drives its other cars with; the vector env
finds it through the view (``make_policy(name).driver``, by the entry-point group
``roundabout_env.policy_makers`` it already resolves names with), so there is no second table.

Each name maps to an entry point, a ``"package.module:attr"`` string naming a policy class or
factory, and to the arguments the name fixes (``"level2"`` is ``LevelKPolicy`` with ``k=2``), as
Gymnasium's environment registry does. Registering a name imports nothing: the module is imported
when a policy of that name is first made, so ``import agents`` stays free of torch and
stable-baselines3, and no driver module has to import the registry (docs/design.md section 3).
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable
from dataclasses import dataclass, field

from agents.policy_specs import check_arguments, split_spec


@dataclass(frozen=True)
class PolicySpec:
    """A registered policy name.

    Attributes:
        name: the name ``make_policy`` takes.
        entry_point: ``"package.module:attr"`` of a policy class or factory, or the callable.
        fixed: keyword arguments the name fixes; a caller may not pass them again.
    """

    name: str
    entry_point: str | Callable[..., object]
    fixed: dict = field(default_factory=dict)

    def load(self) -> Callable[..., object]:
        """The factory, importing its module now if it is given as a string."""
        if callable(self.entry_point):
            return self.entry_point
        module_name, _, attr = self.entry_point.partition(":")
        return getattr(importlib.import_module(module_name), attr)


_REGISTRY: dict[str, PolicySpec] = {}


def register_policy(name: str, entry_point: str | Callable[..., object], fixed: dict | None = None) -> None:
    """Add (or replace) a policy name.

    Args:
        name: the policy name.
        entry_point: ``"package.module:attr"`` (imported on first use) or a callable returning a
            policy object (``reset(agent, config, seed=None)``, ``act(observation, info) -> int``).
        fixed: arguments the name fixes, passed to the factory on every call.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"a policy name must be a non-empty string, got {name!r}")
    if isinstance(entry_point, str):
        module_name, colon, attr = entry_point.partition(":")
        if not (module_name and colon and attr):
            raise ValueError(f"entry_point must read 'package.module:attr', got {entry_point!r}")
    elif not callable(entry_point):
        raise TypeError(f"entry_point must be a 'module:attr' string or a callable, got {entry_point!r}")
    _REGISTRY[name] = PolicySpec(name, entry_point, dict(fixed or {}))


for _name, _entry_point, _fixed in (
    ("random", "agents.policy:RandomPolicy", {}),
    ("level0", "agents.drivers.level_k:LevelKPolicy", {"k": 0}),
    ("level1", "agents.drivers.level_k:LevelKPolicy", {"k": 1}),
    ("level2", "agents.drivers.level_k:LevelKPolicy", {"k": 2}),
    ("level-k", "agents.drivers.level_k:LevelKPolicy", {}),
    ("mixed", "agents.drivers.level_k:MixedLevelKPolicy", {}),
    ("adaptive", "agents.drivers.adaptive:AdaptivePolicy", {}),
    ("keyboard", "agents.drivers.keyboard:KeyboardPolicy", {}),
    ("sb3", "agents.rl.policy:SB3Policy", {}),
    ("ppo", "agents.rl.policy:shipped_policy", {"name": "ppo"}),
    ("dqn", "agents.rl.policy:shipped_policy", {"name": "dqn"}),
    ("selfplay", "agents.rl.selfplay_policy:SelfPlayPolicy", {}),
    ("explicit", "agents.explicit.policy:ExplicitPolicy", {}),
    ("distilled", "agents.explicit.policy:ExplicitPolicy", {}),
    ("explicit-level0", "agents.explicit.level_k:ExplicitLevelKPolicy", {"k": 0}),
    ("explicit-level1", "agents.explicit.level_k:ExplicitLevelKPolicy", {"k": 1}),
    ("explicit-level2", "agents.explicit.level_k:ExplicitLevelKPolicy", {"k": 2}),
    ("explicit-mixed", "agents.explicit.level_k:ExplicitMixedPolicy", {}),
    ("quantal", "agents.drivers.quantal:QuantalLevelKPolicy", {}),
    ("noisy", "agents.drivers.noisy:NoisyLevelKPolicy", {}),
    ("switching", "agents.drivers.switching:SwitchingPolicy", {}),
    ("gap-acceptance", "agents.drivers.gap_acceptance:GapAcceptancePolicy", {}),
):
    register_policy(_name, _entry_point, _fixed)


def policy_names() -> list[str]:
    """The known policy names."""
    return sorted(_REGISTRY)


def make_policy(name: str, **kwargs):
    """A fresh policy object by name or spec (``"quantal:k=2:temperature=1"``,
    :mod:`agents.policy_specs`); ``"level-k"`` takes ``k=`` (any k >= 0), and ``"levelK"``
    for any K is the same as ``"level-k"`` with k=K."""
    if not isinstance(name, str):
        raise TypeError(f"policy name must be a string, got {name!r}; known: {policy_names()}")
    name, kwargs = split_spec(name, kwargs)
    match = re.fullmatch(r"level(\d+)", name)
    if match and name not in _REGISTRY:
        return make_policy("level-k", k=int(match.group(1)), **kwargs)
    if name not in _REGISTRY:
        raise ValueError(
            f"unknown policy {name!r}; known policies: {policy_names()} (and 'levelK' for any K >= 0)"
        )
    spec = _REGISTRY[name]
    fixed_again = sorted(set(kwargs) & set(spec.fixed))
    if fixed_again:
        raise TypeError(f"policy {name!r} fixes {spec.fixed}; do not pass {fixed_again}")
    factory = spec.load()
    check_arguments(name, factory, spec.fixed, kwargs)
    return factory(**spec.fixed, **kwargs)


def make_driver(name: str, threads: int = 1, **kwargs):
    """The batched form of a policy name (:class:`agents.policy.Driver`), for
    :class:`roundabout_env.vector_env.RoundaboutVectorEnv` or any B copies: the driver of
    ``make_policy(name, **kwargs)``, the scalar view, which drives with it. ``threads`` (numba
    threads of the compiled planners' parallel loop over the copies) goes to the drivers that
    have ``set_threads`` (the others run in the calling thread); a ValueError for a policy
    without a batched form."""
    policy = make_policy(name, **kwargs)
    driver = getattr(policy, "driver", None)
    if driver is None:
        raise ValueError(f"policy {name!r} has no batched form (its policy is not a view of a driver)")
    if hasattr(driver, "set_threads"):
        driver.set_threads(threads)
    return driver

"""The policy protocol: what drives a car, from its own observation and info only."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from roundabout_env import RoundaboutConfig
from roundabout_env.core import NO_ACTION
from roundabout_env.names import DEFAULT_CARS
from roundabout_env.observations import observation_size


@runtime_checkable
class Policy(Protocol):
    """A driver. ``reset`` is called once per episode, ``act`` once per step of its car.

    A policy sees only its own car's observation (float32 (25 + 14·(N − 2),) for N ≥ 2 cars,
    :func:`roundabout_env.observations.observation_size`) and info dict (see
    :class:`roundabout_env.RoundaboutParallelEnv`), never the env object or the other cars' policies.
    """

    name: str

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None: ...

    def act(self, observation: np.ndarray, info: dict) -> int: ...


# The checks every policy makes of its inputs, so that all report a bad call the same way.


def check_config(config, policy_name: str) -> None:
    """Raise a TypeError unless ``reset`` was given a RoundaboutConfig (the env's ``config``)."""
    if not isinstance(config, RoundaboutConfig):
        raise TypeError(f"{policy_name}: reset needs the env's RoundaboutConfig, got {type(config).__name__}")


def check_flag(name: str, value, policy_name: str) -> None:
    """Raise a ValueError unless a policy's on/off argument is a bool."""
    if not isinstance(value, bool):
        raise ValueError(f"{policy_name}: {name} must be True or False, got {value!r}")


def check_cars(config: RoundaboutConfig, policy_name: str, allowed=(DEFAULT_CARS,), why: str = "") -> int:
    """``config.n_cars`` if this policy can drive with that many cars, else a ValueError naming
    the number, the numbers allowed and why (``why``, e.g. "its nets were trained on two cars")."""
    n_cars = config.n_cars
    if n_cars not in allowed:
        shown = ", ".join(str(n) for n in allowed)
        raise ValueError(
            f"{policy_name}: drives with n_cars in {{{shown}}} only"
            + (f" ({why})" if why else "")
            + f", but the env's config has n_cars = {n_cars}"
        )
    return n_cars


def check_reset(was_reset: bool, policy_name: str) -> None:
    """Raise a RuntimeError for ``act`` on a policy that was never reset."""
    if not was_reset:
        raise RuntimeError(f"{policy_name}: act() before reset(); call policy.reset(agent, config)")


#: The info keys of one entry per car that check_info requires.
PER_CAR_INFO = ("active", "entry_arm", "exit_arm", "route_index")


def check_info(info, policy_name: str, n_cars: int = DEFAULT_CARS) -> None:
    """Raise a TypeError or ValueError unless info carries what a planning policy reads for an
    encounter of ``n_cars`` cars: ``state`` finite (N, 4), and ``active``, ``entry_arm``,
    ``exit_arm`` and ``route_index`` of shape (N,) (the env's info keys)."""
    if not isinstance(info, dict):
        raise TypeError(f"{policy_name}: info must be the env's info dict, got {type(info).__name__}")
    missing = [key for key in ("state", *PER_CAR_INFO) if key not in info]
    if missing:
        raise ValueError(
            f"{policy_name}: info lacks {missing}; pass the info dict the env returned for this car"
        )
    state = np.asarray(info["state"], dtype=np.float64)
    if state.shape != (n_cars, 4) or not np.all(np.isfinite(state)):
        shown = state.tolist() if state.size <= 16 else f"an array of shape {state.shape}"
        raise ValueError(
            f"{policy_name}: info['state'] must be finite ({n_cars}, 4) of (x, y, θ, v), one row per car "
            f"of the config's n_cars = {n_cars}, got {shown}"
        )
    for key in PER_CAR_INFO:
        shape = np.shape(info[key])
        if shape != (n_cars,):
            raise ValueError(
                f"{policy_name}: info[{key!r}] must have shape ({n_cars},), one entry per car of the "
                f"config's n_cars = {n_cars}, got shape {shape}"
            )


def applied_action(info: dict, car: int) -> int | None:
    """The action car ``car`` (an index) applied in the step that led to this info
    (``info["last_action"][car]``), or None: at reset, for a car that did not act, or for an
    info without ``last_action``."""
    last_action = info.get("last_action")
    if last_action is None or int(last_action[car]) == NO_ACTION:
        return None
    return int(last_action[car])


def model_fingerprint(policy) -> str | None:
    """The SHA-256 of the model file a policy drives with (``policy.fingerprint``: the explicit
    controller's weights, an SB3 zip), or None for a policy without one. Saved results carry it,
    so that results of other weights are never mixed with these."""
    return getattr(policy, "fingerprint", None)


def check_observation(observation, policy_name: str, n_cars: int = DEFAULT_CARS) -> np.ndarray:
    """The observation as a float64 (observation_size(n_cars),) array (25 values for two cars, 14
    more per further car), or a ValueError saying what is wrong."""
    array = np.asarray(observation, dtype=np.float64)
    size = observation_size(n_cars)
    if array.shape != (size,):
        raise ValueError(
            f"{policy_name}: observation must have shape ({size},) for n_cars = {n_cars}, got {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError(
            f"{policy_name}: observation contains NaN or inf at indices "
            f"{np.flatnonzero(~np.isfinite(array)).tolist()}"
        )
    return array


class RandomPolicy:
    """Uniformly random actions from a seeded generator."""

    name = "random"

    def __init__(self):
        self._rng: np.random.Generator | None = None
        self._n_actions = 6
        self._n_cars = DEFAULT_CARS

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        check_config(config, self.name)
        self._rng = np.random.default_rng(seed)
        self._n_actions = config.n_actions
        self._n_cars = config.n_cars

    def act(self, observation, info) -> int:
        check_reset(self._rng is not None, self.name)
        check_observation(observation, self.name, self._n_cars)
        check_info(info, self.name, self._n_cars)
        return int(self._rng.integers(self._n_actions))

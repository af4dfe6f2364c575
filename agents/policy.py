"""The two driver protocols' one implementation: a :class:`Driver` decides for the cars of B
encounters at once from their traffic arrays; the scalar :class:`Policy` that run_episode, the
Gymnasium view and the tournaments use is :class:`DriverPolicy`, the one view of any driver with
B = 1, built from the car's own observation and info only.

A driver is written once, batched first (docs/design.md section 3): ``bind(num_envs, config)``
once, ``reset(copy, seeds)`` when a copy starts an encounter (seeds: the N per-car policy seeds of
:func:`roundabout_env.seeds.encounter_seeds`), ``act(traffic, mask, out)`` for every masked
(copy, car), any car. The vector env (:class:`roundabout_env.vector_env.RoundaboutVectorEnv`)
drives cars 1 .. N − 1 with it; a :class:`DriverPolicy` drives one car of one encounter with it.
"""

from __future__ import annotations

import inspect
import warnings
from typing import Protocol, runtime_checkable

import numpy as np
from numba import njit

from roundabout_env import RoundaboutConfig, agent_names
from roundabout_env.core import NO_ACTION
from roundabout_env.model import shared_model
from roundabout_env.names import DEFAULT_CARS
from roundabout_env.observations import build_observations, observation_size
from roundabout_env.vector_env import VectorTraffic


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


@runtime_checkable
class Driver(Protocol):
    """The decisions of cars of B encounters in one call (the vector env's opponent protocol,
    :class:`roundabout_env.vector_env.BatchedOpponent`, for any car).

    ``bind(num_envs, config)`` once per env; ``reset(copy, seeds)`` when copy ``copy`` starts an
    encounter, ``seeds`` the N policy seeds of :func:`roundabout_env.seeds.encounter_seeds`
    (seeds[k] is car_k's; None: fresh entropy); ``act(traffic, mask, out)``
    writes into ``out`` int64 (B, N) the action of every car k of every copy b with ``mask[b, k]``
    (bool (B, N)), from the :class:`~roundabout_env.vector_env.VectorTraffic` ``traffic``. The
    same seed and traffic give the same action in any copy, whatever B (tests/test_vector_env.py).
    A driver that reads nothing of the traffic but its ``steps`` (the random driver) sets
    ``reads_traffic = False``, and its scalar view then copies only the step out of the info.

    A driver for continuous traffic (:mod:`roundabout_env.traffic`, where a row of the arrays
    holds one car after another) also has ``reset_car(copy, car, seed)``: a new car in that row,
    with its own seed, the other cars' state kept.
    """

    name: str

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None: ...

    def reset(self, copy: int, seeds: tuple) -> None: ...

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None: ...


def agent_index(agent: str, n_cars: int = DEFAULT_CARS) -> int:
    """k of ``"car_k"``, one of the ``n_cars`` cars; a ValueError naming the agents otherwise."""
    agents = agent_names(n_cars)
    if agent not in agents:
        raise ValueError(f"unknown agent {agent!r}; agents are {list(agents)}")
    return agents.index(agent)


def check_bind(config, num_envs, driver_name: str) -> int:
    """``num_envs`` as an int ≥ 1, or a TypeError (config not a RoundaboutConfig) or ValueError."""
    if not isinstance(config, RoundaboutConfig):
        raise TypeError(f"{driver_name}: bind needs the env's RoundaboutConfig, got {type(config).__name__}")
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"{driver_name}: bind needs num_envs >= 1, got {num_envs!r}")
    return int(num_envs)


def empty_traffic(config: RoundaboutConfig, num_envs: int = 1) -> VectorTraffic:
    """Zeroed :class:`~roundabout_env.vector_env.VectorTraffic` arrays of ``num_envs`` copies of
    ``config.n_cars`` cars, no car on the road (arms −1), routes padded to the longest route of
    the road."""
    model = shared_model(config)
    b, n = num_envs, config.n_cars
    longest = max(
        len(model.route(entry, exit_arm)) for entry in range(4) for exit_arm in range(4) if entry != exit_arm
    )
    return VectorTraffic(
        poses=np.zeros((b, n, 4)),
        route_index=np.zeros((b, n), dtype=np.int64),
        active=np.zeros((b, n), dtype=bool),
        entry_arm=np.full((b, n), -1, dtype=np.int64),
        exit_arm=np.full((b, n), -1, dtype=np.int64),
        routes=np.zeros((b, n, longest, 6)),
        route_length=np.ones((b, n), dtype=np.int64),
        last_action=np.full((b, n), -1, dtype=np.int64),
        results=np.zeros((b, n), dtype=np.int8),
        steps=np.zeros(b, dtype=np.int64),
    )


def read_info(info: dict, traffic: VectorTraffic, config: RoundaboutConfig) -> None:
    """Write a car's info dict (the flat arrays of :class:`roundabout_env.RoundaboutParallelEnv`'s
    infos: ``state``, ``active``, ``route_index``, ``entry_arm``, ``exit_arm``, ``last_action``,
    ``step``) into copy 0 of ``traffic``; a car's route is looked up
    (``shared_model(config).route(entry, exit)``) only when its arms differ from the ones stored,
    i.e. once per encounter."""
    traffic.poses[0] = info["state"]
    traffic.active[0] = info["active"]
    traffic.route_index[0] = info["route_index"]
    traffic.last_action[0] = info.get("last_action", NO_ACTION)
    traffic.steps[0] = info.get("step", 0)
    entry_arm, exit_arm = np.asarray(info["entry_arm"]).tolist(), np.asarray(info["exit_arm"]).tolist()
    stored_entry, stored_exit = traffic.entry_arm[0].tolist(), traffic.exit_arm[0].tolist()
    if entry_arm == stored_entry and exit_arm == stored_exit:  # lists: cheaper than numpy for N ≤ 8
        return
    for car in range(len(entry_arm)):
        if (entry_arm[car], exit_arm[car]) == (stored_entry[car], stored_exit[car]):
            continue
        route = shared_model(config).route(entry_arm[car], exit_arm[car])
        traffic.routes[0, car] = 0.0
        traffic.routes[0, car, : len(route)] = route
        traffic.route_length[0, car] = len(route)
        traffic.entry_arm[0, car] = entry_arm[car]
        traffic.exit_arm[0, car] = exit_arm[car]


def masked_observations(traffic: VectorTraffic, mask: np.ndarray, rows: np.ndarray):
    """(copies, cars, batch): the observation every masked (copy, car) of ``traffic`` gets from
    the env (:func:`roundabout_env.observations.build_observations` of its copy's arrays), for a
    learned driver's one forward pass. ``mask`` bool (B, N); ``rows`` a float32 (N, obs) buffer the
    copies are built in; copies and cars int64 (M,) of the M masked pairs in row order, batch
    float32 (M, obs)."""
    copies, cars = np.nonzero(mask)
    batch = np.empty((len(copies), rows.shape[1]), dtype=np.float32)
    built = -1
    for row, (b, car) in enumerate(zip(copies.tolist(), cars.tolist())):
        if b != built:
            build_observations(
                traffic.poses[b],
                traffic.active[b],
                traffic.routes[b],
                traffic.route_index[b],
                traffic.route_length[b],
                traffic.exit_arm[b],
                rows,
            )
            built = b
        batch[row] = rows[car]
    return copies, cars, batch


class DriverPolicy:
    """The scalar :class:`Policy` of a :class:`Driver`: the driver bound to one copy (B = 1),
    deciding for this policy's car from the traffic arrays its info dict carries.

    Every policy name of the registry is one of these (:func:`agents.registry.make_policy`); the
    classes named after a driver (``LevelKPolicy``, ``AdaptivePolicy``, ...) only choose the
    driver. ``policy.driver`` is the batched form the vector env uses. Attributes the driver
    offers per car (``driver.view_attributes``, read through ``driver.view_attribute(name, copy,
    car)``: an adaptive driver's belief histories, a mixed driver's k) and any other attribute
    of the driver (``k``, ``beta``, ``fingerprint``, ...) read through the view.
    """

    #: A named view's driver class (``LevelKPolicy`` ... set it): the view is then made with the
    #: driver's own arguments and signature, ``AdaptivePolicy(beta=0.5)`` is
    #: ``DriverPolicy(AdaptiveDriver(beta=0.5))``.
    driver_class: type | None = None

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        driver_class = cls.__dict__.get("driver_class")
        if driver_class is None:
            return

        def __init__(self, *args, **kwargs):
            DriverPolicy.__init__(self, driver_class(*args, **kwargs))

        __init__.__doc__ = f"The one-copy view of a :class:`{driver_class.__name__}` of these arguments."
        cls.__init__ = __init__
        cls.__signature__ = inspect.signature(driver_class)

    def __init__(self, driver: Driver):
        self.driver = driver
        self._config: RoundaboutConfig | None = None
        self._car = 0

    @property
    def name(self) -> str:
        return self.driver.name

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        check_config(config, self.name)
        self._car = agent_index(agent, config.n_cars)
        if config != self._config:
            self.driver.bind(1, config)
            self._traffic = empty_traffic(config)
            self._mask = np.zeros((1, config.n_cars), dtype=bool)
            self._out = np.full((1, config.n_cars), -1, dtype=np.int64)
            self._config = config
        self._mask[0] = False
        self._mask[0, self._car] = True
        # every car of the one copy gets this seed; only this policy's car is ever asked to act
        self.driver.reset(0, (seed,) * config.n_cars)
        # the name bad input is reported under (a mixed driver: its level's, level1 or level2)
        driver = self.driver
        labelled = "label" in getattr(driver, "view_attributes", ())
        self._label = driver.view_attribute("label", 0, self._car) if labelled else driver.name

    def act(self, observation, info) -> int:
        check_reset(self._config is not None, self.name)
        n_cars = self._config.n_cars
        check_observation(observation, self._label, n_cars)
        check_info(info, self._label, n_cars)
        if getattr(self.driver, "reads_traffic", True):
            read_info(info, self._traffic, self._config)
        else:
            self._traffic.steps[0] = info.get("step", 0)
        self.driver.act(self._traffic, self._mask, self._out)
        return int(self._out[0, self._car])

    def __getattr__(self, name: str):
        if name.startswith("_") or name == "driver":
            raise AttributeError(name)
        driver = self.driver
        if name in getattr(driver, "view_attributes", ()):
            return driver.view_attribute(name, 0, self._car)
        return getattr(driver, name)


# The checks every policy makes of its inputs, so that all report a bad call the same way.


def check_config(config, policy_name: str) -> None:
    """Raise a TypeError unless ``reset`` was given a RoundaboutConfig (the env's ``config``)."""
    if not isinstance(config, RoundaboutConfig):
        raise TypeError(f"{policy_name}: reset needs the env's RoundaboutConfig, got {type(config).__name__}")


def check_flag(name: str, value, policy_name: str) -> None:
    """Raise a ValueError unless a policy's on/off argument is a bool."""
    if not isinstance(value, bool):
        raise ValueError(f"{policy_name}: {name} must be True or False, got {value!r}")


def check_trained_config(
    policy_name: str,
    path,
    trained_on: str | None,
    config: RoundaboutConfig,
    allow_other: bool,
    retrain: str,
    warned: bool = False,
) -> bool:
    """Check that a learned driver's model (file ``path``, trained on the config of hash
    ``trained_on``; None: the file does not say) drives on ``config`` as trained, the one check of
    the SB3 and self-play drivers. Another config is a ValueError naming both hashes, the env's
    n_cars and how to make a fitting model (``retrain``, e.g. "retrain it for this config
    (roundabout train-rl)"); with ``allow_other`` it is a UserWarning instead, given once per
    driver: pass what the last call returned as ``warned``. Returns whether it has been given."""
    if not trained_on or trained_on == config.config_hash():
        return warned
    message = (
        f"{policy_name} ({path}) was trained on another RoundaboutConfig (hash {trained_on}, e.g. older "
        f"defaults or another n_cars); this env's is {config.config_hash()} (n_cars = {config.n_cars})"
    )
    if not allow_other:
        raise ValueError(f"{message}: {retrain}, or pass allow_other_config=True to drive it anyway")
    if not warned:
        warnings.warn(f"{message}; expect it to drive worse", stacklevel=3)
    return True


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
    if state.shape != (n_cars, 4) or not np.isfinite(state).all():
        shown = state.tolist() if state.size <= 16 else f"an array of shape {state.shape}"
        raise ValueError(
            f"{policy_name}: info['state'] must be finite ({n_cars}, 4) of (x, y, θ, v), one row per car "
            f"of the config's n_cars = {n_cars}, got {shown}"
        )
    for key in PER_CAR_INFO:
        value = info[key]
        shape = value.shape if isinstance(value, np.ndarray) else np.shape(value)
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
    if not np.isfinite(array).all():
        raise ValueError(
            f"{policy_name}: observation contains NaN or inf at indices "
            f"{np.flatnonzero(~np.isfinite(array)).tolist()}"
        )
    return array


class RandomDriver:
    """Uniformly random actions: car k of a copy draws from ``numpy.random.default_rng(seeds[k])``
    (``integers(A, size=max_steps)`` at reset is the same stream as ``max_steps`` single draws),
    and takes draw ``steps[b]`` at step ``steps[b]`` of its encounter."""

    name = "random"
    reads_traffic = False  # only ``steps``

    def __init__(self):
        self._stream: np.ndarray | None = None

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        num_envs = check_bind(config, num_envs, self.name)
        self._n_actions = config.n_actions
        # a car acts at most once per step of the encounter, and an encounter has at most max_steps
        self._stream = np.zeros((num_envs, config.n_cars, config.max_steps), dtype=np.int64)

    def reset(self, copy: int, seeds: tuple) -> None:
        if self._stream is None:
            raise RuntimeError("random: used before bind(num_envs, config)")
        # a stream costs about 40 µs (most of a reset of the Gymnasium view), and the one-copy view
        # gives every car its policy's seed: each distinct seed is drawn once
        drawn: dict = {}
        for car, seed in enumerate(seeds):
            if seed not in drawn or seed is None:
                stream = np.random.default_rng(seed).integers(self._n_actions, size=self._stream.shape[2])
                drawn[seed] = stream
            self._stream[copy, car] = drawn[seed]

    def reset_car(self, copy: int, car: int, seed) -> None:
        """A new car in row ``car`` of copy ``copy`` (continuous traffic): its own stream."""
        if self._stream is None:
            raise RuntimeError("random: used before bind(num_envs, config)")
        self._stream[copy, car] = np.random.default_rng(seed).integers(
            self._n_actions, size=self._stream.shape[2]
        )

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        take_from_streams(self._stream, traffic.steps, mask, out)


@njit(cache=True, nogil=True)
def take_from_streams(stream, steps, mask, out):
    """out[b, k] = stream[b, k, steps[b]] for every masked (b, k): stream int64 (B, N, max_steps),
    steps int64 (B,), mask bool (B, N), out int64 (B, N). One compiled loop: three numpy fancy
    indexes cost about 4 µs a call, most of the one-copy view's act."""
    for b in range(mask.shape[0]):
        for k in range(mask.shape[1]):
            if mask[b, k]:
                out[b, k] = stream[b, k, steps[b]]


class RandomPolicy(DriverPolicy):
    """Uniformly random actions from a seeded generator (:class:`RandomDriver`)."""

    driver_class = RandomDriver

"""A saved stable-baselines3 model as a driver and policy: ``make_policy("sb3", path=FILE)``,
``"ppo"``, ``"dqn"``. The driver decides for all masked (copy, car) of B copies in one batched
forward pass over their observations (:func:`agents.policy.masked_observations`, the observation
the env gives that car). A model trained as the ego of the traffic view (``roundabout train-rl
--env traffic``: ``model.roundabout["env"] == "traffic"``) drives that view's ego only, from its
observation; each kind is refused in the other's env."""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np

from agents.checksums import sha256_file
from agents.policy import (
    DriverPolicy,
    check_bind,
    check_cars,
    check_config,
    check_observation,
    check_reset,
    check_trained_config,
    masked_observations,
)
from agents.rl.model_file import load_model, shipped_model_path
from roundabout_env import ENV_ID, TRAFFIC_ENV_ID, RoundaboutConfig
from roundabout_env.observations import OBS_SIZE, SLOT_SIZE, observation_size
from roundabout_env.vector_env import VectorTraffic


class SB3Driver:
    """A saved stable-baselines3 model driving cars of B copies (:class:`agents.policy.Driver`).

    **Load only models you trust.** An SB3 zip stores part of the model as Python pickles, and
    stable-baselines3 loads it by unpickling them, which can run any code the file's author
    chose. By default this policy does not let it: the pickles are rebuilt by an unpickler that
    only makes gymnasium spaces, SB3 policy classes and schedules, torch activations and
    optimisers, numpy arrays and this package's input layer, and refuses a file that asks for
    anything else (see :func:`safe_objects`); SB3 reads the weights with
    ``torch.load(weights_only=True)``. What remains: those classes are still constructed with
    arguments from the file (a huge buffer size can exhaust memory), and ``allow_pickle=True``
    hands the file to SB3's own, unrestricted unpickling. The shipped ``ppo`` and ``dqn`` models are
    checked against the package's SHA-256 manifest before any of this (:mod:`agents.checksums`).

    Args:
        path: the model's .zip (as written by ``model.save`` or ``roundabout train-rl``).
        algo: "auto" (read from the file), "ppo" or "dqn".
        deterministic: greedy actions (True) or sampled ones (seeded by ``reset``; one copy only,
            as SB3 samples from one torch generator).
        label: the policy's name in tables (default ``sb3:FILENAME``).
        allow_pickle: let SB3 unpickle the file without restriction (runs code from the file;
            only for a file you trust that the restricted loader refuses).
        allow_other_config: drive an env whose RoundaboutConfig differs from the one the model
            was trained on (warns instead of refusing; expect it to drive worse).
    """

    def __init__(
        self,
        path: str | Path | None = None,
        algo: str = "auto",
        deterministic: bool = True,
        label: str | None = None,
        allow_pickle: bool = False,
        allow_other_config: bool = False,
    ):
        if path is None:
            raise ValueError("the sb3 policy needs path=FILE, a saved stable-baselines3 model (.zip)")
        if not isinstance(deterministic, bool):
            raise TypeError(f"the sb3 policy's deterministic must be True or False, got {deterministic!r}")
        self.path = Path(path)
        if not isinstance(allow_other_config, bool):
            raise TypeError(
                f"the sb3 policy's allow_other_config must be True or False, got {allow_other_config!r}"
            )
        self.model = load_model(self.path, algo, allow_pickle=allow_pickle)
        self.deterministic = deterministic
        self.allow_other_config = allow_other_config
        self.name = label or f"sb3:{self.path.name}"
        self.metadata = dict(getattr(self.model, "roundabout", None) or {})
        self._warned = False
        self._ready = False

    @cached_property
    def fingerprint(self) -> str:
        """SHA-256 of the model file (:func:`agents.policy.model_fingerprint`), hashed when first asked."""
        return sha256_file(self.path)

    @property
    def trained_env(self) -> str:
        """What the model was trained in: "encounter" (car_0 of Roundabout-v0; also a model whose
        file does not say, such as the shipped ones) or "traffic" (the traffic view's ego)."""
        return self.metadata.get("env", "encounter")

    def traffic_mismatch(self) -> str:
        """Why a model trained in the traffic view cannot drive a car of an encounter."""
        return (
            f"{self.name} ({self.path}) was trained as the ego of {TRAFFIC_ENV_ID} (observations of "
            f"{self.model.observation_space.shape[0]} values: {self.metadata.get('observed')} observed "
            "cars), so it drives that view's ego only (SB3Policy.reset with the view's config, then act on "
            f"its observations), not a car of {ENV_ID}, its vector env or a traffic mix; for those train one "
            "with roundabout train-rl --env encounter"
        )

    def check_trained_config(self, config: RoundaboutConfig) -> None:
        """A ValueError (a warning, once, with ``allow_other_config``) unless ``config`` is the one
        the model was trained on, by its hash (:func:`agents.policy.check_trained_config`)."""
        retrain = (
            "retrain it for this road (roundabout train-rl --env traffic)"
            if self.trained_env == "traffic"
            else "retrain it for this config (roundabout train-rl)"
        )
        self._warned = check_trained_config(
            self.name,
            self.path,
            self.metadata.get("config_hash"),
            config,
            self.allow_other_config,
            retrain,
            self._warned,
        )

    def check_cars_of(self, config: RoundaboutConfig) -> None:
        """A ValueError unless the model drives the cars of an env of ``config`` (an encounter's,
        with the observation size the model takes), naming the mismatch."""
        if self.trained_env == "traffic":
            raise ValueError(self.traffic_mismatch())
        check_cars(
            config,
            self.name,
            why=f"trained on two-car observations of 25 values, as car_0 of an encounter of {ENV_ID}; for "
            f"the traffic view ({TRAFFIC_ENV_ID}) train one with roundabout train-rl --env traffic",
        )
        size = observation_size(config.n_cars)
        if self.model.observation_space.shape != (size,):
            raise ValueError(
                f"{self.name}: the model takes observations of {self.model.observation_space.shape[0]} "
                f"values, the env's cars get {size} (n_cars = {config.n_cars})"
            )

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        num_envs = check_bind(config, num_envs, self.name)
        self.check_cars_of(config)
        if config.n_actions != self.model.action_space.n:
            raise ValueError(
                f"{self.name}: the model has {self.model.action_space.n} actions, the config "
                f"{config.n_actions}"
            )
        if not self.deterministic and num_envs > 1:
            raise ValueError(
                f"{self.name}: sampled actions (deterministic=False) come from one torch generator, so they "
                f"drive one copy only, got num_envs = {num_envs}; use deterministic=True"
            )
        self.check_trained_config(config)
        self._rows = np.zeros((config.n_cars, observation_size(config.n_cars)), dtype=np.float32)
        self._ready = True

    def reset(self, copy: int, seeds: tuple) -> None:
        if not self._ready:
            raise RuntimeError(f"{self.name}: used before bind(num_envs, config)")
        if not self.deterministic:
            self.model.set_random_seed(seeds[0])

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        """One forward pass over the observations of every masked (copy, car)."""
        copies, cars, batch = masked_observations(traffic, mask, self._rows)
        if not len(copies):
            return
        actions, _ = self.model.predict(batch, deterministic=self.deterministic)
        out[copies, cars] = actions


class SB3Policy(DriverPolicy):
    """A saved stable-baselines3 model driving one car: ``make_policy("sb3", path=FILE)`` (the
    scalar view of :class:`SB3Driver`; arguments as there; ``model``, ``metadata``, ``path``,
    ``fingerprint`` read through).

    A model trained in the traffic view drives its ego: ``reset(agent, env.unwrapped.config,
    seed)`` with the view's config (the agent name is not read: the view has one ego), then
    ``act(observation, info)`` on the view's observations; another config is refused (an
    encounter's, naming the mismatch; another traffic road as the config check of
    :class:`SB3Driver`, ``allow_other_config`` making it a warning). An encounter-trained model in
    the traffic view is refused by :meth:`SB3Driver.bind` (the view's config has the traffic's
    rows as n_cars).
    """

    driver_class = SB3Driver

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        driver = self.driver
        check_config(config, self.name)
        if driver.trained_env != "traffic":
            driver.check_cars_of(config)  # before the agent's name is read against config.n_cars
            super().reset(agent, config, seed)
            return
        capacity = (driver.metadata.get("arrivals") or {}).get("capacity")
        if config.n_cars != capacity:
            raise ValueError(
                f"{driver.traffic_mismatch()}; this config has n_cars = {config.n_cars}, the traffic view's "
                f"rows are its capacity ({capacity})"
            )
        driver.check_trained_config(config)
        if not driver.deterministic and seed is not None:
            driver.model.set_random_seed(seed)
        self._config = config

    def act(self, observation, info) -> int:
        driver = self.driver
        if driver.trained_env != "traffic":
            return super().act(observation, info)
        check_reset(self._config is not None, self.name)
        cars = 2 + (driver.model.observation_space.shape[0] - OBS_SIZE) // SLOT_SIZE  # the ego and K others
        observation = check_observation(observation, self.name, cars).astype(np.float32)
        action, _ = driver.model.predict(observation[None], deterministic=driver.deterministic)
        return int(action[0])


def shipped_policy(name: str, **kwargs) -> SB3Policy:
    """A shipped model ("ppo" or "dqn") as a policy; takes SB3Policy's ``deterministic`` and ``label``."""
    fixed = sorted(set(kwargs) & {"path", "algo", "allow_pickle"})
    if fixed:
        raise TypeError(
            f"policy {name!r} is the shipped model and takes no {fixed}; for a model file of your own use "
            "make_policy('sb3', path=FILE)"
        )
    return SB3Policy(shipped_model_path(name), **{"algo": name, "label": name, **kwargs})

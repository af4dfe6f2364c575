"""A saved stable-baselines3 model as a driver and policy: ``make_policy("sb3", path=FILE)``,
``"ppo"``, ``"dqn"``. The driver decides for all masked (copy, car) of B copies in one batched
forward pass over their observations (:func:`agents.policy.masked_observations`, the observation
the env gives that car)."""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np

from agents.checksums import sha256_file
from agents.policy import DriverPolicy, check_bind, check_cars, check_trained_config, masked_observations
from agents.rl.model_file import load_model, shipped_model_path
from roundabout_env import RoundaboutConfig
from roundabout_env.observations import observation_size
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

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        num_envs = check_bind(config, num_envs, self.name)
        check_cars(config, self.name, why="SB3 models here are trained on two-car observations of 25 values")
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
        self._warned = check_trained_config(
            self.name,
            self.path,
            self.metadata.get("config_hash"),
            config,
            self.allow_other_config,
            "retrain it for this config (roundabout train-rl)",
            self._warned,
        )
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
    ``fingerprint`` read through)."""

    driver_class = SB3Driver


def shipped_policy(name: str, **kwargs) -> SB3Policy:
    """A shipped model ("ppo" or "dqn") as a policy; takes SB3Policy's ``deterministic`` and ``label``."""
    fixed = sorted(set(kwargs) & {"path", "algo", "allow_pickle"})
    if fixed:
        raise TypeError(
            f"policy {name!r} is the shipped model and takes no {fixed}; for a model file of your own use "
            "make_policy('sb3', path=FILE)"
        )
    return SB3Policy(shipped_model_path(name), **{"algo": name, "label": name, **kwargs})

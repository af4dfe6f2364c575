"""A self-play policy trained with torchrl (``benchmarks/marl_selfplay.py``): its actor network,
the file it is saved in, and the driver that drives cars of B copies with it in one forward
pass (:class:`SelfPlayDriver`; ``make_policy("selfplay", path=FILE)`` its one-car view,
``make_driver("selfplay", path=FILE)`` or ``opponent="selfplay:path=FILE"`` of the vector env the
batched form).

The actor is one network shared by every car (parameter sharing): the car's observation
(float32 (25 + 14·(N − 2),), :func:`roundabout_env.observations.observation_size`) divided by the
bounds of its Box (each value in [-1, 1]) and the 9 values in the car's own frame of the SB3
models' input layer (:func:`agents.rl.features.own_frame_values`: without them a small MLP
imitating level-1 left the road in every encounter), an MLP of tanh layers, and 6 logits, one
per action.
Its linear layers act on the last axis, so the same module takes one observation (obs,), a batch
(B, obs) or torchrl's (..., N, obs) of all cars at once.

The file is written with ``torch.save`` and read with ``torch.load(weights_only=True)`` (plain
dicts, lists, numbers, strings and tensors, no pickled code). Besides the weights it holds what
made them: the format, the config (its fields and hash), the package version and the training
settings and progress of the run. A file of another format, or for a config other than the env's,
is refused with a ValueError naming both (``allow_other_config=True`` drives it anyway, with a
warning, where the observation sizes agree).
"""

from __future__ import annotations

import os
from functools import cached_property
from pathlib import Path

import numpy as np

import roundabout_env
from agents.checksums import sha256_file
from agents.policy import DriverPolicy, check_bind, check_flag, check_trained_config, masked_observations
from agents.rl.features import own_frame_values
from agents.torch_threads import import_torch
from roundabout_env import RoundaboutConfig
from roundabout_env.config import coerce_config
from roundabout_env.observations import observation_size, observation_space
from roundabout_env.vector_env import VectorTraffic

MODEL_FORMAT = "roundabout-selfplay-actor/1"
#: The actions a car has (the logits of the actor).
N_ACTIONS = 6
#: The own-frame values added to the scaled observation.
OWN_FRAME_VALUES = 9

torch = import_torch()


class SelfPlayActor(torch.nn.Module):
    """The shared actor (module docstring): observations (..., obs) -> logits (..., 6).

    Args:
        config: the config it drives in (its observation space gives the input size and scale).
        hidden: the hidden layer widths.
    """

    def __init__(self, config: RoundaboutConfig, hidden: tuple[int, ...] = (256, 256)):
        super().__init__()
        space = observation_space(config)
        bound = np.maximum(np.abs(space.low), np.abs(space.high)).astype(np.float32)
        bound[bound == 0] = 1.0
        self.register_buffer("scale", torch.as_tensor(1.0 / bound))
        self.position_bound = float(bound[0])
        layers, width = [], space.shape[0] + OWN_FRAME_VALUES
        for size in hidden:
            layers += [torch.nn.Linear(width, size), torch.nn.Tanh()]
            width = size
        layers.append(torch.nn.Linear(width, N_ACTIONS))
        self.net = torch.nn.Sequential(*layers)
        self.hidden = tuple(int(size) for size in hidden)

    def forward(self, observation):
        extra = own_frame_values(observation, self.position_bound)
        return self.net(torch.cat([observation * self.scale, extra], dim=-1))


def save_actor(path: str | Path, actor: SelfPlayActor, config: RoundaboutConfig, made_with: dict) -> Path:
    """Write ``actor`` with its config, the package version and ``made_with`` (the training
    settings and progress: plain numbers, strings, lists, dicts) to ``path``, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": MODEL_FORMAT,
        "state_dict": {key: value.detach().clone() for key, value in actor.state_dict().items()},
        "hidden": list(actor.hidden),
        "config": config.to_dict(),
        "config_hash": config.config_hash(),
        "package_version": roundabout_env.__version__,
        "made_with": made_with,
    }
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    torch.save(payload, temporary)
    os.replace(temporary, path)
    return path


def load_actor(path: str | Path) -> tuple[SelfPlayActor, dict]:
    """(the actor, the file's payload without the weights) from a file :func:`save_actor` wrote;
    FileNotFoundError for a missing file, ValueError naming the file for any other."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no self-play model file at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - torch raises many kinds on a file of another kind
        raise ValueError(
            f"{path} is not a self-play model file ({MODEL_FORMAT}): {type(error).__name__}: {error}"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != MODEL_FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise ValueError(
            f"{path} is not a self-play model file (format {found!r}, expected {MODEL_FORMAT!r})"
        )
    try:
        config = coerce_config(payload["config"])
        actor = SelfPlayActor(config, tuple(payload["hidden"]))
        actor.load_state_dict(payload["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError) as error:
        raise ValueError(
            f"{path}: a damaged self-play model file ({type(error).__name__}: {error})"
        ) from None
    actor.eval()
    return actor, {key: value for key, value in payload.items() if key != "state_dict"}


class SelfPlayDriver:
    """A saved self-play actor driving cars of B copies (:class:`agents.policy.Driver`): one
    forward pass over the observations of every masked (copy, car)
    (:func:`agents.policy.masked_observations`, the observation the env gives that car).

    Args:
        path: the model file (``OUT/policy.pt`` of ``benchmarks/marl_selfplay.py train``).
        deterministic: the most likely action (True) or one sampled from the logits, car k of a
            copy drawing from ``numpy.random.default_rng(seeds[k])`` of its ``reset`` (so the
            same seed and traffic give the same action in any copy, whatever B).
        label: the policy's name in tables (default ``selfplay:FILENAME``).
        allow_other_config: drive an env whose config differs from the one the actor was
            trained on (a warning instead of a ValueError; the observation size must agree).
    """

    def __init__(
        self,
        path: str | Path | None = None,
        deterministic: bool = True,
        label: str | None = None,
        allow_other_config: bool = False,
    ):
        if path is None:
            raise ValueError("the selfplay policy needs path=FILE, a model of benchmarks/marl_selfplay.py")
        check_flag("deterministic", deterministic, "selfplay")
        check_flag("allow_other_config", allow_other_config, "selfplay")
        self.path = Path(path)
        self.actor, self.metadata = load_actor(self.path)
        self.deterministic = deterministic
        self.allow_other_config = allow_other_config
        self.name = label or f"selfplay:{self.path.name}"
        self._warned = False
        self._rows: np.ndarray | None = None

    @cached_property
    def fingerprint(self) -> str:
        """SHA-256 of the model file (:func:`agents.policy.model_fingerprint`)."""
        return sha256_file(self.path)

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None:
        num_envs = check_bind(config, num_envs, self.name)
        self._warned = check_trained_config(
            self.name,
            self.path,
            self.metadata["config_hash"],
            config,
            self.allow_other_config,
            "train one for this config (benchmarks/marl_selfplay.py train)",
            self._warned,
        )
        size, takes = observation_size(config.n_cars), self.actor.scale.shape[0]
        if size != takes:
            trained_cars = self.metadata["config"].get("n_cars")
            raise ValueError(
                f"{self.name}: the actor takes observations of {takes} values (n_cars = {trained_cars}), "
                f"this env's have {size} (n_cars = {config.n_cars}); allow_other_config drives on another "
                "config of the same number of cars only"
            )
        self._rows = np.zeros((config.n_cars, size), dtype=np.float32)
        self._generators = [[None] * config.n_cars for _ in range(num_envs)]

    def reset(self, copy: int, seeds: tuple) -> None:
        if self._rows is None:
            raise RuntimeError(f"{self.name}: used before bind(num_envs, config)")
        if not self.deterministic:
            self._generators[copy] = [np.random.default_rng(seed) for seed in seeds]

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None:
        """One forward pass over the observations of every masked (copy, car)."""
        copies, cars, batch = masked_observations(traffic, mask, self._rows)
        if not len(copies):
            return
        with torch.no_grad():
            logits = self.actor(torch.from_numpy(batch))
        if self.deterministic:
            out[copies, cars] = torch.argmax(logits, -1).numpy()
            return
        cumulative = torch.softmax(logits.double(), -1).cumsum(-1).numpy()
        for row, (b, car) in enumerate(zip(copies.tolist(), cars.tolist())):
            draw = self._generators[b][car].random() * cumulative[row, -1]
            out[b, car] = min(int(np.searchsorted(cumulative[row], draw, side="right")), N_ACTIONS - 1)


class SelfPlayPolicy(DriverPolicy):
    """A saved self-play actor driving one car: ``make_policy("selfplay", path=FILE)`` (the scalar
    view of :class:`SelfPlayDriver`; arguments as there; ``actor``, ``metadata``, ``path``,
    ``fingerprint`` read through)."""

    driver_class = SelfPlayDriver

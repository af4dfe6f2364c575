"""The saved distilled nets: the explicit controller's weights of NN_A, NN_B, NN_C (format
:data:`MODEL_FORMAT`), or the distilled level-k drivers' NN_L (format :data:`LEVEL_K_FORMAT`),
each with the input normalisation and what they were made for (config hash, feature version,
road fingerprint, package version).

The file is written with ``torch.save`` and read with ``torch.load(weights_only=True)`` (plain
dicts, lists, numbers, strings and tensors only); the controller then evaluates the nets in numpy.
The payload carries ``sha256``, a SHA-256 of everything else in it (:func:`payload_digest`: keys,
values and every tensor's dtype, shape and bytes), checked on every load, so flipped bytes in the
weights are an error rather than a different driver. The shipped file is also listed in the
package's manifest (:mod:`agents.checksums`). Loading a file that is not such a file, is truncated
or corrupt, has no or a wrong checksum (files of format ``/1``, written before checksums, are
refused: retrain them), or was made for another config or feature version raises
:class:`ExplicitModelError` naming the file and what is wrong.
"""

from __future__ import annotations

import hashlib
import os
import warnings
import zipfile
from functools import lru_cache
from pathlib import Path

import numpy as np

import roundabout_env
from agents.checksums import ChecksumError, check_model_file
from agents.errors import UsageError
from agents.explicit.features import FEATURE_VERSION, STATE_SIZE
from agents.explicit.nets import EXTRA_SIZE, LEVEL_NET, N_CLASSES, NETS, NumpyNet
from agents.shipped_models import MODELS_DIR, SHIPPED_MODELS
from agents.torch_threads import import_torch
from roundabout_env import RoundaboutConfig

MODEL_FORMAT = "roundabout-explicit-controller/2"
#: The distilled level-k drivers' weights (NN_L).
LEVEL_K_FORMAT = "roundabout-explicit-level-k/1"
#: The format before the payload carried its checksum (refused on load).
UNCHECKED_FORMAT = "roundabout-explicit-controller/1"
#: The nets each kind of file holds, and what the kind is called in messages.
FILE_NETS = {MODEL_FORMAT: NETS, LEVEL_K_FORMAT: (LEVEL_NET,)}
FILE_KINDS = {MODEL_FORMAT: "explicit-controller", LEVEL_K_FORMAT: "distilled level-k"}
#: The weights shipped with the package (trained on the default config).
DEFAULT_MODEL_PATH = MODELS_DIR / SHIPPED_MODELS["explicit"].file
DEFAULT_PATHS = {
    MODEL_FORMAT: DEFAULT_MODEL_PATH,
    LEVEL_K_FORMAT: MODELS_DIR / SHIPPED_MODELS["explicit-mixed"].file,
}


class ExplicitModelError(UsageError):
    """A weights file that cannot drive the explicit controller (corrupt, other config, ...)."""


def payload_digest(payload: dict) -> str:
    """SHA-256 of a payload without its ``sha256`` entry: dict keys in sorted order, each value
    tagged with its type, tensors by dtype, shape and bytes (independent of how torch laid the
    file out)."""
    torch = import_torch()
    digest = hashlib.sha256()

    def feed(value) -> None:
        if isinstance(value, dict):
            digest.update(b"{")
            for key in sorted(value, key=str):
                feed(key)
                feed(value[key])
            digest.update(b"}")
        elif isinstance(value, (list, tuple)):
            digest.update(b"[")
            for item in value:
                feed(item)
            digest.update(b"]")
        elif isinstance(value, torch.Tensor):
            array = value.detach().cpu().contiguous().numpy()
            digest.update(f"tensor {array.dtype.str} {array.shape}:".encode())
            digest.update(array.tobytes())
        else:
            digest.update(f"{type(value).__name__} {value!r};".encode())

    feed({key: value for key, value in payload.items() if key != "sha256"})
    return digest.hexdigest()


def save_model(path, payload: dict) -> Path:
    """Write a payload built by :func:`agents.distill.train.train` (atomically), with its checksum."""
    torch = import_torch()
    payload = dict(payload)
    payload["sha256"] = payload_digest(payload)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    torch.save(payload, temporary)
    os.replace(temporary, path)
    load_model.cache_clear()
    return path


class ExplicitModel:
    """The nets of a weights file ready for inference (numpy): NN_A, NN_B, NN_C of the explicit
    controller, or NN_L of the distilled level-k drivers (``payload["format"]``)."""

    def __init__(self, payload: dict, path: str):
        self.path = path
        self.payload = payload
        self.format = payload["format"]
        self.config_hash = payload["config_hash"]
        self.package_version = payload["package_version"]
        norm = payload["normalisation"]
        self.mean = np.asarray(norm["mean"], dtype=np.float32)
        self.scale = (1.0 / np.asarray(norm["std"], dtype=np.float32)).astype(np.float32)
        self.nets = {
            name: NumpyNet(
                payload["nets"][name]["arch"],
                {k: v.numpy() for k, v in payload["nets"][name]["state_dict"].items()},
                EXTRA_SIZE[name],
                N_CLASSES[name],
            )
            for name in FILE_NETS[self.format]
        }
        self._road_checked = False

    def check_config(self, config: RoundaboutConfig) -> None:
        """ExplicitModelError for another config, or when the road and route code now gives
        another geometry than the one the labels were computed on."""
        if config.config_hash() != self.config_hash:
            raise ExplicitModelError(
                f"{FILE_KINDS[self.format]} weights {self.path} were trained for config "
                f"{self.config_hash}, but the env's config is "
                f"{config.config_hash()}; train weights for this config (roundabout distill dataset / train) "
                "and pass path=..."
            )
        trained_on = self.payload.get("road_fingerprint")
        if not self._road_checked and trained_on is not None:
            now = _road_fingerprint(config)
            if now != trained_on:
                raise ExplicitModelError(
                    f"{FILE_KINDS[self.format]} weights {self.path} were trained on road geometry "
                    f"{trained_on}, the installed "
                    f"road/route code gives {now} for the same config; retrain them (roundabout distill "
                    "build)"
                )
            self._road_checked = True

    def normalise(self, features: np.ndarray) -> np.ndarray:
        """The nets' input: features (STATE_SIZE,) or (M, STATE_SIZE) less the training mean, over
        its standard deviation, float32."""
        x = features.astype(np.float32)
        x -= self.mean
        x *= self.scale
        return x

    def action_logits(self, x: np.ndarray, eta: int) -> np.ndarray:
        """NN_A's logits (6,) of the ego's actions for a normalised state and η."""
        return self.nets["A"].logits(x, eta - 1)

    def action(self, x: np.ndarray, eta: int) -> int:
        """NN_A: γ_ego*(X, η) for a normalised state."""
        return int(np.argmax(self.action_logits(x, eta)))

    def critical(self, x: np.ndarray) -> bool:
        """NN_B: ζ(X), whether the type-1 and type-2 opponent actions differ."""
        logits = self.nets["B"].logits(x)
        return bool(logits[1] > logits[0])

    def eta(self, x: np.ndarray, applied: int) -> int:
        """NN_C: η(X, γ_opp), the opponent type (1 or 2) its applied action points to."""
        logits = self.nets["C"].logits(x, int(applied))
        return 2 if logits[1] > logits[0] else 1

    def level_logits(self, x: np.ndarray, levels: np.ndarray) -> np.ndarray:
        """NN_L's logits (M, 6) of the level-k first action of normalised states x (M, STATE_SIZE)
        at levels int (M,) in 0 .. 2, in one forward pass."""
        return self.nets[LEVEL_NET].logits_batch(x, levels)

    def level_actions(self, x: np.ndarray, levels: np.ndarray) -> np.ndarray:
        """NN_L: the level-k first action, int64 (M,) (:meth:`level_logits`' best)."""
        return self.level_logits(x, levels).argmax(axis=1)

    def summary(self) -> dict:
        return {
            name: {k: v for k, v in self.payload["nets"][name].items() if k != "state_dict"}
            for name in FILE_NETS[self.format]
        }


@lru_cache(maxsize=4)
def _road_fingerprint(config: RoundaboutConfig) -> str:
    from roundabout_env.model import road_fingerprint, shared_model

    return road_fingerprint(shared_model(config))


def _validate(payload, path: str, expected: str) -> None:
    if isinstance(payload, dict) and payload.get("format") == UNCHECKED_FORMAT:
        raise ExplicitModelError(
            f"{path} was written before weights files carried a checksum (format {UNCHECKED_FORMAT!r}), "
            "so damage to it cannot be detected; retrain it with `roundabout distill train`"
        )
    if not isinstance(payload, dict) or payload.get("format") != expected:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise ExplicitModelError(
            f"{path} is not {'an' if FILE_KINDS[expected][0] in 'aeiou' else 'a'} {FILE_KINDS[expected]} "
            f"weights file (format {found!r}, expected {expected!r})"
        )
    if payload.get("sha256") != payload_digest(payload):
        raise ExplicitModelError(
            f"{path} is corrupt: its contents do not match the SHA-256 stored in it "
            f"({payload.get('sha256')!r}); retrain it or reinstall roundabout-env for the shipped file"
        )
    if payload.get("feature_version") != FEATURE_VERSION:
        raise ExplicitModelError(
            f"{path} was trained on feature version {payload.get('feature_version')}, this package builds "
            f"version {FEATURE_VERSION}; retrain it"
        )
    try:
        norm = payload["normalisation"]
        if np.asarray(norm["mean"]).shape != (STATE_SIZE,) or np.asarray(norm["std"]).shape != (STATE_SIZE,):
            raise ExplicitModelError(
                f"{path}: input normalisation has the wrong size (expected {STATE_SIZE} features)"
            )
        for name in FILE_NETS[expected]:
            entry = payload["nets"][name]
            if entry["arch"] not in ("paper", "mlp") or not entry["state_dict"]:
                raise ExplicitModelError(f"{path}: net {name} has no usable weights")
        _ = payload["config_hash"], payload["package_version"]
    except (KeyError, TypeError) as error:
        raise ExplicitModelError(
            f"{path} is missing part of an explicit-controller weights file ({error!r}); retrain or "
            "re-download it"
        ) from None


@lru_cache(maxsize=8)
def _load_cached(path: str, mtime_ns: int, size: int, expected: str) -> ExplicitModel:
    torch = import_torch()
    try:
        check_model_file(path)
    except ChecksumError as error:
        raise ExplicitModelError(str(error)) from None
    if not zipfile.is_zipfile(path):  # torch.save writes a zip archive; torch.load's error on other
        # files is a page about unpickling
        raise ExplicitModelError(
            f"{path} is corrupt or not a torch weights file (torch.save writes a zip archive, this is "
            "none); give a .pt file written by `roundabout distill train`"
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - zip, pickle, EOF, RuntimeError: all mean a bad file
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else ""
        raise ExplicitModelError(
            f"cannot read explicit-controller weights {path}: the file is corrupt or not a torch file "
            f"({type(error).__name__}: {first_line})"
        ) from None
    _validate(payload, path, expected)
    try:
        model = ExplicitModel(payload, path)
    except (KeyError, ValueError, IndexError, AttributeError) as error:
        raise ExplicitModelError(
            f"{path}: the weights do not fit the networks ({type(error).__name__}: {error}); retrain the file"
        ) from None
    if model.package_version != roundabout_env.__version__:
        warnings.warn(
            f"{path} was trained with roundabout-env {model.package_version}, this is "
            f"{roundabout_env.__version__}",
            stacklevel=3,
        )
    return model


def load_model(path=None, config: RoundaboutConfig | None = None, kind: str = MODEL_FORMAT) -> ExplicitModel:
    """The nets of a weights file of format ``kind`` (:data:`MODEL_FORMAT`, the explicit
    controller; :data:`LEVEL_K_FORMAT`, the distilled level-k drivers) from ``path`` (default:
    the shipped weights of that kind), checked against ``config`` when given. Cached per file
    (path, modification time, size)."""
    path = Path(path) if path is not None else DEFAULT_PATHS[kind]
    if not path.is_file():
        command = "train" if kind == MODEL_FORMAT else "level-k"
        raise ExplicitModelError(
            f"no {FILE_KINDS[kind]} weights at {path}; train some with `roundabout distill {command}` or "
            "pass path=..."
        )
    stat = path.stat()
    model = _load_cached(str(path.resolve()), stat.st_mtime_ns, stat.st_size, kind)
    if config is not None:
        model.check_config(config)
    return model


load_model.cache_clear = _load_cached.cache_clear  # type: ignore[attr-defined]

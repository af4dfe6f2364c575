"""Saved SB3 models: checked, safely unpickled and loaded; the shipped models."""

from __future__ import annotations

import base64
import io
import json
import pickle
import zipfile
from importlib import resources
from pathlib import Path

from agents.checksums import check_model_file
from agents.errors import MissingExtraError
from agents.shipped_models import SB3_MODELS, SHIPPED_MODELS
from agents.torch_threads import import_torch
from roundabout_env.observations import OBS_SIZE, SLOT_SIZE

#: The stable-baselines3 algorithms a model is trained and loaded with (stable_baselines3 itself is
#: imported where a model is loaded, so that this module and :mod:`agents.rl.settings` stay light).
ALGOS = ("ppo", "dqn")


# An SB3 zip keeps the non-JSON parts of its "data" entry (spaces, policy class and kwargs,
# schedules, ...) as cloudpickle bytes, and SB3.load unpickles them: unpickling runs whatever the
# file asks for. By default they are unpickled here instead, by an unpickler that only builds the
# objects below, and handed to SB3 as ``custom_objects``, so SB3 unpickles nothing itself; the
# weights (policy.pth, ...) SB3 reads with torch.load(weights_only=True).
#: Modules whose classes (and only classes) a saved model's objects may be built from.
_SAFE_CLASS_MODULES = (
    "gymnasium.spaces",
    "stable_baselines3.common.policies",
    "stable_baselines3.ppo.policies",
    "stable_baselines3.dqn.policies",
    "stable_baselines3.common.torch_layers",
    "stable_baselines3.common.utils",
    "stable_baselines3.common.type_aliases",
    "stable_baselines3.common.buffers",
    "torch.nn.modules.activation",
    "torch.optim",
    "numpy.random",
    "collections",
    "agents.rl.features",
)
#: Functions numpy's and numpy.random's pickles call to rebuild arrays, scalars and generators.
_SAFE_FUNCTIONS = (
    {
        (f"numpy.{core}.{module}", name)
        for core in ("core", "_core")
        for module, name in (
            ("numeric", "_frombuffer"),
            ("multiarray", "_reconstruct"),
            ("multiarray", "scalar"),
        )
    }
    | {
        ("numpy.random._pickle", name)
        for name in ("__generator_ctor", "__bit_generator_ctor", "__randomstate_ctor")
    }
    | {
        ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
        ("numpy", "dtype"),
        ("numpy", "ndarray"),
    }
)


def import_sb3():
    """The stable_baselines3 module; an ImportError naming the extra when it is not installed."""
    try:
        import stable_baselines3
    except ImportError as error:  # pragma: no cover - depends on the installed extras
        raise MissingExtraError(
            f"RL baselines need stable-baselines3 and torch: pip install 'roundabout-env[rl]' ({error})"
        ) from None
    return stable_baselines3


def _in_safe_module(module: str) -> bool:
    return any(module == safe or module.startswith(safe + ".") for safe in _SAFE_CLASS_MODULES)


class _ModelObjectUnpickler(pickle.Unpickler):
    """Builds only the classes defined in :data:`_SAFE_CLASS_MODULES` and the :data:`_SAFE_FUNCTIONS`."""

    def find_class(self, module: str, name: str):
        if (module, name) in _SAFE_FUNCTIONS:
            return super().find_class(module, name)
        if "." not in name and _in_safe_module(module):
            found = super().find_class(module, name)
            if isinstance(found, type) and _in_safe_module(
                found.__module__
            ):  # not a class merely imported there
                return found
        raise pickle.UnpicklingError(f"{module}.{name}")


def _read_data(path: Path) -> dict:
    """The JSON ``data`` entry of an SB3 zip, or a ValueError naming the file."""
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(
            f"{path} is not a stable-baselines3 model file (a zip with a 'data' entry): {error}"
        ) from None
    if not isinstance(data, dict):
        raise ValueError(
            f"{path} is not a stable-baselines3 model file: its 'data' entry is not a JSON object"
        )
    return data


def safe_objects(path: Path, data: dict) -> dict:
    """The pickled entries of an SB3 zip's ``data``, unpickled by :class:`_ModelObjectUnpickler`
    (for ``custom_objects``); a ValueError naming the file, the entry and what it asked to call
    when an entry needs anything else."""
    objects = {}
    for key, value in data.items():
        if not (isinstance(value, dict) and ":serialized:" in value):
            continue
        try:
            objects[key] = _ModelObjectUnpickler(io.BytesIO(base64.b64decode(value[":serialized:"]))).load()
        except pickle.UnpicklingError as error:
            raise ValueError(
                f"{path}: the entry {key!r} of its 'data' asks to call {error}, which loading a model never "
                "needs, so the "
                "file was refused (it may be malicious). Only load models you trust; if you trust this one, "
                "pass "
                "allow_pickle=True to let stable-baselines3 unpickle it"
            ) from None
        except Exception as error:  # noqa: BLE001 - truncated or garbled pickle bytes
            raise ValueError(
                f"{path}: the entry {key!r} of its 'data' is damaged ({type(error).__name__}: {error})"
            ) from None
    return objects


def detect_algo(path: Path) -> str:
    """ "ppo" or "dqn" from a saved SB3 zip's policy class; a ValueError if it is neither."""
    data = _read_data(path)
    meta = data.get("roundabout")
    if isinstance(meta, dict) and meta.get("algo") in ALGOS:
        return meta["algo"]
    policy = data.get("policy_class", {})
    module = policy.get("__module__", "") if isinstance(policy, dict) else ""
    if module.startswith("stable_baselines3.dqn"):
        return "dqn"
    if module.startswith("stable_baselines3.common.policies"):
        return "ppo"
    raise ValueError(
        f"{path}: cannot tell the algorithm from the policy class {module or policy!r}; pass algo='ppo' or "
        "algo='dqn'"
    )


#: Loaded models by (resolved path, mtime, size, algo, allow_pickle): policies are built per encounter.
_MODEL_CACHE: dict[tuple, object] = {}


def clear_model_cache() -> None:
    """Forget every loaded model (a training run rewrites its student file between DAgger rounds)."""
    _MODEL_CACHE.clear()


def load_model(path: str | Path, algo: str = "auto", allow_pickle: bool = False):
    """A saved SB3 model (cached per file and modification time), or a clear error:
    FileNotFoundError for a missing file, ValueError for one that is not a usable model, fails
    its checksum (a shipped model, see :mod:`agents.checksums`) or, unless ``allow_pickle``,
    holds pickled objects other than the spaces, classes and schedules a model is made of.

    ``allow_pickle=True`` lets stable-baselines3 unpickle the file as it normally does, which runs
    any code the file contains: only for files you trust.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no stable-baselines3 model file at {path}")
    if algo not in ALGOS + ("auto",):
        raise ValueError(f"algo must be 'auto' or one of {list(ALGOS)}, got {algo!r}")
    if not isinstance(allow_pickle, bool):
        raise TypeError(f"allow_pickle must be True or False, got {allow_pickle!r}")
    check_model_file(path)  # before anything reads the file
    import_torch()  # one torch thread before the model runs (agents/torch_threads.py)
    stat = path.stat()
    key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size, algo, allow_pickle)
    if key in _MODEL_CACHE:
        return _MODEL_CACHE[key]
    chosen = detect_algo(path) if algo == "auto" else algo
    objects = None if allow_pickle else safe_objects(path, _read_data(path))
    stable_baselines3 = import_sb3()
    algo_class = {"ppo": stable_baselines3.PPO, "dqn": stable_baselines3.DQN}[chosen]
    try:
        model = algo_class.load(path, device="cpu", custom_objects=objects)
    except Exception as error:  # noqa: BLE001 - SB3 raises many kinds on a damaged file
        raise ValueError(
            f"{path} could not be loaded as a stable-baselines3 {chosen.upper()} model: "
            f"{type(error).__name__}: {error}"
        ) from None
    space = model.observation_space
    shape = getattr(space, "shape", None) or ()
    if (
        len(shape) != 1
        or shape[0] < OBS_SIZE
        or (shape[0] - OBS_SIZE) % SLOT_SIZE
        or getattr(model.action_space, "n", None) != 6
    ):
        raise ValueError(
            f"{path}: the model's spaces ({space}, {model.action_space}) are not the roundabout's "
            f"(Box({OBS_SIZE} + {SLOT_SIZE}·m): an encounter's or the traffic view's, Discrete(6))"
        )
    _MODEL_CACHE[key] = model
    return model


def shipped_model_path(name: str) -> Path:
    """The file of a shipped stable-baselines3 model (:data:`agents.shipped_models.SB3_MODELS`) from
    the package data."""
    if name not in SB3_MODELS:
        raise ValueError(f"no shipped model {name!r}; shipped: {sorted(SB3_MODELS)}")
    path = Path(str(resources.files("agents") / "models" / SHIPPED_MODELS[name].file))
    if not path.is_file():
        raise FileNotFoundError(
            f"the shipped {name} model {path} is missing from this installation of roundabout-env; reinstall "
            "it"
        )
    return path

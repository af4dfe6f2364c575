"""The labelled data set of the explicit controller: sharded, with metadata, resumable.

Layout of a data set directory::

    DIR/meta.json                  config (and its hash), solver settings, road fingerprint,
                                   package version, and one entry per generation run
    DIR/random/shard_00000.npz     random states over the roadway
    DIR/closed/shard_00000.npz     states visited in closed-loop encounters (exact drivers)
    DIR/dagger1/shard_00000.npz    states visited by the explicit controller, DAgger round 1, ...

Each shard holds the :data:`~agents.distill.labels.RECORD_FIELDS` arrays and a JSON ``meta``
string (config hash, solver settings, source, round, shard index, seed, record count, and for
DAgger shards the SHA-256 of the weights that drove). A shard is written to a temporary file and
renamed when complete, so an interrupted run keeps its finished shards; a rerun with the same
arguments skips them (a shard counts as finished when it loads and its metadata matches the job).
Shard seeds derive from (seed, source, round, index) only, so the data do not depend on the
worker count.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

import roundabout_env
from agents.distill.labels import LABEL_LEVELS, RECORD_FIELDS, closed_loop_records, random_records
from agents.errors import UsageError
from roundabout_env import RoundaboutConfig
from roundabout_env.model import road_fingerprint, shared_model

DATASET_FORMAT = "roundabout-explicit-dataset/3"
SOURCES = ("random", "closed", "dagger")
_SOURCE_IDS = {name: i for i, name in enumerate(SOURCES)}


class DatasetError(UsageError):
    """A data set directory or shard that cannot be used (other config, corrupt, missing)."""


def solver_settings(config: RoundaboutConfig) -> dict:
    """What the labels depend on besides the road: the exact solver and its parameters."""
    return {
        "solver": (
            "agents.drivers.game.copy_level_labels (exact branch and bound, equal to the exhaustive tree "
            "search; ties to the smallest sequence index), levels 0..3 of both cars"
        ),
        "horizon": config.horizon,
        "discount": config.discount,
        "weights": list(config.weights),
        "actions": [list(a) for a in config.actions],
        "dt": config.dt,
        "v_max": config.v_max,
        "levels": LABEL_LEVELS,
    }


def file_sha256(path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class ShardJob:
    """One shard to make: ``size`` records from ``source`` (random, closed, dagger)."""

    directory: str
    source: str
    index: int
    size: int
    seed: int
    round: int = 0
    model_path: str | None = None
    model_sha256: str | None = None
    values: bool = True  # label each (car, level)'s values per first action, not only its actions
    driver: str = "explicit"  # DAgger: the distilled driver of car_0 (its weights: model_path)

    @property
    def path(self) -> Path:
        folder = self.source if self.source != "dagger" else f"dagger{self.round}"
        return Path(self.directory) / folder / f"shard_{self.index:05d}.npz"

    def shard_seed(self) -> int:
        sequence = np.random.SeedSequence([self.seed, _SOURCE_IDS[self.source], self.round, self.index])
        return int(sequence.generate_state(1, dtype=np.uint64)[0])

    def expected_meta(self, config: RoundaboutConfig) -> dict:
        return {
            "format": DATASET_FORMAT,
            "config_hash": config.config_hash(),
            "solver": solver_settings(config),
            "source": self.source,
            "round": self.round,
            "index": self.index,
            "seed": self.seed,
            "shard_seed": self.shard_seed(),
            "records": self.size,
            "model_sha256": self.model_sha256,
            "values": self.values,
            "driver": self.driver if self.source == "dagger" else None,
        }


def read_shard(path) -> tuple[dict, dict]:
    """(meta, arrays) of one shard; DatasetError if it is unreadable or incomplete."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {name: data[name] for name in RECORD_FIELDS}
    except Exception as error:  # noqa: BLE001 - zipfile, KeyError, ValueError, EOFError, json: all mean a bad shard
        raise DatasetError(
            f"shard {path} is unreadable ({type(error).__name__}: {error}); delete it and rerun the command "
            "to remake it"
        ) from None
    counts = {len(a) for a in arrays.values()}
    if counts != {meta.get("records")}:
        raise DatasetError(
            f"shard {path} holds {sorted(counts)} records, its metadata says {meta.get('records')}"
        )
    return meta, arrays


def _finished(job: ShardJob, config: RoundaboutConfig) -> bool:
    if not job.path.exists():
        return False
    try:
        meta, _ = read_shard(job.path)
    except DatasetError:
        return False
    expected = job.expected_meta(config)
    return all(meta.get(key) == value for key, value in expected.items())


def make_shard(job: ShardJob) -> dict:
    """Label and write one shard (runs in a worker process). Returns a short summary."""

    config = RoundaboutConfig()
    if _finished(job, config):
        return {"path": str(job.path), "records": job.size, "skipped": True, "seconds": 0.0}
    start = time.perf_counter()
    model = shared_model(config)
    episodes: list[int] = []
    if job.source == "random":
        arrays = random_records(model, job.size, job.shard_seed(), with_values=job.values)
    elif job.source == "closed":
        arrays, episodes = closed_loop_records(model, job.size, job.shard_seed(), with_values=job.values)
    elif job.source == "dagger":
        pairings = (((job.driver, "mixed"), 1.0),)
        arrays, episodes = closed_loop_records(
            model,
            job.size,
            job.shard_seed(),
            pairings=pairings,
            policy_kwargs={job.driver: {"path": job.model_path}},
            with_values=job.values,
        )
    else:
        raise ValueError(f"unknown source {job.source!r}; known: {SOURCES}")
    meta = job.expected_meta(config)
    meta.update(
        {
            "package_version": roundabout_env.__version__,
            "road_fingerprint": road_fingerprint(model),
            "episodes": len(episodes),
        }
    )
    job.path.parent.mkdir(parents=True, exist_ok=True)
    temporary = job.path.with_name(f".{job.path.stem}.{os.getpid()}.tmp.npz")
    np.savez_compressed(temporary, meta=np.array(json.dumps(meta)), **arrays)
    os.replace(temporary, job.path)
    return {
        "path": str(job.path),
        "records": job.size,
        "skipped": False,
        "seconds": time.perf_counter() - start,
    }


def plan_jobs(
    directory,
    source: str,
    states: int,
    shard_size: int,
    seed: int,
    round_: int = 0,
    model_path=None,
    values: bool = True,
    driver: str = "explicit",
) -> list[ShardJob]:
    """The shards of ``states`` records of one source (the last shard may be smaller), labelled
    with the values per first action or (``values=False``) the actions only; a DAgger source's
    car_0 is ``driver`` with the weights ``model_path``."""
    if states < 0 or shard_size < 1:
        raise ValueError(f"need states >= 0 and shard_size >= 1, got {states}, {shard_size}")
    sha = file_sha256(model_path) if model_path is not None else None
    jobs = []
    for index, start in enumerate(range(0, states, shard_size)):
        size = min(shard_size, states - start)
        jobs.append(
            ShardJob(
                str(directory),
                source,
                index,
                size,
                int(seed),
                int(round_),
                None if model_path is None else str(model_path),
                sha,
                bool(values),
                driver,
            )
        )
    return jobs


def write_meta(directory, config: RoundaboutConfig, run: dict) -> dict:
    """Create or extend DIR/meta.json; DatasetError if the directory was made for another config."""

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "meta.json"
    model = shared_model(config)
    fingerprint = road_fingerprint(model)
    if path.exists():
        meta = read_meta(directory)
        if meta["config_hash"] != config.config_hash():
            raise DatasetError(
                f"data set {directory} was made for config {meta['config_hash']}, this config is "
                f"{config.config_hash()}; use another --out directory"
            )
        if meta.get("road_fingerprint") != fingerprint:
            raise DatasetError(
                f"data set {directory} was labelled on a road with fingerprint "
                f"{meta.get('road_fingerprint')}, the installed "
                f"geometry gives {fingerprint} (the road or route code changed); use another --out directory"
            )
    else:
        meta = {
            "format": DATASET_FORMAT,
            "config_hash": config.config_hash(),
            "config": config.to_dict(),
            "solver": solver_settings(config),
            "road_fingerprint": fingerprint,
            "package_version": roundabout_env.__version__,
            "runs": [],
        }
    meta["runs"].append(run)
    temporary = path.with_name(".meta.json.tmp")
    temporary.write_text(json.dumps(meta, indent=2))
    os.replace(temporary, path)
    return meta


def read_meta(directory) -> dict:
    path = Path(directory) / "meta.json"
    if not path.exists():
        raise DatasetError(
            f"{directory} is not a data set directory (no meta.json); make one with `roundabout distill "
            "dataset`"
        )
    try:
        meta = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise DatasetError(f"{path} is unreadable: {error}") from None
    if meta.get("format") != DATASET_FORMAT:
        raise DatasetError(f"{path} has format {meta.get('format')!r}, expected {DATASET_FORMAT!r}")
    return meta


def run_jobs(
    jobs: list[ShardJob],
    workers: int = 1,
    description: str = "shards",
    backend: str = "local",
    address: str | None = None,
) -> dict:
    """Make the shards not yet finished, on ``workers`` processes (``backend="ray"``: Ray tasks,
    on the cluster at ``address`` or a local Ray), with a progress bar."""
    from agents.experiments.parallel import imap_ordered

    config = RoundaboutConfig()
    todo = [job for job in jobs if not _finished(job, config)]
    skipped = len(jobs) - len(todo)
    made, seconds = 0, 0.0
    count = min(workers, max(1, len(todo)))
    for summary in imap_ordered(
        make_shard, todo, workers=count, backend=backend, address=address, description=description
    ):
        made += summary["records"]
        seconds += summary["seconds"]
    return {
        "shards": len(jobs),
        "skipped": skipped,
        "made": len(todo),
        "records_made": made,
        "label_seconds": seconds,
    }


def load_dataset(directory, config: RoundaboutConfig | None = None) -> dict[str, np.ndarray]:
    """All shards of a data set concatenated, plus ``source`` (index into SOURCES), ``round`` and
    ``valued`` (its shard has the values per first action) per record. DatasetError for another
    config, or for an unreadable shard."""
    config = config or RoundaboutConfig()
    meta = read_meta(directory)
    if meta["config_hash"] != config.config_hash():
        raise DatasetError(
            f"data set {directory} was made for config {meta['config_hash']}, not {config.config_hash()}"
        )
    paths = sorted(Path(directory).glob("*/shard_*.npz"))
    if not paths:
        raise DatasetError(f"data set {directory} holds no shards yet")
    parts: dict[str, list] = {name: [] for name in (*RECORD_FIELDS, "source", "round", "valued")}
    for path in paths:
        shard_meta, arrays = read_shard(path)
        if shard_meta.get("config_hash") != config.config_hash():
            raise DatasetError(
                f"shard {path} was made for config {shard_meta.get('config_hash')}, not "
                f"{config.config_hash()}"
            )
        for name, values in arrays.items():
            parts[name].append(values)
        count = shard_meta["records"]
        parts["source"].append(np.full(count, _SOURCE_IDS[shard_meta["source"]], dtype=np.int8))
        parts["round"].append(np.full(count, shard_meta["round"], dtype=np.int8))
        parts["valued"].append(np.full(count, shard_meta["values"], dtype=bool))
    return {name: np.concatenate(values) for name, values in parts.items()}


def job_dict(job: ShardJob) -> dict:
    return asdict(job)

"""Episodes on disk: an :class:`~agents.episode.EpisodeResult` as JSON and back.

:func:`save_result` writes the result (trajectory, actions, rewards, beliefs, outcome, seed) with
any facts about it (``**meta``: policies, scenario, ...); :func:`load_result` and
:func:`load_meta` read a file or a play-session folder back. Frames are not saved: the trajectory
redraws them (:mod:`agents.media.frames`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from agents.episode import EpisodeResult
from roundabout_env import AGENTS

QUIT = "quit"  # outcome of a session the person ended with Escape before the episode ended
#: The saved episode's file name inside a play-session folder.
SESSION_FILE = "session.json"
FORMAT_VERSION = 1
#: The fields of a saved EpisodeResult; everything else in the JSON is the session's facts.
RESULT_KEYS = (
    "outcome",
    "results",
    "finish_step",
    "trajectory",
    "active",
    "actions",
    "rewards",
    "beliefs",
    "critical",
    "decision_times",
    "seed",
)


def result_to_dict(result: EpisodeResult) -> dict:
    """The result as plain JSON values (frames are not kept; the trajectory redraws them)."""

    def floats(values):
        return [float(v) for v in values]

    return {
        "outcome": result.outcome,
        "results": {agent: result.results.get(agent) for agent in AGENTS},
        "finish_step": {agent: result.finish_step.get(agent) for agent in AGENTS},
        "trajectory": np.asarray(result.trajectory, dtype=np.float64).tolist(),
        "active": np.asarray(result.active, dtype=bool).tolist(),
        "actions": {agent: [int(a) for a in result.actions.get(agent, [])] for agent in AGENTS},
        "rewards": {agent: floats(result.rewards.get(agent, [])) for agent in AGENTS},
        "beliefs": {agent: floats(values) for agent, values in result.beliefs.items()},
        "critical": {agent: [bool(c) for c in flags] for agent, flags in result.critical.items()},
        "decision_times": {agent: floats(values) for agent, values in result.decision_times.items()},
        "seed": None if result.seed is None else int(result.seed),
    }


def result_from_dict(data: dict) -> EpisodeResult:
    """The EpisodeResult of :func:`result_to_dict` (or of a saved session's JSON)."""
    missing = [key for key in ("outcome", "trajectory", "active", "actions") if key not in data]
    if missing:
        raise ValueError(f"not a saved episode: the JSON lacks {missing}")
    trajectory = np.asarray(data["trajectory"], dtype=np.float64)
    if trajectory.ndim != 3 or trajectory.shape[1:] != (len(AGENTS), 4):
        raise ValueError(f"trajectory must have shape (T+1, {len(AGENTS)}, 4), got {trajectory.shape}")
    return EpisodeResult(
        outcome=data["outcome"],
        results=dict(data.get("results", {})),
        finish_step=dict(data.get("finish_step", {})),
        trajectory=trajectory,
        active=np.asarray(data["active"], dtype=bool),
        actions={agent: list(values) for agent, values in data["actions"].items()},
        rewards={agent: list(values) for agent, values in data.get("rewards", {}).items()},
        beliefs={agent: list(values) for agent, values in data.get("beliefs", {}).items()},
        critical={agent: list(values) for agent, values in data.get("critical", {}).items()},
        decision_times={agent: list(values) for agent, values in data.get("decision_times", {}).items()},
        seed=data.get("seed"),
    )


def save_result(result: EpisodeResult, path, **meta) -> Path:
    """Write the result, and any JSON-able facts ``meta`` beside it (policies, scenario, ...), to
    ``path`` as JSON; return the path."""
    path = Path(path)
    clash = set(meta) & set(RESULT_KEYS)
    if clash:
        raise ValueError(f"meta keys {sorted(clash)} would overwrite fields of the result")
    data = {"format_version": FORMAT_VERSION, **meta, **result_to_dict(result)}
    path.write_text(json.dumps(data, indent=1))
    return path


def load_result(source) -> EpisodeResult:
    """An EpisodeResult from a JSON file written by :func:`save_result`, a session folder, a dict,
    or an EpisodeResult (returned as it is)."""
    if isinstance(source, EpisodeResult):
        return source
    if isinstance(source, dict):
        return result_from_dict(source)
    path = Path(source)
    if path.is_dir():
        path = path / SESSION_FILE
    if not path.is_file():
        raise FileNotFoundError(f"no saved episode at {str(path)!r}")
    return result_from_dict(json.loads(path.read_text()))


def load_meta(source) -> dict:
    """The facts saved beside a result (everything in the JSON but the result's own fields)."""
    path = Path(source)
    if path.is_dir():
        path = path / SESSION_FILE
    data = json.loads(path.read_text())
    return {key: value for key, value in data.items() if key not in RESULT_KEYS}

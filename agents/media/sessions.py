"""Episodes on disk and as annotated pictures; play sessions saved and scored.

An :class:`~agents.experiments.runner.EpisodeResult` goes to JSON and back (:func:`save_result`,
:func:`load_result`), and is drawn again from its trajectory as annotated frames
(:func:`episode_frames`): the time, each car's policy and action, a belief bar for adaptive cars
and an outcome banner at the end. ``roundabout record`` writes those frames as a video.

A play session (``roundabout play``, a person against the controller) is a folder::

    sessions/20250101-120000-seed42/
        session.json   the EpisodeResult (trajectory, actions, beliefs, outcome, seed) and the
                       session's facts (policies, which car the person drove, scenario, fps)
        session.mp4    the annotated video (session.png, a filmstrip, without imageio)

``roundabout score-sessions DIR`` (:func:`score_sessions`, :func:`format_scores`) reads every
session below DIR and prints the paper's statistic (70 runs by 7 operators, success rate 88.6 %):
sessions, success rate, the outcome breakdown and the controller's final belief per session.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.experiments.encounters import belief_crossings
from agents.experiments.runner import EpisodeResult
from roundabout_env import AGENTS, OUTCOMES, Action, agent_names

SESSION_FILE = "session.json"
SESSION_VIDEO = "session.mp4"
SESSION_FILMSTRIP = "session.png"
QUIT = "quit"  # outcome of a session the person ended with Escape before the episode ended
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


# -- EpisodeResult <-> JSON -------------------------------------------------------------------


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


# -- annotated frames ------------------------------------------------------------------------


def outcome_text(result: EpisodeResult, dt: float) -> str:
    """The banner of the last frame: "success in 11.00 s", "collision at 5.25 s", ..."""
    seconds = result.steps * dt
    if result.outcome == "success":
        return f"success in {seconds:.2f} s"
    if result.outcome == QUIT:
        return f"ended by the player at {seconds:.2f} s"
    return f"{str(result.outcome).replace('_', ' ')} at {seconds:.2f} s"


def _shown_belief(values: list, frame: int) -> float:
    """The belief behind the action that led to ``frame``: that of decision frame − 1 (the prior
    at frame 0), held at its last value once the car has stopped deciding."""
    return float(values[min(max(frame - 1, 0), len(values) - 1)])


def frame_annotations(result: EpisodeResult, names: dict, frame: int) -> tuple[dict, dict]:
    """(labels, beliefs) of frame ``frame`` (0..steps) for :meth:`RoundaboutRenderer.draw`:
    per car "policy: action  P2=…" (the action applied in the step that led to the frame) and,
    for cars with a belief history, the belief bar's value; with more than two cars, an adaptive
    car's bars are one per other car ({agent: {other: P2}}, from ``result.car_beliefs``)."""
    labels, beliefs = {}, {}
    agents = agent_names(np.asarray(result.trajectory).shape[1])
    for agent in agents:
        text = str(names.get(agent, agent))
        actions = result.actions.get(agent, [])
        if frame >= 1 and frame - 1 < len(actions):
            text += f": {Action(actions[frame - 1]).name.lower()}"
        values = result.beliefs.get(agent)
        per_car = getattr(result, "car_beliefs", {}).get(agent) or {}
        if len(agents) > 2 and any(per_car.values()):
            beliefs[agent] = {other: _shown_belief(h, frame) for other, h in per_car.items() if h}
        elif values:
            beliefs[agent] = _shown_belief(values, frame)
            text += f"  P2={beliefs[agent]:.2f}"
        labels[agent] = text
    return labels, beliefs


def episode_frames(
    result, config, names: dict | None = None, size=(600, 600), hold: int = 0, banner: bool = True
) -> list[np.ndarray]:
    """The encounter drawn again from its trajectory, one annotated frame per step 0..T.

    Args:
        result: an EpisodeResult (or anything :func:`load_result` reads).
        config: the RoundaboutConfig the episode ran with (road geometry and Δt).
        names: agent -> the policy name shown on its label (default: the agent names).
        size: (width, height) of a frame [px]; odd sizes are fine (the mp4 writer pads them).
        hold: extra copies of the last frame (with its banner), so a video lingers on the outcome.
        banner: draw the outcome banner on the last frame (and its copies).

    Returns:
        steps + 1 + hold uint8 frames (height, width, 3).
    """
    from roundabout_env.model import shared_model
    from roundabout_env.rendering import RoundaboutRenderer

    result = load_result(result)
    names = {} if names is None else dict(names)
    if isinstance(hold, bool) or not isinstance(hold, (int, np.integer)) or hold < 0:
        raise ValueError(f"hold must be a whole number of frames >= 0, got {hold!r}")
    renderer = RoundaboutRenderer(shared_model(config), mode="rgb_array", size=tuple(size))
    renderer.reset()
    frames = []
    last = result.steps
    for k in range(last + 1):
        labels, beliefs = frame_annotations(result, names, k)
        text = outcome_text(result, config.dt) if banner and k == last else None
        frames.append(
            renderer.draw(
                result.trajectory[k],
                result.active[k],
                k * config.dt,
                labels=labels,
                beliefs=beliefs,
                banner=text,
            )
        )
    frames.extend(frames[-1].copy() for _ in range(int(hold)))
    renderer.close()
    return frames


def video_backend_available() -> bool:
    """imageio and imageio-ffmpeg are installed (mp4 and gif can be written)."""
    try:
        import imageio  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return False
    return True


# -- play sessions ---------------------------------------------------------------------------


def new_session_folder(root, seed: int | None) -> Path:
    """A fresh folder ``root/YYYYmmdd-HHMMSS-seedN`` (suffixed -2, -3, ... if taken)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    stem = time.strftime("%Y%m%d-%H%M%S") + (f"-seed{seed}" if seed is not None else "")
    folder, n = root / stem, 1
    while folder.exists():
        n += 1
        folder = root / f"{stem}-{n}"
    folder.mkdir()
    return folder


def save_session(
    folder,
    result: EpisodeResult,
    config,
    names: dict,
    human_agent: str,
    scenario,
    fps: float,
    video: bool = True,
    size=(600, 600),
) -> dict:
    """Write a play session into ``folder``: session.json and the annotated video.

    Args:
        folder: an existing folder (see :func:`new_session_folder`).
        result: the session's EpisodeResult (outcome "quit" if the person ended it early).
        config: the env's RoundaboutConfig.
        names: agent -> policy name (the person's car: "keyboard").
        human_agent: the car the person drove.
        scenario: the scenario name (or reset options) the session started from.
        fps: the decision rate the person drove at [1/s] (saved; the video always plays in
            simulated real time, 1/Δt frames per second, and holds its last frame for 1 s).
        video: also write session.mp4 (with imageio) or session.png (a filmstrip) without it.
        size: (width, height) of the video's frames [px].

    Returns:
        {"json": path, "video": path or None}.
    """
    from agents.media.video import write_video

    folder = Path(folder)
    controllers = [agent for agent in AGENTS if agent != human_agent]
    paths = {"json": None, "video": None}
    paths["json"] = save_result(
        result,
        folder / SESSION_FILE,
        policies={agent: str(names.get(agent, agent)) for agent in AGENTS},
        human_agent=human_agent,
        controller_agent=controllers[0],
        scenario=scenario,
        fps=float(fps),
        dt=float(config.dt),
        saved_at=time.strftime("%Y-%m-%dT%H:%M:%S"),
    )
    if video:
        target = folder / (SESSION_VIDEO if video_backend_available() else SESSION_FILMSTRIP)
        video_fps = 1.0 / float(config.dt)
        frames = episode_frames(
            result, config, names, size=size, hold=int(round(video_fps)) if target.suffix == ".mp4" else 0
        )
        paths["video"] = write_video(frames, target, fps=video_fps)
    return paths


@dataclass
class SessionScore:
    """The scores of a set of sessions.

    Attributes:
        rows: one dict per session (name, human, opponent, outcome, steps, final_belief), by name.
        counts: outcome -> number of sessions.
        finished: sessions that ran to an outcome (not ended with Escape).
        successes: finished sessions that succeeded.
    """

    rows: list
    counts: dict
    finished: int
    successes: int

    @property
    def success_rate(self) -> float:
        """Successes over finished sessions (NaN if none finished)."""
        return self.successes / self.finished if self.finished else math.nan


def session_folders(root) -> list[Path]:
    """Every folder below ``root`` (itself included) that holds a session.json, sorted."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no sessions folder {str(root)!r}")
    return sorted(path.parent for path in root.rglob(SESSION_FILE))


def score_sessions(root) -> SessionScore:
    """Read every session below ``root`` and count outcomes (see :class:`SessionScore`)."""
    rows = []
    counts = {outcome: 0 for outcome in (*OUTCOMES, QUIT)}
    for folder in session_folders(root):
        data = json.loads((folder / SESSION_FILE).read_text())
        result = result_from_dict(data)
        human = data.get("human_agent")
        controller = data.get("controller_agent") or next((a for a in AGENTS if a != human), None)
        beliefs = result.beliefs.get(controller) or []
        policies = data.get("policies", {})
        counts[result.outcome] = counts.get(result.outcome, 0) + 1
        rows.append(
            {
                "name": str(folder.relative_to(root)) if folder != Path(root) else folder.name,
                "human": human,
                "opponent": policies.get(controller, "?"),
                "outcome": result.outcome,
                "steps": result.steps,
                "seconds": result.steps * float(data.get("dt", 0.25)),
                "final_belief": float(beliefs[-1]) if beliefs else None,
                "belief_crossings": belief_crossings(beliefs) if beliefs else None,
                "interactive": any(result.critical.get(controller) or []),
                "decision_ms": (
                    float(np.median(result.decision_times[controller]) * 1000.0)
                    if result.decision_times.get(controller)
                    else float("nan")
                ),
            }
        )
    finished = sum(n for outcome, n in counts.items() if outcome != QUIT)
    return SessionScore(rows=rows, counts=counts, finished=finished, successes=counts.get("success", 0))


def versus_rows(score: SessionScore) -> list[tuple]:
    """The finished sessions as rows of :func:`agents.experiments.versus_table` (the columns of
    ``roundabout reproduce --opponent``), one per controller policy, the person as the opponent:
    (opponent, Summary, share of sessions whose belief P2 crossed 0.5)."""
    from agents.experiments.encounters import FAILURES, Summary

    rows = []
    finished = [row for row in score.rows if row["outcome"] != QUIT]
    for controller in sorted({row["opponent"] for row in finished}):
        mine = [row for row in finished if row["opponent"] == controller]
        outcomes = [row["outcome"] for row in mine]
        crossings = [row.get("belief_crossings") for row in mine]
        times = [row.get("decision_ms", float("nan")) for row in mine]
        summary = Summary(
            ego=controller,
            encounters=len(mine),
            successes=outcomes.count("success"),
            failures={failure: outcomes.count(failure) for failure in FAILURES},
            interactive=sum(bool(row.get("interactive")) for row in mine),
            median_decision_ms=float(np.nanmedian(times))
            if not all(math.isnan(t) for t in times)
            else math.nan,
        )
        crossed = None if any(c is None for c in crossings) else sum(c > 0 for c in crossings) / len(mine)
        rows.append(("human (keyboard)", summary, crossed))
    return rows


def format_scores(score: SessionScore) -> str:
    """The per-session table, then sessions, success rate and the outcome breakdown, as text."""
    header = ("session", "person", "controller", "outcome", "time [s]", "final P2")
    body = [
        (
            row["name"],
            str(row["human"]),
            str(row["opponent"]),
            row["outcome"],
            f"{row['seconds']:.2f}",
            "-" if row["final_belief"] is None else f"{row['final_belief']:.2f}",
        )
        for row in score.rows
    ]
    widths = [max(len(cells[i]) for cells in [header, *body]) for i in range(len(header))]
    lines = [
        "  ".join(cell.ljust(width) for cell, width in zip(cells, widths)).rstrip()
        for cells in [header, *body]
    ]
    lines.insert(1, "  ".join("-" * width for width in widths))
    quit_count = score.counts.get(QUIT, 0)
    lines.append("")
    lines.append(f"sessions: {len(score.rows)} ({score.finished} finished, {quit_count} ended with Escape)")
    if score.finished:
        lines.append(
            f"success rate: {score.successes}/{score.finished} = {100 * score.success_rate:.1f} % "
            "of finished sessions (paper: 88.6 % of 70)"
        )
    else:
        lines.append("success rate: - (no finished sessions)")
    breakdown = ", ".join(f"{outcome} {n}" for outcome, n in score.counts.items() if n)
    lines.append(f"outcomes: {breakdown or '-'}")
    finals = [row["final_belief"] for row in score.rows if row["final_belief"] is not None]
    if finals:
        type2 = sum(1 for p in finals if p >= 0.5)
        lines.append(
            f"controller's final belief P2: mean {np.mean(finals):.2f}; "
            f"judged type-2 (P2 >= 0.5) in {type2} of {len(finals)}"
        )
    versus = versus_rows(score)
    if versus:
        from agents.experiments.encounters import versus_table

        lines.append("")
        lines.append("in the columns of `roundabout reproduce --opponent` (the person as the opponent):")
        lines.append(versus_table(versus))
    return "\n".join(lines)

"""Play sessions (``roundabout play``, a person against the controller): saved and scored.

A session is a folder::

    sessions/20250101-120000-seed42/
        session.json   the EpisodeResult (trajectory, actions, beliefs, outcome, seed) and the
                       session's facts (policies, which car the person drove, scenario, fps)
        session.mp4    the annotated video (session.png, a filmstrip, without imageio)

``roundabout score-sessions DIR`` (:func:`score_sessions`, :func:`format_scores`) reads every
session below DIR and prints the paper's statistic (70 runs by 7 operators, success rate 88.6 %):
sessions, success rate, the outcome breakdown and the controller's final belief per session.
The file format is :mod:`agents.media.episode_file`, the frames :mod:`agents.media.frames`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.experiments.encounters import belief_crossings
from agents.experiments.runner import EpisodeResult
from agents.json_file import read_json
from agents.media.episode_file import QUIT, SESSION_FILE, result_from_dict, save_result
from agents.media.frames import episode_frames, video_backend_available
from roundabout_env import AGENTS, OUTCOMES

SESSION_VIDEO = "session.mp4"
SESSION_FILMSTRIP = "session.png"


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
        data = read_json(folder / SESSION_FILE)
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

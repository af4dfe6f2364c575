"""Play sessions (``roundabout play``, a person against the controller), saved.

A session is a folder::

    sessions/20250101-120000-seed42/
        session.json   the EpisodeResult (trajectory, actions, beliefs, outcome, seed) and the
                       session's facts (policies, which car the person drove, scenario, fps)
        session.mp4    the annotated video (session.png, a filmstrip, without imageio)

``roundabout score-sessions DIR`` scores them (:mod:`agents.experiments.session_scores`). The file
format is :mod:`agents.media.episode_file`, the frames :mod:`agents.media.frames`.
"""

from __future__ import annotations

import time
from pathlib import Path

from agents.episode import EpisodeResult
from agents.media.episode_file import SESSION_FILE, save_result
from agents.media.frames import episode_frames, video_backend_available
from roundabout_env import AGENTS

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

"""An episode drawn again from its trajectory as annotated frames (:func:`episode_frames`): the
time, each car's policy and action, a belief bar for adaptive cars and an outcome banner at the end.
``roundabout record`` writes those frames as a video, ``roundabout play`` draws its live view with
:func:`frame_annotations`.
"""

from __future__ import annotations

import numpy as np

from agents.episode import EpisodeResult
from agents.media.episode_file import QUIT, load_result
from roundabout_env import Action, agent_names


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

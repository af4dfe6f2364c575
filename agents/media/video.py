"""Write rendered frames to a video (mp4, gif) or a filmstrip picture (png).

Frames are what ``env.render()`` returns in "rgb_array" mode: uint8 arrays (height, width, 3).

    frames = []
    observations, infos = env.reset(seed=0)
    frames.append(env.render())
    ...
    write_video(frames, "rollout.mp4", fps=env.metadata["render_fps"])

mp4 and gif need the ``video`` extra (``pip install "roundabout-env[video]"``: imageio and
imageio-ffmpeg); the png filmstrip needs only pygame.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from gymnasium.error import DependencyNotInstalled

VIDEO_EXTENSIONS = (".mp4", ".gif", ".png")
FILMSTRIP_GAP = 4  # white pixels between the frames of a filmstrip
_INSTALL_VIDEO = 'pip install "roundabout-env[video]"'


def _check_frames(frames) -> list[np.ndarray]:
    """The frames as a list of uint8 (H, W, 3) arrays of one size, or a ValueError saying what is wrong."""
    if isinstance(frames, np.ndarray) and frames.ndim == 3:
        raise ValueError(
            f"frames must be a list of uint8 (height, width, 3) arrays, got one array of shape {frames.shape}"
        )
    frames = list(frames)
    if not frames:
        raise ValueError("frames is empty; give at least one uint8 (height, width, 3) array")
    shape = None
    for k, frame in enumerate(frames):
        if (
            not isinstance(frame, np.ndarray)
            or frame.dtype != np.uint8
            or frame.ndim != 3
            or frame.shape[2] != 3
        ):
            described = (
                f"{frame.dtype} array of shape {frame.shape}"
                if isinstance(frame, np.ndarray)
                else type(frame).__name__
            )
            raise ValueError(
                f"frames[{k}] must be a uint8 array of shape (height, width, 3), got a {described}"
            )
        if shape is None:
            shape = frame.shape
        elif frame.shape != shape:
            raise ValueError(
                f"all frames must have one size; frames[0] is {shape}, frames[{k}] is {frame.shape}"
            )
    return frames


def _check_path(path, allowed: tuple[str, ...]) -> Path:
    path = Path(path)
    if path.suffix.lower() not in allowed:
        raise ValueError(f"unknown extension {path.suffix!r} in {str(path)!r}; allowed: {', '.join(allowed)}")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"the folder {str(path.parent)!r} for {path.name!r} does not exist")
    return path


def _import_imageio(extension: str):
    try:
        import imageio.v2 as imageio_v2
        import imageio.v3 as imageio_v3

        if extension == ".mp4":
            import imageio_ffmpeg  # noqa: F401  (imageio's ffmpeg plugin needs it)
    except ImportError as error:
        raise DependencyNotInstalled(
            f"writing {extension} needs imageio and imageio-ffmpeg: run `{_INSTALL_VIDEO}`"
        ) from error
    return imageio_v2, imageio_v3


def _pad_to_even(frame: np.ndarray) -> np.ndarray:
    """The frame grown by one repeated edge row and/or column where its height or width is odd
    (libx264's yuv420p needs even sizes); unchanged otherwise."""
    pad_rows, pad_cols = frame.shape[0] % 2, frame.shape[1] % 2
    if not (pad_rows or pad_cols):
        return frame
    return np.pad(frame, ((0, pad_rows), (0, pad_cols), (0, 0)), mode="edge")


def write_video(frames, path, fps: float = 4) -> Path:
    """Write frames to ``path`` and return it as a Path; the format follows the extension.

    Args:
        frames: a non-empty list of uint8 arrays (height, width, 3), all of one size.
        path: ends in ".mp4" (H.264 via imageio-ffmpeg, yuv420p; an odd width or height is
            padded with one repeated edge pixel, never resized), ".gif" (looping forever) or
            ".png" (a filmstrip of up to 6 evenly spaced frames, see :func:`write_filmstrip`).
        fps: frames per second of the mp4 or gif [1/s] (the env's ``metadata["render_fps"]``
            plays in real time); unused for png.

    Raises:
        ValueError: empty frames, a frame that is not uint8 (H, W, 3), frames of different sizes,
            a non-positive fps, or an extension other than .mp4, .gif, .png.
        FileNotFoundError: the folder of ``path`` does not exist.
        gymnasium.error.DependencyNotInstalled: imageio (or imageio-ffmpeg) is missing for mp4/gif.
    """
    frames = _check_frames(frames)
    path = _check_path(path, VIDEO_EXTENSIONS)
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not fps > 0:
        raise ValueError(f"fps must be a positive number of frames per second, got {fps!r}")
    extension = path.suffix.lower()
    if extension == ".png":
        return write_filmstrip(frames, path)
    imageio_v2, imageio_v3 = _import_imageio(extension)
    if extension == ".mp4":
        writer = imageio_v2.get_writer(
            path,
            format="FFMPEG",
            mode="I",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=1,
            ffmpeg_log_level="error",
        )
        with writer:
            for frame in frames:
                writer.append_data(_pad_to_even(frame))
    else:
        imageio_v3.imwrite(
            path, np.stack(frames), plugin="pillow", extension=".gif", duration=1000.0 / fps, loop=0
        )
    return path


def write_filmstrip(frames, path, count: int = 6) -> Path:
    """Write up to ``count`` evenly spaced frames (first and last included) side by side, with a
    white gap of FILMSTRIP_GAP px between them, as one PNG; return ``path`` as a Path.

    Args:
        frames: a non-empty list of uint8 arrays (height, width, 3), all of one size.
        path: ends in ".png".
        count: the largest number of frames shown (all of them if there are fewer), >= 1.

    Raises:
        ValueError: bad frames (as :func:`write_video`), count < 1, or another extension.
        FileNotFoundError: the folder of ``path`` does not exist.
    """
    frames = _check_frames(frames)
    path = _check_path(path, (".png",))
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"count must be an int >= 1, got {count!r}")
    picks = np.unique(np.linspace(0, len(frames) - 1, min(int(count), len(frames))).round().astype(int))
    height, width, _ = frames[0].shape
    strip = np.full((height, len(picks) * (width + FILMSTRIP_GAP) - FILMSTRIP_GAP, 3), 255, dtype=np.uint8)
    for slot, index in enumerate(picks):
        left = slot * (width + FILMSTRIP_GAP)
        strip[:, left : left + width] = frames[index]
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    surface = pygame.image.frombuffer(strip.tobytes(), (strip.shape[1], strip.shape[0]), "RGB")
    pygame.image.save(surface, str(path))
    return path

"""The renderer (rgb_array and human under SDL's dummy drivers, as CI runs it) and the video writer."""

import os

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"
os.environ["PYGAME_HIDE_SUPPORT_PROMPT"] = "1"

import sys  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
import pygame  # noqa: E402
import pytest  # noqa: E402
from gymnasium.error import DependencyNotInstalled  # noqa: E402

with warnings.catch_warnings():  # pettingzoo.test imports an env through PettingZoo's deprecated API
    warnings.filterwarnings("ignore", message="The old environment creation API", category=DeprecationWarning)
    from pettingzoo.test import render_test

import roundabout_env  # noqa: E402
from agents.media.video import write_filmstrip, write_video
from roundabout_env import Action, RoundaboutModel, RoundaboutParallelEnv  # noqa: E402
from roundabout_env.episode_rules import RESULT_OFF_ROAD  # noqa: E402
from roundabout_env.rendering import CAR_COLOURS, GRASS, RoundaboutRenderer  # noqa: E402
from roundabout_env.scenarios import entry_pose  # noqa: E402

SIZE = 600


@pytest.fixture(scope="module")
def model():
    return RoundaboutModel()


def pixel(frame: np.ndarray, model, x: float, y: float) -> tuple[int, ...]:
    """The colour at world point (x, y) [m]: the map spans ±arm_end, y up, centred in the frame."""
    scale = frame.shape[1] / (2 * model.road.arm_end)
    column = int(frame.shape[1] / 2 + x * scale)
    row = int(frame.shape[0] / 2 - y * scale)
    return tuple(int(c) for c in frame[row, column])


def placed_env(poses, routes, render_mode="rgb_array", allow_invalid_start=False):
    env = roundabout_env.parallel_env(render_mode=render_mode)
    env.reset(
        seed=0, options={"initial_state": poses, "routes": routes, "allow_invalid_start": allow_invalid_start}
    )
    return env


def count_colour(frame: np.ndarray, colour) -> int:
    return int(np.all(frame == np.array(colour, dtype=np.uint8), axis=-1).sum())


@pytest.fixture(scope="module")
def episode_frames():
    """Frames of one seeded random episode (at most 30)."""
    env = roundabout_env.parallel_env(render_mode="rgb_array")
    env.reset(seed=4)
    rng = np.random.default_rng(4)
    frames = [env.render()]
    while env.agents and len(frames) < 30:
        env.step({agent: int(rng.integers(6)) for agent in env.agents})
        frames.append(env.render())
    env.close()
    return frames


# -- renderer -------------------------------------------------------------------------------


def test_pettingzoo_render_test(monkeypatch):
    # A fast window clock: render_test renders about ten frames in "human" mode.
    monkeypatch.setitem(RoundaboutParallelEnv.metadata, "render_fps", 1000)
    render_test(roundabout_env.env)


def test_rgb_array_frame_is_a_real_picture(model, episode_frames):
    frame = episode_frames[0]
    assert frame.shape == (SIZE, SIZE, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 50
    grass = pixel(frame, model, -35.0, -35.0)
    road = pixel(frame, model, 2.0, -25.0)  # the south arm's exit lane
    island = pixel(frame, model, 0.0, 0.0)
    assert grass == GRASS
    assert road != grass and max(road) - min(road) < 20  # grey asphalt
    assert island != road
    assert all(f.shape == (SIZE, SIZE, 3) for f in episode_frames)


def test_cars_are_drawn_where_they_are_and_move(model):
    cfg = model.config
    south = entry_pose(cfg, 3, 10.0, 4.0)  # heading north, x > 0, y < 0
    east = entry_pose(cfg, 0, 10.0, 0.0)
    env = placed_env([south, east], [(3, 1), (0, 2)])
    first = env.render()
    assert pixel(first, model, south[0], south[1]) == CAR_COLOURS[0]
    assert pixel(first, model, east[0], east[1]) == CAR_COLOURS[1]
    env.step({"car_0": int(Action.ACCELERATE), "car_1": int(Action.MAINTAIN)})
    env.step({"car_0": int(Action.ACCELERATE), "car_1": int(Action.MAINTAIN)})
    x, y = env.state_array[0, :2]
    assert y > south[1] + 1.5  # it drove north (up in the picture)
    second = env.render()
    assert pixel(second, model, x, y) == CAR_COLOURS[0]
    assert pixel(second, model, south[0], south[1] - 2.0) != CAR_COLOURS[0]  # behind the car now
    env.close()


def test_world_y_is_up_in_the_picture(model):
    renderer = RoundaboutRenderer(model, mode="rgb_array", fps=4)
    poses = np.array([[0.0, 20.0, 0.0, 0.0], [0.0, -20.0, 0.0, 0.0]])
    frame = renderer.draw(poses, np.array([True, True]), 0.0)
    rows_blue = np.nonzero(np.all(frame == CAR_COLOURS[0], axis=-1))[0]
    rows_red = np.nonzero(np.all(frame == CAR_COLOURS[1], axis=-1))[0]
    assert rows_blue.max() < SIZE / 2 < rows_red.min()


def test_a_car_that_left_is_not_drawn(model):
    on_grass = (30.0, 30.0, 0.0, 0.0)  # off the road: car_1 terminates on its first step
    env = placed_env(
        [entry_pose(model.config, 3, 10.0, 2.0), on_grass], [(3, 1), (0, 2)], allow_invalid_start=True
    )
    assert count_colour(env.render(), CAR_COLOURS[1]) > 50
    _, _, terminations, _, infos = env.step({"car_0": 0, "car_1": 0})
    assert terminations["car_1"] and infos["car_1"]["result"] == RESULT_OFF_ROAD
    frame = env.render()
    assert count_colour(frame, CAR_COLOURS[1]) == 0
    assert count_colour(frame, CAR_COLOURS[0]) > 50
    env.close()


def test_trails_follow_the_car_and_reset_clears_them(model):
    renderer = RoundaboutRenderer(model, mode="rgb_array", fps=4)
    active = np.array([True, False])
    start = np.array([[3.0, -30.0, np.pi / 2, 4.0], [0.0, 0.0, 0.0, 0.0]])
    later = start.copy()
    later[0, 1] = -20.0
    background = pixel(renderer.draw(later, np.array([False, False]), 0.0), model, 3.0, -28.0)
    renderer.draw(start, active, 0.0)
    with_trail = pixel(renderer.draw(later, active, 0.25), model, 3.0, -28.0)
    renderer.reset()
    after_reset = pixel(renderer.draw(later, active, 0.25), model, 3.0, -28.0)
    assert with_trail != background
    assert after_reset == background


def test_labels_szones_and_input_checks(model):
    poses = np.array([[3.0, -25.0, np.pi / 2, 4.0], [25.0, 2.0, np.pi, 2.0]])
    active = np.array([True, True])
    plain = RoundaboutRenderer(model, mode="rgb_array", fps=4).draw(poses, active, 1.0)
    labelled = RoundaboutRenderer(model, mode="rgb_array", fps=4).draw(
        poses, active, 1.0, labels={"car_0": "level2: ACCELERATE"}
    )
    szones = RoundaboutRenderer(model, mode="rgb_array", fps=4, show_szones=True).draw(poses, active, 1.0)
    assert not np.array_equal(plain[:60], labelled[:60])  # the text panel at the top
    assert np.array_equal(plain[100:], labelled[100:])
    assert not np.array_equal(plain, szones)
    renderer = RoundaboutRenderer(model, mode="rgb_array", fps=4)
    with pytest.raises(ValueError, match="labels"):
        renderer.draw(poses, active, 0.0, labels={"car_2": "x"})
    with pytest.raises(ValueError, match=r"\(2, 4\)"):
        renderer.draw(poses[:, :3], active, 0.0)
    with pytest.raises(ValueError, match="mode"):
        RoundaboutRenderer(model, mode="ansi", fps=4)


def test_frame_size_is_configurable(model):
    renderer = RoundaboutRenderer(model, mode="rgb_array", fps=4, size=(301, 203))
    frame = renderer.draw(np.zeros((2, 4)), np.array([False, False]), 0.0)
    assert frame.shape == (203, 301, 3)


def test_rgb_array_opens_no_window(model):
    renderer = RoundaboutRenderer(model, mode="rgb_array", fps=4)
    renderer.draw(np.zeros((2, 4)), np.array([False, False]), 0.0)
    renderer.close()
    assert pygame.display.get_surface() is None


def test_human_mode_under_the_dummy_driver(monkeypatch):
    monkeypatch.setitem(RoundaboutParallelEnv.metadata, "render_fps", 1000)
    env = roundabout_env.parallel_env(render_mode="human")
    env.reset(seed=1)
    for _ in range(3):
        if not env.agents:
            break
        env.step({agent: int(Action.MAINTAIN) for agent in env.agents})
        assert env.render(labels={"car_0": "human"}) is None
    assert pygame.display.get_surface() is not None
    env.close()
    assert pygame.display.get_surface() is None


def test_missing_pygame_names_the_install_command(model, monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)
    with pytest.raises(DependencyNotInstalled, match="pip install pygame"):
        RoundaboutRenderer(model, mode="rgb_array", fps=4)


# -- video ----------------------------------------------------------------------------------


def assert_not_blank(frame: np.ndarray) -> None:
    assert frame.std() > 10 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 20


def test_mp4_round_trip(tmp_path, episode_frames):
    imageio = pytest.importorskip("imageio.v2")
    path = write_video(episode_frames, tmp_path / "rollout.mp4", fps=4)
    assert path == tmp_path / "rollout.mp4"
    with imageio.get_reader(path) as reader:
        read = list(reader.iter_data())  # list(reader) asks len(), which is unknown for ffmpeg
    assert len(read) == len(episode_frames)
    assert read[0].shape == (SIZE, SIZE, 3)  # not resized to a multiple of 16
    assert_not_blank(read[len(read) // 2])


def test_mp4_with_odd_frame_size(tmp_path, episode_frames):
    imageio = pytest.importorskip("imageio.v2")
    frames = [np.ascontiguousarray(frame[:203, :301]) for frame in episode_frames[:5]]
    path = write_video(frames, tmp_path / "odd.mp4", fps=4)
    with imageio.get_reader(path) as reader:
        read = list(reader.iter_data())  # list(reader) asks len(), which is unknown for ffmpeg
    assert len(read) == 5
    assert read[0].shape == (204, 302, 3)  # padded by one edge pixel, not scaled
    assert np.abs(read[0][:203, :301].astype(int) - frames[0]).mean() < 8


def test_gif_round_trip(tmp_path, episode_frames):
    imageio = pytest.importorskip("imageio.v3")
    frames = episode_frames[:8]
    path = write_video(frames, tmp_path / "rollout.gif", fps=4)
    read = imageio.imread(path, index=None)
    assert read.shape[0] == len(frames) and read.shape[1:3] == (SIZE, SIZE)
    assert_not_blank(read[-1])
    meta = imageio.immeta(path)
    assert meta["loop"] == 0 and meta["duration"] == 250


def test_png_filmstrip(tmp_path, episode_frames):
    path = write_video(episode_frames, tmp_path / "strip.png")
    assert path.stat().st_size > 1000
    strip = pygame.surfarray.array3d(pygame.image.load(str(path))).transpose(1, 0, 2)
    assert strip.shape == (SIZE, 6 * SIZE + 5 * 4, 3)
    np.testing.assert_array_equal(strip[:, :SIZE], episode_frames[0])
    np.testing.assert_array_equal(strip[:, -SIZE:], episode_frames[-1])
    two = write_filmstrip(episode_frames[:2], tmp_path / "two.png", count=6)
    assert pygame.image.load(str(two)).get_size() == (2 * SIZE + 4, SIZE)


@pytest.mark.parametrize(
    "frames, name, message",
    [
        ([], "a.mp4", "empty"),
        ([np.zeros((10, 10, 3), dtype=np.float32)], "a.mp4", "uint8"),
        ([np.zeros((10, 10), dtype=np.uint8)], "a.gif", r"\(height, width, 3\)"),
        ([np.zeros((10, 10, 3), dtype=np.uint8), np.zeros((12, 10, 3), dtype=np.uint8)], "a.mp4", "one size"),
        (np.zeros((10, 10, 3), dtype=np.uint8), "a.mp4", "list"),
        ([np.zeros((10, 10, 3), dtype=np.uint8)], "a.avi", r"\.mp4, \.gif, \.png"),
    ],
)
def test_write_video_rejects_bad_input(tmp_path, frames, name, message):
    with pytest.raises(ValueError, match=message):
        write_video(frames, tmp_path / name)


def test_write_video_rejects_bad_fps_and_count(tmp_path, episode_frames):
    with pytest.raises(ValueError, match="fps"):
        write_video(episode_frames, tmp_path / "a.gif", fps=0)
    with pytest.raises(ValueError, match="count"):
        write_filmstrip(episode_frames, tmp_path / "a.png", count=0)
    with pytest.raises(ValueError, match=r"\.png"):
        write_filmstrip(episode_frames, tmp_path / "a.jpg")


def test_missing_imageio_names_the_extra(tmp_path, episode_frames, monkeypatch):
    for name in ("imageio", "imageio.v2", "imageio.v3"):
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(DependencyNotInstalled, match=r'pip install "roundabout-env\[video\]"'):
        write_video(episode_frames, tmp_path / "a.mp4")
    assert write_video(episode_frames, tmp_path / "a.png").exists()  # png needs only pygame

"""Continuous traffic drawn: the traffic envs' render modes (roundabout_env/traffic_env.py's
TrafficRendering, the renderer's draw_traffic) and ``roundabout record --traffic``."""

import os

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"
os.environ["PYGAME_HIDE_SUPPORT_PROMPT"] = "1"

import re  # noqa: E402
import warnings  # noqa: E402

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import roundabout_env  # noqa: E402
from agents.cli import main  # noqa: E402
from roundabout_env import RoundaboutConfig, RoundaboutModel  # noqa: E402
from roundabout_env.rendering import CAR_COLOURS, RoundaboutRenderer  # noqa: E402
from roundabout_env.traffic_env import TrafficParallelEnv, traffic_parallel_env  # noqa: E402
from roundabout_env.traffic_gym_env import TrafficGymEnv  # noqa: E402

SIZE = 600
HALF_AGENTS = {"flow": 600.0, "duration": 60.0, "mix": (("agent", 0.5), ("gap-acceptance", 0.5))}
TWO_DRIVERS = {"flow": 600.0, "duration": 120.0, "mix": (("gap-acceptance", 0.5), ("level0", 0.5))}


def to_pixel(frame: np.ndarray, model, x: float, y: float) -> tuple[int, int]:
    """(row, column) of world point (x, y) [m]: the map spans ±arm_end, y up, centred."""
    scale = frame.shape[1] / (2 * model.road.arm_end)
    return int(frame.shape[0] / 2 - y * scale), int(frame.shape[1] / 2 + x * scale)


def colour_near(frame: np.ndarray, model, x: float, y: float, colour, radius: int = 3) -> bool:
    """Whether ``colour`` is in the (2·radius + 1)² pixels around world point (x, y)."""
    row, column = to_pixel(frame, model, x, y)
    window = frame[max(row - radius, 0) : row + radius + 1, max(column - radius, 0) : column + radius + 1]
    return bool(np.all(window == np.array(colour, dtype=np.uint8), axis=-1).any())


def count_colour(frame: np.ndarray, colour) -> int:
    return int(np.all(frame == np.array(colour, dtype=np.uint8), axis=-1).sum())


def assert_every_car_drawn(frame, env) -> None:
    """Every car on the road shows its driver's colour at its centre (its number, in white,
    covers only part of its body; c-zones of cars on the road never overlap)."""
    sim, rendering = env.sim, env.rendering
    for row in np.flatnonzero(sim.traffic.active[0]):
        x, y = sim.traffic.poses[0, row, :2]
        colour = CAR_COLOURS[rendering.driver_colours[sim.row_driver[row]]]
        assert colour_near(frame, sim.model, x, y, colour), f"row {row} ({x:.1f}, {y:.1f}) not drawn"


@pytest.mark.slow
def test_the_parallel_env_draws_every_car_where_it_is_the_agents_blue():
    env = traffic_parallel_env(HALF_AGENTS, render_mode="rgb_array")
    assert env.metadata["render_fps"] == 4 and "rgb_array" in env.metadata["render_modes"]
    env.reset(seed=0)
    frames, most = [env.render()], 0
    while env.agents and env.sim.time < 40.0:
        env.step({agent: 1 for agent in env.agents})
        frame = env.render()
        assert frame.shape == (SIZE, SIZE, 3) and frame.dtype == np.uint8
        assert_every_car_drawn(frame, env)
        agents_on_road = len(env.sim.agent_rows)
        assert (count_colour(frame, CAR_COLOURS[0]) > 50) == (agents_on_road > 0)  # agents: blue
        most = max(most, int(env.sim.traffic.active[0].sum()))
        frames.append(frame)
    assert most > len(CAR_COLOURS)  # more cars than the encounter's eight colours, all drawn
    assert not np.array_equal(frames[-2], frames[-1])  # the cars moved
    env.close()


@pytest.mark.slow
def test_the_gym_view_draws_the_ego_blue_among_the_mix_in_its_colours():
    env = gymnasium.make(
        roundabout_env.TRAFFIC_ENV_ID, arrivals=TWO_DRIVERS, warmup=10.0, render_mode="rgb_array"
    )
    assert env.metadata["render_fps"] == 4
    env.reset(seed=3)
    sim = env.unwrapped.sim
    for _ in range(8):
        env.step(1)
    frame = env.render()
    assert frame.shape == (SIZE, SIZE, 3)
    assert_every_car_drawn(frame, env.unwrapped)
    ego = sim.vehicles[sim.ego]
    assert colour_near(frame, sim.model, *sim.traffic.poses[0, ego.row, :2], CAR_COLOURS[0])
    drivers = {sim.driver_names[sim.row_driver[row]] for row in np.flatnonzero(sim.traffic.active[0])}
    assert drivers == {"agent", "gap-acceptance", "level0"}
    assert count_colour(frame, CAR_COLOURS[1]) > 50 and count_colour(frame, CAR_COLOURS[2]) > 50
    env.close()


def test_draw_traffic_colours_numbers_trails_queues_and_checks_its_input():
    renderer = RoundaboutRenderer(RoundaboutModel(RoundaboutConfig(n_cars=10)))  # ten rows
    n = len(renderer.agents)
    poses = np.zeros((n, 4))
    poses[:, 0] = np.linspace(-30.0, 30.0, n)
    poses[:, 1] = -2.0  # a line of cars along the west-east axis
    active = np.ones(n, dtype=bool)
    colours = np.arange(n)  # ten colours: the eight cycled
    numbers = np.arange(100, 100 + n)
    frame = renderer.draw_traffic(poses, active, 1.0, colours, numbers)
    for row in range(n):
        assert colour_near(frame, renderer.model, *poses[row, :2], CAR_COLOURS[row % len(CAR_COLOURS)])
    # A row that keeps its car draws a trail behind it; a new car in the row (a new number) does not.
    moved = poses.copy()
    moved[0, 0] += 6.0
    behind = (poses[0, 0] + 3.0, poses[0, 1])  # between the two positions, on the car's path
    same = renderer.draw_traffic(moved, active, 1.25, colours, numbers)
    renderer.reset()
    renderer.draw_traffic(poses, active, 1.0, colours, numbers)
    swapped = numbers.copy()
    swapped[0] = 999
    new_car = renderer.draw_traffic(moved, active, 1.25, colours, swapped)
    trail = renderer._colour(0)["trail"]
    assert colour_near(same, renderer.model, *behind, trail, radius=1)
    assert not colour_near(new_car, renderer.model, *behind, trail, radius=1)
    # The queues: "queue n" beside each arm's entry lane, nothing else changes.
    empty = renderer.draw_traffic(poses, ~active, 0.0, colours, numbers, queues=[0, 0, 0, 0])
    north = renderer.draw_traffic(poses, ~active, 0.0, colours, numbers, queues=[0, 7, 0, 0])
    changed = np.argwhere(np.any(empty != north, axis=-1))
    assert len(changed) > 10
    assert changed[:, 0].max() < SIZE / 6 and changed[:, 1].max() < SIZE / 2  # top, left of centre
    with pytest.raises(ValueError, match=r"colours must be ints of shape \(10,\)"):
        renderer.draw_traffic(poses, active, 0.0, colours[:3], numbers)
    with pytest.raises(ValueError, match="queues must be 4 counts"):
        renderer.draw_traffic(poses, active, 0.0, colours, numbers, queues=[1, 2])
    with pytest.raises(ValueError, match="legend lines"):
        renderer.draw_traffic(poses, active, 0.0, colours, numbers, legend=["text"])


def test_bad_render_mode_names_the_modes_and_render_needs_a_reset():
    for make in (
        lambda mode: traffic_parallel_env(HALF_AGENTS, render_mode=mode),
        lambda mode: TrafficGymEnv(render_mode=mode),
    ):
        with pytest.raises(ValueError, match=r"render_mode must be one of \['human', 'rgb_array'\] or None"):
            make("ansi")
        with pytest.raises(RuntimeError, match="before reset"):
            make("rgb_array").render()
    env = traffic_parallel_env(HALF_AGENTS)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert env.render() is None


def test_pettingzoo_render_test_in_both_modes(monkeypatch):
    from pettingzoo.utils.conversions import parallel_to_aec

    with warnings.catch_warnings():  # pettingzoo.test imports an env through PettingZoo's deprecated API
        warnings.filterwarnings(
            "ignore", message="The old environment creation API", category=DeprecationWarning
        )
        from pettingzoo.test import render_test

    monkeypatch.setitem(TrafficParallelEnv.metadata, "render_fps", 1000)  # a fast "human" window
    render_test(
        lambda render_mode=None: parallel_to_aec(traffic_parallel_env(HALF_AGENTS, render_mode=render_mode))
    )


# -- roundabout record --traffic -----------------------------------------------------------------


def test_record_traffic_writes_every_step_and_the_hold(tmp_path, capsys):
    imageio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "traffic.mp4"
    argv = ["record", "--traffic", "--flow", "600", "--minutes", "0.25", "--mix", "gap-acceptance"]
    assert main(argv + ["--size", "301x203", "--hold", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    written = int(re.search(r"wrote (\d+) frames \(301x203\)", printed).group(1))
    assert written == 15 * 4 + 4  # a frame after every step of 15 s at Δt = 0.25 s, then 1 s held at 4 fps
    entered = int(re.search(r"(\d+) entered", printed).group(1))
    assert entered > 4 and "veh/h per arm for 15 s" in printed
    with imageio.get_reader(out) as reader:
        read = list(reader.iter_data())
    assert len(read) == written and read[0].shape == (204, 302, 3)
    assert not np.array_equal(read[10], read[40])  # the traffic moves


def test_record_traffic_png_is_the_same_run_again(tmp_path, capsys):
    import pygame

    argv = [
        "record",
        "--traffic",
        "--minutes",
        "0.1",
        "--mix",
        "gap-acceptance",
        "--size",
        "128",
        "--hold",
        "0",
    ]
    strips = []
    for name in ("a.png", "b.png"):
        assert main(argv + ["--out", str(tmp_path / name)]) == 0
        strips.append(pygame.surfarray.array3d(pygame.image.load(str(tmp_path / name))))
    np.testing.assert_array_equal(*strips)  # same seed, same traffic, same pictures
    assert "wrote 24 frames (128x128)" in capsys.readouterr().out


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--traffic", "--car0", "level1"], r"--car0: for an encounter's recording, not with --traffic"),
        (["--flow", "200"], r"--flow: for --traffic only; add --traffic"),
        (["--traffic", "--flow", "200,300"], r"--traffic records one run; give one flow"),
        (["--traffic", "--mix", "nosuch"], r"unknown policy 'nosuch'"),
        (["--traffic", "--seed", "-1"], r"--seed must be >= 0"),
        (["--traffic", "--fps", "0"], r"fps \(--fps\) must be positive"),
    ],
)
def test_record_traffic_refuses_bad_options(tmp_path, capsys, extra, message):
    out = tmp_path / "x.mp4"
    assert main(["record", *extra, "--out", str(out)]) == 2
    assert re.search(message, capsys.readouterr().err)
    assert not out.exists()

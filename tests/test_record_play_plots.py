"""Recorded videos, keyboard play (headless, by posted key events), saved sessions and plots."""

import os

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"
os.environ["PYGAME_HIDE_SUPPORT_PROMPT"] = "1"

import json  # noqa: E402
import re  # noqa: E402

import numpy as np  # noqa: E402
import pygame  # noqa: E402
import pytest  # noqa: E402

import roundabout_env  # noqa: E402
from agents import make_policy, run_episode  # noqa: E402
from agents.cli import main  # noqa: E402
from agents.commands.play import play  # noqa: E402
from agents.drivers.keyboard import KeyboardPolicy, action_for_keys
from agents.experiments.session_scores import format_scores, score_sessions, versus_rows
from agents.media.episode_file import load_meta, load_result, result_from_dict, result_to_dict, save_result
from agents.media.frames import episode_frames
from agents.media.plots import plot_beliefs, plot_filmstrip, plot_heatmap
from roundabout_env import Action  # noqa: E402
from roundabout_env.rendering import CAR_COLOURS, RoundaboutRenderer  # noqa: E402
from roundabout_env.scenarios import entry_pose  # noqa: E402


@pytest.fixture(scope="module")
def standing(cfg):
    """Both cars standing far out on their entry lanes: nothing ends within a few steps."""
    return {
        "initial_state": [list(entry_pose(cfg, 3, 20.0, 0.0)), list(entry_pose(cfg, 0, 20.0, 0.0))],
        "routes": [[3, 1], [0, 2]],
    }


def assert_not_blank(frame: np.ndarray) -> None:
    assert frame.std() > 10 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 20


@pytest.fixture(scope="module")
def adaptive_episode():
    """The adaptive controller (car_0) against level-2 in the fig3 scenario."""
    env = roundabout_env.parallel_env()
    result = run_episode(
        env, {"car_0": make_policy("adaptive"), "car_1": make_policy("level2")}, seed=0, scenario="fig3"
    )
    env.close()
    return result


# -- renderer additions: belief bar, outcome banner -----------------------------------------


def test_belief_bar_fills_to_the_belief_and_banner_marks_the_bottom(model):
    poses = np.array([[3.0, -25.0, np.pi / 2, 4.0], [25.0, 2.0, np.pi, 2.0]])
    active = np.array([True, True])

    def frame(**kwargs):
        return RoundaboutRenderer(model, size=(300, 300)).draw(poses, active, 1.0, **kwargs)

    plain, low, high = frame(), frame(beliefs={"car_0": 0.2}), frame(beliefs={"car_0": 0.8})
    bottom = slice(260, 300)
    blue = [int(np.all(f[bottom, :150] == CAR_COLOURS[0], axis=-1).sum()) for f in (plain, low, high)]
    assert blue[0] == 0 and 0 < blue[1] < blue[2] and blue[2] == pytest.approx(4 * blue[1], rel=0.2)
    assert np.array_equal(plain[:200], low[:200])  # only the bottom-left panel changes
    banner = frame(banner="success in 11.00 s")
    assert not np.array_equal(plain[270:], banner[270:]) and np.array_equal(plain[:200], banner[:200])
    green = banner[295, 5].astype(int)
    assert green[1] > green[0] and green[1] > green[2]  # the success banner is green
    red = frame(banner="collision at 3.00 s")[295, 5].astype(int)
    assert red[0] > red[1]
    renderer = RoundaboutRenderer(model, size=(300, 300))
    with pytest.raises(ValueError, match=r"beliefs\['car_0'\]"):
        renderer.draw(poses, active, 0.0, beliefs={"car_0": 1.5})
    with pytest.raises(ValueError, match="unknown agent"):
        renderer.draw(poses, active, 0.0, beliefs={"car_9": 0.5})
    with pytest.raises(TypeError, match="banner"):
        renderer.draw(poses, active, 0.0, banner=3)


def test_episode_frames_annotate_every_step(adaptive_episode, cfg):
    frames = episode_frames(
        adaptive_episode, cfg, {"car_0": "adaptive", "car_1": "level2"}, size=(160, 120), hold=3
    )
    assert len(frames) == adaptive_episode.steps + 1 + 3
    assert all(f.shape == (120, 160, 3) and f.dtype == np.uint8 for f in frames)
    assert np.array_equal(frames[-1], frames[-4])  # the held copies of the last frame
    assert not np.array_equal(frames[0], frames[len(frames) // 2])


# -- record ---------------------------------------------------------------------------------


@pytest.mark.slow
def test_record_mp4_reads_back_with_every_frame_at_an_odd_size(tmp_path, capsys):
    imageio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "rollout.mp4"
    assert (
        main(
            [
                "record",
                "--car0",
                "adaptive",
                "--car1",
                "level2",
                "--scenario",
                "fig3",
                "--seed",
                "0",
                "--size",
                "301x203",
                "--hold",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    steps = int(re.search(r"after (\d+) steps", printed).group(1))
    written = int(re.search(r"wrote (\d+) frames", printed).group(1))
    assert written == steps + 1 + 4  # every step, then the outcome held for 1 s at 4 fps
    with imageio.get_reader(out) as reader:
        read = list(reader.iter_data())
    assert len(read) == written
    assert read[0].shape == (204, 302, 3)  # odd sizes padded by one edge pixel, not scaled
    assert_not_blank(read[0])
    assert_not_blank(read[len(read) // 2])
    assert "car_0 final P2" in printed


@pytest.mark.slow
def test_record_gif_side_by_side(tmp_path, capsys):
    imageio = pytest.importorskip("imageio.v3")
    out = tmp_path / "fig3.gif"
    assert (
        main(
            [
                "record",
                "--scenario",
                "fig3",
                "--car0",
                "adaptive",
                "--car1",
                "level1",
                "level2",
                "--size",
                "128",
                "--hold",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    steps = max(int(s) for s in re.findall(r"after (\d+) steps", printed))
    read = imageio.imread(out, index=None)
    # The GIF writer merges the identical held frames into the last one, adding their durations.
    assert read.shape == (steps + 1, 128, 2 * 128 + 4, 3)
    assert_not_blank(read[0]) and assert_not_blank(read[-1])
    assert imageio.immeta(out, index=len(read) - 1)["duration"] == 250 * 5
    assert not np.array_equal(read[0][-10:], read[-1][-10:])  # the outcome banner at the bottom


def test_record_video_wrapper_on_the_single_agent_view(tmp_path):
    pytest.importorskip("moviepy")  # optional: moviepy downgrades pillow, so it is not a dependency
    import gymnasium
    from gymnasium.wrappers import RecordVideo

    folder = tmp_path / "videos"
    env = RecordVideo(
        gymnasium.make(roundabout_env.ENV_ID, render_mode="rgb_array", opponent="level1"),
        str(folder),
        disable_logger=True,
    )
    env.reset(seed=0)
    for _ in range(8):
        _, _, terminated, truncated, _ = env.step(int(Action.ACCELERATE))
        if terminated or truncated:
            break
    env.close()
    assert list(folder.glob("*.mp4"))


# -- keyboard driver ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "keys, action",
    [
        (set(), Action.MAINTAIN),
        ({"up"}, Action.ACCELERATE),
        ({"down"}, Action.DECELERATE),
        ({"left"}, Action.TURN_LEFT),
        ({"right"}, Action.TURN_RIGHT),
        ({"space"}, Action.HARD_BRAKE),
        ({"up", "space"}, Action.HARD_BRAKE),
        ({"up", "left"}, Action.TURN_LEFT),
        ({"up", "down"}, Action.DECELERATE),
    ],
)
def test_key_mapping(keys, action):
    assert action_for_keys(keys) == int(action)


def test_injected_key_state_and_escape(standing):
    held = [set()]
    policy = KeyboardPolicy(key_state=lambda: held[0])
    env = roundabout_env.parallel_env()
    observations, infos = env.reset(seed=0, options=standing)
    policy.reset("car_1", env.config)
    for keys, action in [
        ({"up"}, Action.ACCELERATE),
        (set(), Action.MAINTAIN),
        ({"space"}, Action.HARD_BRAKE),
    ]:
        held[0] = keys
        assert policy.act(observations["car_1"], infos["car_1"]) == int(action)
    assert not policy.quit_requested
    held[0] = {"escape"}
    policy.act(observations["car_1"], infos["car_1"])
    assert policy.quit_requested  # and nothing exited the process
    policy.reset("car_1", env.config)
    assert not policy.quit_requested
    with pytest.raises(ValueError, match="unknown key names"):
        KeyboardPolicy(key_state=lambda: {"w"}).act(observations["car_1"], infos["car_1"])


class PostingKeyboard(KeyboardPolicy):
    """The real keyboard driver; before each decision the test posts that step's key events to
    pygame's queue, as a window would deliver them."""

    def __init__(self, script):
        super().__init__()
        self.script = script
        self.decision = 0

    def act(self, observation, info):
        for kind, key in self.script.get(self.decision, []):
            pygame.event.post(pygame.event.Event(kind, key=key))
        self.decision += 1
        return super().act(observation, info)


DOWN, UP = pygame.KEYDOWN, pygame.KEYUP
SCRIPT = {
    0: [(DOWN, pygame.K_UP)],  # held: accelerate
    1: [],  # still held
    2: [(UP, pygame.K_UP)],  # released: maintain
    3: [(DOWN, pygame.K_SPACE), (UP, pygame.K_SPACE)],  # a tap between decisions still counts
    4: [(DOWN, pygame.K_LEFT)],
    5: [(UP, pygame.K_LEFT), (DOWN, pygame.K_RIGHT)],
    6: [(UP, pygame.K_RIGHT), (DOWN, pygame.K_DOWN), (DOWN, pygame.K_a)],  # an unmapped key is ignored
    7: [(UP, pygame.K_DOWN)],
    8: [(DOWN, pygame.K_ESCAPE)],  # read in this decision: the step is finished, then the loop ends
}
EXPECTED = [
    Action.ACCELERATE,
    Action.ACCELERATE,
    Action.MAINTAIN,
    Action.HARD_BRAKE,
    Action.TURN_LEFT,
    Action.TURN_RIGHT,
    Action.DECELERATE,
    Action.MAINTAIN,
    Action.MAINTAIN,
]


def test_headless_play_session_applies_posted_keys_and_saves_it(tmp_path, capsys, standing):
    keyboard = PostingKeyboard(SCRIPT)
    lines = []
    folders = play(
        opponent="adaptive",
        human_agent="car_1",
        scenario=standing,
        seed=3,
        fps=1000,
        out_dir=tmp_path,
        countdown=0,
        linger=0,
        size=160,
        keyboard=keyboard,
        log=lines.append,
    )
    assert pygame.display.get_surface() is None  # the window was closed
    assert len(folders) == 1
    folder = folders[0]
    result = load_result(folder)
    assert result.outcome == "quit" and result.steps == len(EXPECTED)
    assert result.actions["car_1"] == [int(a) for a in EXPECTED]
    assert keyboard.keys_seen[3] == ["space"] and keyboard.keys_seen[6] == ["down"]
    # The states follow the actions: the person's car sped up, then braked.
    speeds = result.trajectory[:, 1, 3]
    assert speeds[2] == pytest.approx(2 * 0.625) and speeds[4] < speeds[3]
    assert len(result.beliefs["car_0"]) == len(EXPECTED) and len(result.actions["car_0"]) == len(EXPECTED)
    meta = load_meta(folder)
    assert meta["policies"] == {"car_0": "adaptive", "car_1": "keyboard"} and meta["human_agent"] == "car_1"
    assert result.seed == 3 and meta["scenario"] == standing
    videos = [p for p in folder.iterdir() if p.suffix in (".mp4", ".png")]
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
    assert any("quit" in line for line in lines)


@pytest.mark.slow
def test_sessions_are_scored(tmp_path, capsys, standing):
    play(
        scenario=standing,
        seed=3,
        fps=1000,
        out_dir=tmp_path,
        countdown=0,
        linger=0,
        size=128,
        video=False,
        keyboard=PostingKeyboard({0: [(DOWN, pygame.K_ESCAPE)]}),
        log=lambda _: None,
    )
    # A person who holds "up": car_1 drives straight at the island, and the episode ends.
    play(
        scenario=standing,
        seed=4,
        fps=1000,
        out_dir=tmp_path,
        countdown=0,
        linger=0,
        size=128,
        video=False,
        keyboard=KeyboardPolicy(key_state=lambda: {"up"}),
        log=lambda _: None,
    )
    score = score_sessions(tmp_path)
    assert len(score.rows) == 2 and score.counts["quit"] == 1 and score.finished == 1
    finished = next(row for row in score.rows if row["outcome"] != "quit")
    assert finished["outcome"] in roundabout_env.OUTCOMES and 0.0 <= finished["final_belief"] <= 1.0
    assert main(["score-sessions", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "sessions: 2 (1 finished, 1 ended with Escape)" in printed and "success rate:" in printed
    assert printed.strip() == format_scores(score)
    # the finished session sits in the columns of `reproduce --opponent`, the person as the opponent
    ((opponent, summary, crossed),) = versus_rows(score)
    assert opponent == "human (keyboard)" and summary.ego == "adaptive" and summary.encounters == 1
    assert summary.successes == (finished["outcome"] == "success")
    assert crossed in (0.0, 1.0)
    assert f"| human (keyboard) | adaptive | 1 | {100.0 * summary.successes:.1f} % |" in printed
    assert main(["score-sessions", str(tmp_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["sessions"] == 2
    (tmp_path / "empty").mkdir()
    assert main(["score-sessions", str(tmp_path / "empty")]) == 1


# -- saved episodes -------------------------------------------------------------------------


def test_result_json_round_trip(tmp_path, adaptive_episode, assert_same):
    path = save_result(
        adaptive_episode, tmp_path / "episode.json", policies={"car_0": "adaptive", "car_1": "level2"}
    )
    loaded = load_result(path)
    assert_same(result_to_dict(loaded), result_to_dict(adaptive_episode))
    np.testing.assert_array_equal(loaded.trajectory, adaptive_episode.trajectory)
    assert load_meta(path)["policies"]["car_1"] == "level2"
    with pytest.raises(ValueError, match="overwrite"):
        save_result(adaptive_episode, tmp_path / "bad.json", outcome="x")
    with pytest.raises(ValueError, match="lacks"):
        result_from_dict({"outcome": "success"})


# -- plots ----------------------------------------------------------------------------------


def read_png(path) -> np.ndarray:
    import matplotlib.image

    return matplotlib.image.imread(str(path))


@pytest.mark.slow
def test_plots_are_written_and_not_empty(tmp_path, adaptive_episode):
    saved = save_result(adaptive_episode, tmp_path / "episode.json")
    strip = plot_filmstrip(
        [adaptive_episode, saved],
        tmp_path / "fig3.png",
        times=(1.75, 2.5, 99.0),
        row_labels=["(a)", "(b)"],
        size=120,
    )
    beliefs = plot_beliefs(
        [adaptive_episode, saved], tmp_path / "fig4.png", labels=["vs type-1", "vs type-2"]
    )
    matrix = np.array([[0.9, 0.8, np.nan], [0.7, 1.0, 0.5]])
    heatmap = plot_heatmap(
        matrix,
        ["adaptive", "level1"],
        ["level0", "level1", "level2"],
        tmp_path / "heatmap.png",
        "success rate",
    )
    for path in (strip, beliefs, heatmap):
        assert path.exists() and path.stat().st_size > 5000
        image = read_png(path)
        assert image.ndim == 3 and image.std() > 0.05
    assert read_png(strip).shape[1] > read_png(strip).shape[0]  # three snapshots side by side
    with pytest.raises(ValueError, match="shape"):
        plot_heatmap(matrix, ["a"], ["x", "y", "z"], tmp_path / "bad.png", "t")
    with pytest.raises(ValueError, match="PNG"):
        plot_heatmap(matrix, ["a", "b"], ["x", "y", "z"], tmp_path / "bad.jpg", "t")
    # The histories alone, as the reproduce command passes them.
    histories = {"type-1 opponent": [0.5, 0.2, 0.08], "type-2 opponent": adaptive_episode.beliefs["car_0"]}
    assert plot_beliefs(histories, tmp_path / "histories.png", dt=0.25).stat().st_size > 5000
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        plot_beliefs({"bad": [0.5, 1.5]}, tmp_path / "bad.png")
    no_beliefs = result_from_dict({**result_to_dict(adaptive_episode), "beliefs": {}})
    with pytest.raises(ValueError, match="belief history"):
        plot_beliefs(no_beliefs, tmp_path / "none.png")

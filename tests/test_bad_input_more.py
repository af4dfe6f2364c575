"""More bad input (issue 10, items 6-10): hand-placed starts that cannot be driven, policies
called out of order or with a bad config, non-integral actions, env attributes before reset,
numpy numbers in the config, the CLI's one-line errors and help, and the sdist's pictures."""

from __future__ import annotations

import argparse
import math
import re
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np
import pytest

import roundabout_env
from agents import make_policy, run_episode
from agents.cli import build_parser, main
from roundabout_env import RoundaboutConfig
from roundabout_env.scenarios import disturbed_scenario, fig3_scenario, random_scenario

ROOT = Path(__file__).resolve().parent.parent


# -- 6. hand-placed starts -----------------------------------------------------------------------
INVALID_STARTS = {
    # case: (car_0, car_1, routes, fragments of the message)
    "on the island": (
        lambda p: p.ring(0.0, radius=p.config.island_radius - 1.0),
        lambda p: p.entry(2, 15.0),
        [(0, 2), (2, 1)],
        ["car_0", "overlaps the central island"],
    ),
    "over the kerb": (
        lambda p: p.entry(0, 15.0),
        lambda p: p.arm(2, p.config.outer_radius + 15.0, p.config.lane_width + 0.5, math.pi),
        [(0, 2), (2, 1)],
        ["car_1", "is off the road"],
    ),
    "c-zones overlap": (
        lambda p: p.entry(0, 15.0),
        lambda p: p.entry(0, 17.0),
        [(0, 2), (0, 3)],
        ["c-zones of car_0 and car_1 overlap"],
    ),
    "wrong entry arm": (
        lambda p: p.entry(0, 15.0),
        lambda p: p.entry(2, 15.0),
        [(1, 3), (2, 1)],
        ["car_0", "entry lane of arm 0 (east)", "enters from arm 1 (north)"],
    ),
    "wrong exit lane": (
        lambda p: p.entry(0, 15.0),
        lambda p: p.exit(3, 15.0),
        [(0, 2), (2, 1)],
        ["car_1", "exit lane of arm 3 (south)", "leaves by arm 1 (north)"],
    ),
    "ring past its exit": (
        lambda p: p.ring(math.pi),
        lambda p: p.entry(2, 15.0),
        [(0, 1), (2, 1)],
        ["car_0", "on the ring at 180°", "(0, 1)", "does not go"],
    ),
}


@pytest.mark.parametrize("case", list(INVALID_STARTS))
def test_an_invalid_hand_placed_start_is_refused_naming_the_car(case, place, assert_same):
    make_0, make_1, routes, fragments = INVALID_STARTS[case]
    options = {"initial_state": [make_0(place), make_1(place)], "routes": routes}
    env, twin = roundabout_env.parallel_env(), roundabout_env.parallel_env()
    for e in (env, twin):
        e.reset(seed=3)
    with pytest.raises(ValueError, match="initial_state is not a valid start") as caught:
        env.reset(options=options)
    for fragment in [*fragments, "allow_invalid_start"]:
        assert fragment in str(caught.value), f"{fragment!r} not in {caught.value}"
    assert_same(env.step({"car_0": 1, "car_1": 1}), twin.step({"car_0": 1, "car_1": 1}))  # nothing changed
    env.reset(options={**options, "allow_invalid_start": True})  # for a test that wants that state
    np.testing.assert_allclose(env.state_array[:, :2], np.array(options["initial_state"])[:, :2])


def test_the_named_and_drawn_starts_are_valid_hand_placements(cfg):
    """fig3, random and disturbed starts, placed by hand through their reset options, pass."""
    env = roundabout_env.parallel_env()
    rng = np.random.default_rng(0)
    starts = (
        [fig3_scenario(cfg, rng)]
        + [random_scenario(cfg, rng) for _ in range(50)]
        + [disturbed_scenario(cfg, rng) for _ in range(200)]
    )
    for scenario in starts:
        env.reset(options=scenario.reset_options())
        state = env.state_array
        np.testing.assert_allclose(state[:, [0, 1, 3]], scenario.poses[:, [0, 1, 3]])
        np.testing.assert_allclose(
            np.exp(1j * state[:, 2]), np.exp(1j * scenario.poses[:, 2])
        )  # headings up to 2π


def test_allow_invalid_start_is_checked(cfg):
    env = roundabout_env.parallel_env()
    with pytest.raises(ValueError, match="'allow_invalid_start' must be True or False, got 'yes'"):
        env.reset(
            options={
                **fig3_scenario(cfg, np.random.default_rng(0)).reset_options(),
                "allow_invalid_start": "yes",
            }
        )
    with pytest.raises(ValueError, match="'allow_invalid_start' needs 'initial_state'"):
        env.reset(options={"scenario": "fig3", "allow_invalid_start": True})


# -- 7. every policy checks its calls the same way -------------------------------------------------
@pytest.mark.parametrize("name", ["random", "level0", "mixed", "adaptive", "explicit"])
def test_every_policy_refuses_act_before_reset_and_a_reset_without_a_config(name):
    policy = make_policy(name)
    named = (
        f"({policy.name}|level1)" if name == "mixed" else policy.name
    )  # mixed acts through its level-1 or level-2 driver
    observations, infos = roundabout_env.parallel_env().reset(seed=0)
    with pytest.raises(RuntimeError, match=rf"{named}: act\(\) before reset\(\)"):
        policy.act(observations["car_0"], infos["car_0"])
    with pytest.raises(
        TypeError, match=f"{policy.name}: reset needs the env's RoundaboutConfig, got NoneType"
    ):
        policy.reset("car_0", None)
    with pytest.raises(
        RuntimeError, match=rf"{named}: act\(\) before reset\(\)"
    ):  # the refused reset did not count
        policy.act(observations["car_0"], infos["car_0"])


@pytest.mark.parametrize("name", ["random", "level0", "mixed", "adaptive"])  # explicit: its act is adaptive's
def test_every_policy_refuses_an_info_that_is_not_the_envs(name, cfg):
    policy = make_policy(name)
    env = roundabout_env.parallel_env()
    observations, infos = env.reset(seed=0)
    policy.reset("car_0", env.config, seed=0)
    named = "level[12]" if name == "mixed" else policy.name
    with pytest.raises(ValueError, match=f"{named}: info lacks"):
        policy.act(observations["car_0"], {})
    with pytest.raises(TypeError, match=f"{named}: info must be the env's info dict"):
        policy.act(observations["car_0"], None)
    assert 0 <= policy.act(observations["car_0"], infos["car_0"]) < cfg.n_actions


def test_level_k_check_info_is_still_importable():
    from agents.drivers.level_k import check_info
    from agents.policy import check_info as shared

    assert check_info is shared


class _Returns:
    """A policy that always returns ``action``."""

    def __init__(self, action):
        self.action, self.name = action, f"returns {action!r}"

    def reset(self, agent, config, seed=None):
        pass

    def act(self, observation, info):
        return self.action


@pytest.mark.parametrize(
    ("action", "error"),
    [(2.7, TypeError), (2.0, TypeError), ("1", TypeError), (6, ValueError), (-1, ValueError)],
)
def test_run_episode_refuses_an_action_the_env_would_refuse(action, error):
    env = roundabout_env.parallel_env()
    with pytest.raises(error, match=re.escape("returned a bad action: action for car_0")):
        run_episode(env, {"car_0": _Returns(action), "car_1": make_policy("random")}, seed=0)
    assert env.step_count == 0  # not a step was taken with it


def test_run_episode_takes_integer_actions_of_any_integer_type():
    env = roundabout_env.parallel_env(config={"max_steps": 3})
    result = run_episode(env, {"car_0": _Returns(np.int64(2)), "car_1": _Returns(np.array([0]))}, seed=0)
    assert result.actions["car_0"] == [2, 2, 2] and result.actions["car_1"] == [0, 0, 0]


# -- 8. the env before reset, numpy numbers in the config ------------------------------------------
@pytest.mark.parametrize(
    "use",
    [
        lambda env: env.step_count,
        lambda env: env.results,
        lambda env: env.active,
        lambda env: env.state_array,
        lambda env: env.state_array,
        lambda env: env.car_routes,
    ],
    ids=["step_count", "results", "active", "state()", "state_array", "car_routes"],
)
def test_env_views_before_reset_say_call_reset_first(use):
    env = roundabout_env.parallel_env()
    with pytest.raises(RuntimeError, match=r"used before reset\(\); call env.reset\(\) first"):
        use(env)
    env.reset(seed=0)
    use(env)


def test_the_config_takes_numpy_numbers_as_python_numbers(cfg):
    config = RoundaboutConfig(
        dt=np.float64(0.25),
        v_max=np.float32(5.0),
        horizon=np.int64(cfg.horizon),
        max_steps=np.int32(200),
        weights=tuple(np.array(cfg.weights, dtype=np.float32)),
        start_distance_range=(np.float64(2.0), np.float64(25.0)),
    )
    assert config == cfg and config.config_hash() == cfg.config_hash()
    assert (
        type(config.dt) is float
        and type(config.horizon) is int
        and all(type(w) is float for w in config.weights)
    )
    assert roundabout_env.parallel_env(config={"dt": np.float32(0.5)}).config.dt == 0.5
    assert cfg.replace(max_steps=np.int64(50)).max_steps == 50
    with pytest.raises(ValueError, match=r"RoundaboutConfig\.horizon must be an int, got 7\.0"):
        RoundaboutConfig(horizon=np.float64(7.0))
    with pytest.raises(ValueError, match=r"RoundaboutConfig\.dt must be a finite number"):
        RoundaboutConfig(dt=np.bool_(True))
    with pytest.raises(ValueError, match=r"RoundaboutConfig\.dt must be a finite number"):
        RoundaboutConfig(dt=np.float32("nan"))


# -- 9. the command line -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("command", "message"),
    [
        (["demo", "--car0", "nobody"], "demo: unknown policy 'nobody'"),
        (["demo", "--scenario", "fig9"], "demo: unknown scenario 'fig9'"),
        (["record", "--hold", "-1"], "record: hold (--hold) must be >= 0 seconds, got -1.0"),
        (["record", "--car1", "nobody"], "record: unknown policy 'nobody'"),
        (
            ["tournament", "--policies", "random", "--address", "x"],
            "tournament: --address needs --backend ray",
        ),
        (["distill", "agreement", "--episodes", "0"], "distill: --episodes must be >= 1, got 0"),
    ],
)
def test_user_errors_are_one_line_with_exit_code_2_and_no_file(
    tmp_path, monkeypatch, capsys, command, message
):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out.png"
    assert (
        main([*command, "--out", str(out)] if command[0] in ("demo", "record", "tournament") else command)
        == 2
    )
    error = capsys.readouterr().err
    assert message in error and len(error.strip().splitlines()) == 1, error
    assert list(tmp_path.iterdir()) == []


def test_traceback_flag_and_bugs_keep_their_traceback(monkeypatch):
    with pytest.raises(ValueError, match="unknown policy 'nobody'"):
        main(["--traceback", "demo", "--car0", "nobody"])
    import agents.commands.demo as demo

    def bug(args):
        raise KeyError("a bug")

    monkeypatch.setattr(demo, "run", bug)
    with pytest.raises(KeyError):  # not a user error: the traceback is kept
        main(["demo"])


def _all_parsers():
    """(name, parser) of every command and sub-command of ``roundabout``."""
    found = [("roundabout", build_parser())]
    for _, parser in found:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                found += [(f"{parser.prog.split()[-1]} {name}", sub) for name, sub in action.choices.items()]
    return found


@pytest.mark.parametrize(("name", "parser"), _all_parsers(), ids=[name for name, _ in _all_parsers()])
def test_every_help_shows_its_defaults_without_escapes_or_empty_ones(name, parser):
    text = parser.format_help()
    assert "%%" not in text and "(default: None)" not in text and "(default: False)" not in text
    assert "(default: True)" not in text  # a flag (--paper-reward, --no-progress-bar) shows none
    options = [
        a
        for a in parser._actions
        if a.option_strings and a.nargs != 0 and a.default not in (None, argparse.SUPPRESS) and a.help
    ]
    for action in options:
        assert "default" in action.help or f"(default: {action.default})" in " ".join(text.split()), (
            f"{name} {action.option_strings}"
        )


# -- 10. the sdist carries the README's pictures ------------------------------------------------------
def test_the_sdist_carries_the_pictures_the_readme_shows(tmp_path):
    source = tmp_path / "source"
    shutil.copytree(
        ROOT,
        source,
        ignore=shutil.ignore_patterns(
            ".git", ".venv", "models", "__pycache__", "*.egg-info", "build", "dist", "tests"
        ),
    )
    build = "from setuptools import build_meta; print(build_meta.build_sdist('dist'))"
    name = subprocess.run(
        [sys.executable, "-c", build], cwd=source, check=True, capture_output=True, text=True
    ).stdout.split()[-1]
    with tarfile.open(source / "dist" / name) as sdist:
        members = {member.split("/", 1)[1] for member in sdist.getnames() if "/" in member}
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", (ROOT / "README.md").read_text())
    assert pictures and all(picture.startswith("docs/") for picture in pictures)
    assert set(pictures) <= members and "LICENSE" in members
